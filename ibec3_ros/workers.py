"""Windows run through the pipeline in worker processes, for the live node.

Python runs one thread at a time per process. With the pipeline in the node's own
process, its callbacks, the decoding, the drawing and every camera's windows share one
core whatever the machine has: a rig of two DAVIS346 at 1.3 M events/s each skipped 71
of 159 instants on this project's 2-core machine (in worker processes: 1), with a median
latency of 116 ms (63 ms; docs/benchmarks.md). In worker processes each camera's
windows run on a core of their own and the node's process keeps the rest.

Each feeder's worker thread hands one window at a time to :class:`WindowWorkers` and
waits for its result, so a camera's windows are still processed in order, each with the
velocity of the one before as its warm start: the results are those of the node's own
process, bit for bit (tests). The session (views, counters, calibration) stays in the
node's process; only a window's events go out and its
:class:`~ibec3_ros.core.pipeline.WindowResult` comes back.

A worker process that dies (out of memory, a crash in a library) costs the windows it
had: they are counted as worker errors, new workers are started, and nothing gathered is
lost.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import threading
from typing import Callable

from .config import Ibec3Config
from .core.events import EventWindow
from .core.pipeline import WindowResult, process_window

__all__ = ['WindowWorkers', 'WorkerDied', 'worker_count']


class WorkerDied(RuntimeError):
    """A worker process died while it had the window; new ones were started."""


def worker_count(setting: int, event_cameras: int, cameras: int) -> int:
    """Worker processes for the ``worker_processes`` parameter and a node of ``cameras``
    cameras, ``event_cameras`` of them event cameras. -1: one per event camera of a rig
    (two cameras or more, frame cameras included: their boards are found in the node's
    process), at most the cores this process may use; none for one camera alone
    (measured at 3 M events/s: a DAVIS346's windows in a worker were dropped as often as
    in the node's process, the window's own cost being the limit there,
    docs/benchmarks.md)."""
    if setting >= 0:
        return setting
    if cameras < 2:
        return 0
    cores = len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else os.cpu_count()
    return max(1, min(event_cameras, cores or 1))


# prctl(2): the signal a process gets when its parent dies.
_PR_SET_PDEATHSIG = 1


def _init_worker(started) -> None:
    # The node stops its workers itself; a Ctrl-C reaches the whole process group.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A node killed outright (SIGKILL) cannot stop them: they go with it (Linux).
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):   # pragma: no cover - not Linux
        pass
    if os.getppid() == 1:               # the node died before the line above
        os._exit(0)
    import cv2
    cv2.setNumThreads(1)     # one core per worker, as the node's own thread
    from .runtime import keep_freed_memory
    keep_freed_memory()
    started.put(os.getpid())


def _nothing(_) -> None:
    pass


class WindowWorkers:
    """Worker processes running :func:`~ibec3_ros.core.pipeline.process_window`.

    Started at once (spawned: the node's process has DDS threads, which a fork would
    copy in an unknown state); each imports the pipeline before its first window.

    Parameters
    ----------
    processes : int
        How many (at least 1).
    on_ready : callable, optional
        Called with the workers' process IDs once every one has started (from a thread
        of its own; again after a restart).
    """

    def __init__(self, processes: int,
                 on_ready: Callable[[list[int]], None] | None = None) -> None:
        self.processes = max(1, int(processes))
        self.on_ready = on_ready
        self.restarts = 0
        self._lock = threading.Lock()
        self._executor = self._start()

    def _start(self):
        from concurrent.futures import ProcessPoolExecutor
        context = multiprocessing.get_context('spawn')
        started = context.SimpleQueue()
        executor = ProcessPoolExecutor(self.processes, mp_context=context,
                                       initializer=_init_worker, initargs=(started,))
        for _ in range(self.processes):
            executor.submit(_nothing, None)   # every worker starts now, not at the first window

        def wait_ready():
            pids = [started.get() for _ in range(self.processes)]
            if self.on_ready is not None:
                self.on_ready(pids)
        threading.Thread(target=wait_ready, name='ibec3_workers_ready', daemon=True).start()
        return executor

    def process_window(self, window: EventWindow, config: Ibec3Config,
                       **kwargs) -> WindowResult:
        """:func:`~ibec3_ros.core.pipeline.process_window` in a worker process.

        Raises
        ------
        WorkerDied
            The worker died with the window (new workers are started).
        RuntimeError
            The workers were closed.
        """
        from concurrent.futures.process import BrokenProcessPool
        with self._lock:
            executor = self._executor
        if executor is None:
            raise RuntimeError('the window workers are closed')
        try:
            return executor.submit(process_window, window, config, **kwargs).result()
        except BrokenProcessPool as err:
            with self._lock:
                if self._executor is executor:      # the first to see it starts new ones
                    self.restarts += 1
                    executor.shutdown(wait=False, cancel_futures=True)
                    self._executor = self._start()
            raise WorkerDied('a window worker process died (out of memory, or a crash in '
                             'a library); its window is lost, new workers started') from err

    def close(self) -> None:
        """Stop the workers (a window they are running is let finish)."""
        with self._lock:
            executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> 'WindowWorkers':
        return self

    def __exit__(self, *exc) -> None:
        self.close()
