"""Keep freed numpy buffers in the process heap (glibc), so hot loops do not page-fault.

The pipeline allocates many temporaries of 0.1-1 MB per window (vote indices, weights,
images). glibc serves blocks above its mmap threshold with fresh mmap() calls and
returns them on free, so every such temporary costs page faults: measured on a 100k-
event window, 2.8 ms -> 1.4 ms per contrast evaluation once the threshold is raised.
Entry points (node, command line, benchmarks) call :func:`keep_freed_memory` once.
"""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ['keep_freed_memory']

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def keep_freed_memory(mmap_threshold_bytes: int = 64 << 20,
                      trim_threshold_bytes: int = 256 << 20) -> bool:
    """Raise glibc's mmap and trim thresholds; return False where that is not possible."""
    name = ctypes.util.find_library('c')
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # pragma: no cover - a C library without mallopt
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold_bytes)) == 1
    return mallopt(_M_TRIM_THRESHOLD, int(trim_threshold_bytes)) == 1 and ok
