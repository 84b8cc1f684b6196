"""Machine facts printed next to every benchmark figure."""

from __future__ import annotations

import os
import platform
import resource
import time


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine_line() -> str:
    """One line: CPU, cores, memory, GPU, versions, and the load average now."""
    import cv2
    import torch

    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return (f"machine: {cpu_model()}, {os.cpu_count()} cores, {mem:.0f} GiB RAM, {gpu}; "
            f"Python {platform.python_version()}, torch {torch.__version__} "
            f"({torch.get_num_threads()} threads), OpenCV {cv2.__version__}; "
            f"load average {load} (figures compare only on an idle machine)")


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far, in MiB: Linux's VmHWM, the high-water mark
    of this process's own memory. Not ``ru_maxrss``: Linux carries that across fork and exec,
    so a child started by multiprocessing's spawn (fork, then exec) would report its parent's
    peak when that was higher. Elsewhere ``ru_maxrss`` (KiB on Linux, bytes on macOS)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if platform.system() == "Darwin" else peak / 1024


def best_cpu_ms(fn, n_frames: int, repeats: int, warm_up: bool = False) -> float:
    """Best CPU milliseconds per frame of ``fn()`` (which handles ``n_frames`` frames) over
    ``repeats`` calls, after one untimed call if ``warm_up``. CPU time (``time.process_time``,
    all threads of this process) is what a loaded machine disturbs least."""
    if warm_up:
        fn()
    best = float("inf")
    for _ in range(repeats):
        c = time.process_time()
        fn()
        best = min(best, time.process_time() - c)
    return 1000.0 * best / n_frames
