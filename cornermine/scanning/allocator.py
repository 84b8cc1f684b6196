"""Keep a scan's memory flat under glibc's per-thread malloc arenas.

A scan allocates arrays of 0.1 to 30 MB in three threads (decode, segmenter, scoring) and
frees many of them in another. glibc gives each thread its own arena (up to 8 per core), and
memory freed into one is reused by that arena alone, so the resident memory of a default scan
of a 221-frame clip climbed in a saw-tooth of about 150 MB between trims. Two arenas keep the
same speed and about 50 MB less peak (976 -> 910-937 MiB, 2-core EPYC). ``MALLOC_ARENA_MAX``
set by the user wins; other C libraries are left as they are.
"""

from __future__ import annotations

import ctypes
import logging
import os
import platform

log = logging.getLogger(__name__)

SCAN_ARENAS = 2
_M_ARENA_MAX = -8  # glibc's mallopt parameter number (malloc.h)
_done = False


def limit_malloc_arenas(arenas: int = SCAN_ARENAS) -> bool:
    """Cap glibc's malloc arenas for threads created from now on (once per process); True
    when the cap was set, False elsewhere (not glibc, or MALLOC_ARENA_MAX given)."""
    global _done
    if _done or "MALLOC_ARENA_MAX" in os.environ or platform.libc_ver()[0] != "glibc":
        return False
    try:
        ok = bool(ctypes.CDLL(None).mallopt(_M_ARENA_MAX, int(arenas)))
    except (OSError, AttributeError):
        ok = False
    _done = ok
    log.debug("malloc arenas capped at %d: %s", arenas, ok)
    return ok
