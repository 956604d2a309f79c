"""How a process of ibec3_ros is set up: done by its entry points, never at import.

- The pipeline works on one thread by design (the node's worker). OpenBLAS's own
  threads spin-wait after every small numpy dot product and took the machine's second
  core from DDS and the camera driver (measured: 100 % of a core, and windows dropped in
  the node). ``OPENBLAS_NUM_THREADS`` must be set before numpy is first imported, so
  the console scripts start here (:func:`ibec3`, :func:`ibec3_node`) and import the
  rest after, as ``python -m ibec3_ros.cli`` does; the Makefile sets it for the demo,
  the tests and the benchmarks. Without it the offline bench's ``ibec3 calibrate`` took
  15-21 s instead of 8 (both cores busy, twice the CPU time: the pool's workers and
  OpenBLAS's threads spinning against each other).
- Freed numpy buffers are kept in the process heap (glibc), so hot loops do not
  page-fault (:func:`keep_freed_memory`). The pipeline allocates many temporaries of
  0.1-1 MB per window (vote indices, weights, images). glibc serves blocks above its
  mmap threshold with fresh mmap() calls and returns them on free, so every such
  temporary costs page faults: measured on a 100k-event window, 2.8 ms -> 1.4 ms per
  contrast evaluation once the threshold is raised.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

__all__ = ['keep_freed_memory', 'single_threaded_blas', 'ibec3', 'ibec3_node']


def single_threaded_blas() -> None:
    """One OpenBLAS thread, unless the environment says otherwise (before numpy loads)."""
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


def ibec3():
    """The ``ibec3`` console script."""
    single_threaded_blas()
    from .cli import main
    return main()


def ibec3_node():
    """The ``ibec3_node`` console script."""
    single_threaded_blas()
    from .node import main
    return main()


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
