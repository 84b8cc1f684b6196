"""Inference runtimes for the built-in segmenter: eager torch, OpenVINO, ONNX Runtime.

``--runtime auto|torch|openvino|onnxruntime`` picks the engine, ``--precision
fp32|bf16|fp16`` the arithmetic. Every runtime is wrapped as a *runner* (see
:mod:`cornermine.models.loading`): (n, 3, h, w) float32 normalised RGB -> (n, C, h', w')
float32 logits, so :class:`cornermine.segment.net.NetSegmenter` does not care which one runs.
A model with several outputs (logits and features) is exported with all of them, and its
runner returns them as a tuple of float32 tensors, in the module's order.

``auto`` takes the first *installed* entry of :data:`AUTO_ORDER` for the device. The order
is a measured constant, not a timing taken at run time (which would make a scan's
fingerprint depend on the machine's load): an entry is listed only if it was faster than
eager torch float32 in ``bench/segment_throughput.py`` and its class maps agreed with torch
float32 on at least :data:`MIN_AGREEMENT` of the pixels of real frames (the shared clips and
``espnetv2_reference.npz``); see docs/benchmarks.md for the figures.

Exported models are cached in ``CACHE/runtimes/`` (the user cache that also holds
downloaded weights), one file per (model and weights, input size, runtime and its version,
precision), written atomically; a cache that cannot be read is rebuilt.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from torch import nn

from cornermine.config import PRECISION_NAMES as PRECISIONS
from cornermine.config import RUNTIME_NAMES as RUNTIMES
from cornermine.errors import ModelError, UsageError
from cornermine.store.files import atomic_file

log = logging.getLogger(__name__)

MIN_AGREEMENT = 0.995  # fraction of pixels whose class must equal torch float32's

# What each runtime can run, per device type.
SUPPORTED: dict[str, dict[str, tuple[str, ...]]] = {
    "torch": {"cpu": ("fp32", "bf16"), "cuda": ("fp32", "bf16", "fp16")},
    "openvino": {"cpu": ("fp32", "bf16", "fp16")},
    "onnxruntime": {"cpu": ("fp32",), "cuda": ("fp32",)},
}
# ``--runtime auto``: fastest first, among those that met MIN_AGREEMENT (docs/benchmarks.md, Speed).
AUTO_ORDER: dict[str, tuple[tuple[str, str], ...]] = {
    "cpu": (("openvino", "fp32"), ("torch", "fp32")),
    "cuda": (("torch", "fp16"), ("torch", "fp32")),
}
_MODULES = {"torch": "torch", "openvino": "openvino", "onnxruntime": "onnxruntime"}
# OpenVINO's names for the precisions (its INFERENCE_PRECISION_HINT).
_OV_PRECISION = {"fp32": "f32", "bf16": "bf16", "fp16": "f16"}


def installed(runtime: str) -> bool:
    """Whether ``runtime``'s Python package can be imported (ONNX export also needs onnxscript)."""
    if importlib.util.find_spec(_MODULES[runtime]) is None:
        return False
    return runtime != "onnxruntime" or importlib.util.find_spec("onnxscript") is not None


def runtime_version(runtime: str) -> str:
    """The installed version of ``runtime`` (part of the cache key)."""
    if runtime == "torch":
        return torch.__version__
    from importlib.metadata import version

    return version(_MODULES[runtime])


def resolve(runtime: str, precision: str | None, device: torch.device) -> tuple[str, str]:
    """``(runtime, precision)`` to use on ``device``; ``auto`` and a None precision resolved.

    Raises UsageError for an unknown name, a runtime that is not installed, or a
    precision the runtime cannot run on this device.
    """
    if runtime not in RUNTIMES:
        raise UsageError(f"--runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    if precision is not None and precision not in PRECISIONS:
        raise UsageError(f"--precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    kind = device.type
    if runtime == "auto":
        for rt, prec in AUTO_ORDER.get(kind, (("torch", "fp32"),)):
            if installed(rt) and (precision is None or precision == prec):
                return rt, prec
        if precision is None:
            return "torch", "fp32"
        runtime = next((rt for rt in ("openvino", "torch", "onnxruntime") if installed(rt)
                        and precision in SUPPORTED[rt].get(kind, ())), "torch")
    if not installed(runtime):
        extra = " onnxscript" if runtime == "onnxruntime" else ""
        raise UsageError(f"--runtime {runtime} is not installed: pip install {_MODULES[runtime]}{extra}")
    allowed = SUPPORTED[runtime].get(kind, ())
    if not allowed:
        raise UsageError(f"--runtime {runtime} does not run on --device {kind}")
    precision = precision or allowed[0]
    if precision not in allowed:
        raise UsageError(f"--runtime {runtime} on {kind} runs {', '.join(allowed)}, "
                         f"not --precision {precision}")
    return runtime, precision


def cache_path(cache_dir: Path, model_key: str, size_wh: tuple[int, int], runtime: str,
               precision: str) -> Path:
    """Where the exported model for this key lives (``.xml`` + ``.bin`` for OpenVINO)."""
    w, h = size_wh
    ext = ".xml" if runtime == "openvino" else ".onnx"
    ver = runtime_version(runtime).replace("/", "_").replace(" ", "_")
    return Path(cache_dir) / "runtimes" / f"{model_key}-{w}x{h}-{runtime}-{ver}-{precision}{ext}"


@contextmanager
def _quiet_export() -> Iterator[None]:
    """Tracing warns about shape arithmetic that is constant at a fixed input size, and the
    ONNX exporter logs every rewrite at INFO: neither is news to a user."""
    noisy = [logging.getLogger(n) for n in ("onnxscript", "onnx_ir", "torch.onnx")]
    levels = [lg.level for lg in noisy]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for lg in noisy:
            lg.setLevel(logging.WARNING)
        try:
            yield
        finally:
            for lg, level in zip(noisy, levels):
                lg.setLevel(level)


def _export_openvino(model: nn.Module, size_wh: tuple[int, int], path: Path) -> None:
    import openvino as ov

    w, h = size_wh
    with _quiet_export():
        converted = ov.convert_model(model, example_input=torch.zeros(1, 3, h, w))
    # The .bin is committed before the .xml, so an .xml on disk always has its weights.
    with atomic_file(path) as tmp_xml, atomic_file(path.with_suffix(".bin")) as tmp_bin:
        ov.save_model(converted, str(tmp_xml), compress_to_fp16=False)
        os.replace(tmp_xml.with_suffix(".bin"), tmp_bin)


def _export_onnx(model: nn.Module, size_wh: tuple[int, int], path: Path) -> None:
    # The dynamo exporter: the legacy TorchScript one fails on adaptive_avg_pool2d here.
    w, h = size_wh
    with atomic_file(path) as tmp, _quiet_export():
        torch.onnx.export(model, (torch.zeros(1, 3, h, w),), str(tmp), dynamo=True,
                          external_data=False, verbose=False)


class OpenVinoRunner:
    """One compiled OpenVINO model at a fixed input size, run one frame at a time."""

    def __init__(self, path: Path, precision: str, threads: int) -> None:
        import openvino as ov

        core = ov.Core()
        self.compiled = core.compile_model(core.read_model(str(path)), "CPU", {
            "INFERENCE_PRECISION_HINT": _OV_PRECISION[precision],
            "INFERENCE_NUM_THREADS": threads, "PERFORMANCE_HINT": "LATENCY"})
        self.request = self.compiled.create_infer_request()
        got = self.compiled.get_property("INFERENCE_PRECISION_HINT")
        # OpenVINO silently runs float32 where the CPU has no native bf16/f16 arithmetic.
        names = {ov.Type.f32: "fp32", ov.Type.bf16: "bf16", ov.Type.f16: "fp16"}
        self.effective = names.get(got, precision)

        self.outputs = len(self.compiled.outputs)

    def __call__(self, x: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, ...]:
        xs = x.detach().cpu().numpy()
        per_frame = []
        for i in range(len(xs)):
            res = self.request.infer({0: xs[i:i + 1]})
            per_frame.append([np.array(res[k]) for k in range(self.outputs)])  # copies
        return _stacked(per_frame, torch.device("cpu"))


class OnnxRuntimeRunner:
    """An exported ONNX model in ONNX Runtime (CPU, or CUDA when its provider exists)."""

    def __init__(self, path: Path, precision: str, threads: int, device: torch.device) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        providers = ["CPUExecutionProvider"]
        if device.type == "cuda" and "CUDAExecutionProvider" in ort.get_available_providers():
            providers.insert(0, "CUDAExecutionProvider")
        self.session = ort.InferenceSession(str(path), opts, providers=providers)
        self.input_name = self.session.get_inputs()[0].name
        self.device = device
        self.effective = precision

    def __call__(self, x: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, ...]:
        xs = x.detach().cpu().numpy().astype(np.float32, copy=False)
        return _stacked([self.session.run(None, {self.input_name: xs[i:i + 1]})
                         for i in range(len(xs))], self.device)


def _stacked(per_frame: list[list[np.ndarray]], device: torch.device
             ) -> torch.Tensor | tuple[torch.Tensor, ...]:
    """One frame's outputs per entry -> each output over all frames as a tensor on ``device``:
    float32 for a floating output, an integer one (a post-processed model's labels) as it
    came; the tensor alone for a one-output model, else a tuple in the model's order."""
    def joined(k: int) -> torch.Tensor:
        t = torch.from_numpy(np.concatenate([f[k] for f in per_frame]))
        return (t.float() if t.is_floating_point() else t).to(device)

    outs = tuple(joined(k) for k in range(len(per_frame[0])))
    return outs[0] if len(outs) == 1 else outs


_EXPORTERS: dict[str, Callable] = {"openvino": _export_openvino, "onnxruntime": _export_onnx}


class ExportedRunner:
    """A runner over exported models, one per input size (multi-scale needs several).

    model: the eager float32 module (exported on first use of a size, then cached).
    model_key: names the model and its weights, e.g. ``espnetv2_s2_cityscapes-<sha16>``.
    """

    def __init__(self, model: nn.Module, model_key: str, runtime: str, precision: str,
                 cache_dir: Path, device: torch.device, threads: int) -> None:
        self.model, self.model_key = model, model_key
        self.runtime, self.precision = runtime, precision
        self.cache_dir, self.device, self.threads = Path(cache_dir), device, max(1, threads)
        self.static_shape = (None, None, None)
        self._runners: dict[tuple[int, int], Callable] = {}

    def runner(self, size_wh: tuple[int, int]):
        """The compiled model for input ``size_wh`` = (w, h), exported if not cached."""
        if size_wh not in self._runners:
            path = cache_path(self.cache_dir, self.model_key, size_wh, self.runtime, self.precision)
            try:
                self._runners[size_wh] = self._open(path)
            except Exception as first:  # noqa: BLE001 - a missing or damaged cache: rebuild it
                if path.exists():
                    log.warning("cached %s is unreadable (%s); exporting again", path, first)
                # Shown on a terminal too (warning level): the first scan on a machine waits
                # here once, about 15 CPU-seconds at 512x256 and 25 at 1024x512 on a 2-core
                # EPYC; every later run opens the cached file in about a second.
                log.warning("first use of %s at %dx%d: exporting and compiling the segmenter "
                            "once (cached in %s)", self.runtime, *size_wh, path.parent,
                            extra={"event": "runtime_export"})
                try:
                    _EXPORTERS[self.runtime](self.model, size_wh, path)
                    self._runners[size_wh] = self._open(path)
                except Exception as e:
                    first_line = str(e).splitlines()[0] if str(e) else ""
                    raise ModelError(f"--runtime {self.runtime}: cannot export or load the "
                                     f"segmenter ({type(e).__name__}: {first_line})") from e
        return self._runners[size_wh]

    def _open(self, path: Path):
        if self.runtime == "openvino":
            return OpenVinoRunner(path, self.precision, self.threads)
        return OnnxRuntimeRunner(path, self.precision, self.threads, self.device)

    @property
    def effective_precision(self) -> str:
        """The precision the runtime really runs (see OpenVinoRunner); needs one size opened."""
        return next(iter(self._runners.values())).effective if self._runners else self.precision

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        return self.runner((int(w), int(h)))(x)


# --- the object detector: an ONNX file reshaped and compiled by OpenVINO --------------------

def detector_cache_path(cache_dir: Path, model_key: str, size: int, max_batch: int) -> Path:
    """Where the detector reshaped to ``size`` x ``size`` and batches up to ``max_batch`` is
    cached (``.xml`` + ``.bin``), beside the segmenter's exports."""
    ver = runtime_version("openvino").replace("/", "_").replace(" ", "_")
    return (Path(cache_dir) / "runtimes"
            / f"{model_key}-{size}x{size}-b{max_batch}-openvino-{ver}-fp32.xml")


def _reshape_detector(onnx_path: Path, size: int, max_batch: int, path: Path) -> None:
    """Read the ONNX detector, give its input (N, 3, size, size) with N in 1..max_batch, and
    save it to ``path`` atomically (the .bin before the .xml, as the segmenter's)."""
    import openvino as ov

    model = ov.Core().read_model(str(onnx_path))
    batch = ov.Dimension(1) if max_batch == 1 else ov.Dimension(1, max_batch)  # 1: a static shape
    model.reshape({model.inputs[0]: ov.PartialShape([batch, 3, size, size])})
    with atomic_file(path) as tmp_xml, atomic_file(path.with_suffix(".bin")) as tmp_bin:
        ov.save_model(model, str(tmp_xml), compress_to_fp16=False)
        os.replace(tmp_xml.with_suffix(".bin"), tmp_bin)


def compile_detector(onnx_path: Path, model_key: str, size: int, max_batch: int,
                     cache_dir: Path, threads: int):
    """The detector compiled by OpenVINO on the CPU for (N, 3, size, size) float32 BGR input
    with N in 1..max_batch; the reshaped model is cached (:func:`detector_cache_path`) and a
    cache that cannot be read is rebuilt. ModelError when neither works."""
    import openvino as ov

    path = detector_cache_path(cache_dir, model_key, size, max_batch)
    core = ov.Core()
    props = {"INFERENCE_PRECISION_HINT": "f32", "INFERENCE_NUM_THREADS": max(1, threads),
             "PERFORMANCE_HINT": "LATENCY"}
    try:
        return core.compile_model(core.read_model(str(path)), "CPU", props)
    except Exception as first:  # noqa: BLE001 - a missing or damaged cache: rebuild it
        if path.exists():
            log.warning("cached %s is unreadable (%s); reshaping again", path, first)
    try:
        _reshape_detector(Path(onnx_path), size, max_batch, path)
        return core.compile_model(core.read_model(str(path)), "CPU", props)
    except Exception as e:
        first_line = str(e).splitlines()[0] if str(e) else ""
        raise ModelError(f"cannot reshape or compile the detector {onnx_path} at {size}x{size} "
                         f"({type(e).__name__}: {first_line})") from e
