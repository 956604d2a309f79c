"""Calibrating from recordings: the same session as the node, fed from bags (rosbags) or
from recordings of other kinds (:mod:`ibec3_ros.io.recordings`), one or several at once."""

from __future__ import annotations

from dataclasses import dataclass, field
import logging
import multiprocessing
import os
from pathlib import Path
import time
from typing import Callable

from .config import Ibec3Config
from .core.calibration import CalibrationResult
from .core.events import WindowCutter
from .core.pipeline import CalibrationSession
from .driver import SessionDriver
from .errors import BagError, CalibrationError, RecordingError
from .io.bag import find_event_topic, iter_event_batches, open_bag
from .io.decode import EventStreamDecoder
from .io.recordings import ReadReport, iter_recording, recording_kind
from .results import window_counts

__all__ = ['OfflineRun', 'process_bag', 'process_inputs', 'calibrate_run', 'calibrate_bag',
           'WorkerPool', 'default_jobs', 'first_event_ns']

log = logging.getLogger(__name__)


@dataclass
class OfflineRun:
    """A bag processed window by window.

    Attributes
    ----------
    session : CalibrationSession or None
        Views and counters (None if the bag had no decodable events).
    decoder : EventStreamDecoder or None
        The bag's decoder and its counters (None for other recordings).
    topic : str or None
        The bag's event topic (None for other recordings).
    msgtype : str or None
    seconds : float
        Wall time spent.
    result : CalibrationResult or None
        Set by :func:`calibrate_bag`.
    read_error : str or None
        Why reading stopped early (a corrupt bag); what was read before is used.
    inputs : list of dict
        Each input: ``path``, ``kind`` (:data:`~ibec3_ros.io.recordings.RECORDING_KINDS`),
        ``windows`` and ``views_added`` (views it brought).
    """

    session: CalibrationSession | None
    decoder: EventStreamDecoder | None
    topic: str | None
    msgtype: str | None
    seconds: float
    result: CalibrationResult | None = None
    read_error: str | None = None
    inputs: list = field(default_factory=list)


# A worker starts this long before its share of a bag, so that its first windows are
# cut and warmed up (the last velocity, the last sharp window) as in a single pass.
LEAD_IN_S = 1.0


@dataclass(frozen=True)
class _Share:
    """One worker's part of a bag: the messages received in [start_ns, stop_ns) are its
    count, the windows of grid index [first_index, stop_index) its results (grid:
    :class:`~ibec3_ros.core.events.WindowCutter`'s ``origin_ns``). It decodes from
    :data:`LEAD_IN_S` earlier and on past ``stop_ns`` until window ``stop_index - 1`` is
    made: the windows at its edges are those of one pass over the whole bag."""

    start_ns: int
    stop_ns: int
    origin_ns: int
    first_index: int
    stop_index: int | None


def _process_range(path: str | Path, config: Ibec3Config, topic: str | None,
                   share: _Share | None, keep_results: bool, on_messages: Callable,
                   origin_ns: int | None = None):
    """Decode a bag's messages (all, or ``share``'s), window and process them.

    ``on_messages(done, total, session)`` is called as messages are decoded. Returns
    (topic info, decoder, driver, read error or None); the decoder counted the share's
    messages only. ``origin_ns``: the window grid of a whole pass (without a share).
    """
    reader = open_bag(path)
    driver = SessionDriver(config, keep_results=keep_results,
                           origin_ns=origin_ns if share is None else share.origin_ns)
    read_error = None
    try:
        info = find_event_topic(reader, topic)

        def new_decoder():
            return EventStreamDecoder(info.msgtype, width=config.sensor_width,
                                      height=config.sensor_height)

        def share_done() -> bool:
            return (share is not None and share.stop_index is not None
                    and driver.cutter.next_index >= share.stop_index)
        decoder = new_decoder()
        if share is None:
            phases = [(None, None, decoder)]
        else:
            phases = [(share.start_ns - int(LEAD_IN_S * 1e9), share.start_ns, new_decoder()),
                      (share.start_ns, share.stop_ns, decoder),
                      (share.stop_ns, None, new_decoder())]
        try:
            for start_ns, stop_ns, phase_decoder in phases:
                for batch in iter_event_batches(reader, info, decoder=phase_decoder,
                                                start_ns=start_ns, stop_ns=stop_ns):
                    driver.feed(batch)
                    if phase_decoder is decoder:
                        on_messages(decoder.counters.messages, info.count, driver.session)
                    if share_done():
                        break
                if share_done():
                    break
        except BagError as err:
            if driver.session is None or 'corrupt' not in str(err):
                raise
            read_error = str(err)
            log.warning('%s; calibrating from what was read before', err)
    finally:
        reader.close()
    return info, decoder, driver, read_error


def _first_event_ns(reader, info, config: Ibec3Config, start_ns: int) -> int | None:
    """Time (ns, the stream's clock) of the first event in the messages received from
    ``start_ns`` on; None if there is none."""
    for batch in iter_event_batches(reader, info, width=config.sensor_width,
                                    height=config.sensor_height, start_ns=start_ns):
        if len(batch):
            return batch.t0_ns + int(round(float(batch.t.min()) * 1e9))
    return None


def first_event_ns(path: str | Path, config: Ibec3Config, topic: str | None = None
                   ) -> int | None:
    """Time (ns, the recording's clock) of a recording's first event (a bag's: of its
    event topic ``topic``); None if it has none."""
    if recording_kind(path) != 'rosbag2':
        for batch in iter_recording(path, width=config.sensor_width,
                                    height=config.sensor_height):
            if len(batch):
                return batch.t0_ns + int(round(float(batch.t.min()) * 1e9))
        return None
    reader = open_bag(path)
    try:
        return _first_event_ns(reader, find_event_topic(reader, topic), config,
                               reader.start_time)
    finally:
        reader.close()


def _shares(path: str | Path, config: Ibec3Config, topic: str | None, jobs: int,
            origin_ns: int | None = None):
    """The bag's topic and its time ranges for ``jobs`` workers (:class:`_Share`), on
    the grid of ``origin_ns`` (default: the first event)."""
    reader = open_bag(path)
    try:
        info = find_event_topic(reader, topic)
        first, last = reader.start_time, reader.end_time
        edges = [first + (last + 1 - first) * k // jobs for k in range(jobs + 1)]
        starts = [_first_event_ns(reader, info, config, edge) for edge in edges[:-1]]
    finally:
        reader.close()
    if starts[0] is None:
        return info, []
    origin = starts[0] if origin_ns is None else min(origin_ns, starts[0])
    step_ns = WindowCutter(config.window_s, config.window_overlap).step_ns
    # The first share's first window starts at or before its first event; the others'
    # first windows are those a single pass would make first from their start on.
    first_index = [(starts[0] - origin) // step_ns] + [
        None if t is None else -(-(t - origin) // step_ns) for t in starts[1:]]
    shares = []
    for k in range(jobs):
        if first_index[k] is None:
            break
        stop = first_index[k + 1] if k + 1 < jobs else None
        shares.append(_Share(edges[k], edges[k + 1], origin, first_index[k], stop))
    return info, shares


# Set in each worker process by WorkerPool: messages decoded so far, one slot per worker.
_WORKER_PROGRESS = None
_WORKER_SLOT = None


def _init_worker(progress, slots) -> None:
    global _WORKER_PROGRESS, _WORKER_SLOT
    _WORKER_PROGRESS = progress
    with slots.get_lock():
        _WORKER_SLOT = slots.value
        slots.value += 1


def _share(task):
    """One worker's share of a bag (:class:`_Share`): its windows as light results."""
    path, config, topic, share = task

    def on_messages(done, total, session):
        if _WORKER_PROGRESS is not None:
            _WORKER_PROGRESS[_WORKER_SLOT] = done
    info, decoder, driver, read_error = _process_range(
        path, config, topic, share, True, on_messages)
    stop = share.stop_index if share.stop_index is not None else float('inf')
    sizes = [(size, [r for r in s.take_results() if share.first_index <= r.index < stop])
             for size, s in driver.sessions.items()]
    return info, decoder.counters, sizes, read_error


def _recording_share(task):
    """One recording (not a bag) decoded and processed: its sensor size, its windows as
    light results (None, [] without events) and what its reader left out
    (:class:`~ibec3_ros.io.recordings.ReadReport`)."""
    path, config, origin_ns = task
    driver = SessionDriver(config, keep_results=True, origin_ns=origin_ns)
    report = ReadReport()
    for batch in iter_recording(path, width=config.sensor_width, height=config.sensor_height,
                                report=report):
        driver.feed(batch)
    session = driver.one_camera(str(path))
    if session is None:
        return None, [], report
    return (session.width, session.height), session.take_results(), report


def process_inputs(paths: list[str | Path], config: Ibec3Config, *, topic: str | None = None,
                   progress: Callable[[int, int, CalibrationSession | None], None] | None = None,
                   pool: 'WorkerPool | None' = None, keep_results: bool = False,
                   origin_ns: int | None = None) -> OfflineRun:
    """Run every window of one or more recordings through one session.

    Each input is recognized by its content (:func:`~ibec3_ros.io.recordings.recording_kind`):
    a bag goes through :func:`process_bag`, any other recording through its reader. All
    must come from one camera (one sensor size). With several inputs, ``progress`` counts
    inputs done; the ``pool``'s workers take one input each. ``origin_ns``: a window
    start on every input's clock (the cameras of a rig cut windows on one grid).

    Raises
    ------
    RecordingError, BagError
        An input of no supported kind or unreadable, no events, or sensor sizes that differ.
    """
    paths = [Path(p) for p in paths]
    kinds = [recording_kind(p) for p in paths]     # every input checked before any work
    if len(paths) == 1 and kinds[0] == 'rosbag2':
        run = process_bag(paths[0], config, topic=topic, progress=progress, pool=pool,
                          keep_results=keep_results, origin_ns=origin_ns)
        run.inputs = [{'path': str(paths[0]), 'kind': 'rosbag2',
                       'windows': run.session.stats.windows_processed,
                       'views_added': run.session.stats.views_added,
                       **({'read_error': run.read_error} if run.read_error else {})}]
        return run
    start = time.perf_counter()
    done = 0

    def step(session):
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, len(paths), session)

    recordings = [p for p, k in zip(paths, kinds) if k != 'rosbag2']
    tasks = [(p, config, origin_ns) for p in recordings]
    shares = iter(pool.map(_recording_share, tasks) if pool is not None and pool.parallel
                  else map(_recording_share, tasks))
    session: CalibrationSession | None = None
    decoder = None
    read_error = None
    run_topic = run_type = None
    inputs = []
    for path, kind in zip(paths, kinds):
        read = {}
        if kind == 'rosbag2':
            part = process_bag(path, config, topic=topic, keep_results=True,
                               origin_ns=origin_ns)
            size = (part.session.width, part.session.height)
            results = part.session.take_results()
            decoder, read_error = part.decoder, read_error or part.read_error
            run_topic, run_type = part.topic, part.msgtype
            read = {'read_error': part.read_error} if part.read_error else {}
        else:
            size, results, report = next(shares)
            read = report.as_dict()
        if size is None:
            raise RecordingError(f'{path} holds no events')
        if session is None:
            session = CalibrationSession(config, *size, keep_results=keep_results)
        elif size != (session.width, session.height):
            raise RecordingError(
                f'{path} comes from a {size[0]}x{size[1]} sensor, the inputs before it from '
                f'{session.width}x{session.height}: one camera per calibration')
        before = session.stats.views_added
        for r in results:
            session.record(r)
        inputs.append({'path': str(path), 'kind': kind, 'windows': len(results),
                       'views_added': session.stats.views_added - before, **read})
        step(session)
    return OfflineRun(session, decoder, run_topic, run_type, time.perf_counter() - start,
                      read_error=read_error, inputs=inputs)


def default_jobs() -> int:
    """Worker processes for offline work: the machine's cores, at most 4."""
    return max(1, min(4, os.cpu_count() or 1))


def process_bag(path: str | Path, config: Ibec3Config, *, topic: str | None = None,
                progress: Callable[[int, int, CalibrationSession | None], None] | None = None,
                pool: 'WorkerPool | None' = None, keep_results: bool = False,
                origin_ns: int | None = None) -> OfflineRun:
    """Run every window of a bag's event topic through the pipeline.

    With a parallel ``pool``, its workers take one time range of the bag each (decoding
    and processing it, :class:`_Share`), and their windows are merged in time order into
    one session: the same windows, cut and processed as in one pass.

    Parameters
    ----------
    path : path
        Bag folder, .db3 or .mcap.
    config : Ibec3Config
    topic : str, optional
        Event topic; found automatically when the bag has exactly one.
    progress : callable, optional
        Called with (messages done, messages total, session) as the work goes on.
    pool : WorkerPool, optional
        Worker processes (None or one job: all in this process).
    keep_results : bool
        Keep every window's (light) result in the session, for
        :meth:`~ibec3_ros.core.pipeline.CalibrationSession.take_results`.
    origin_ns : int, optional
        A window start (ns, the bag's clock): windows on the grid of another stream
        (default: the first event's).

    Raises
    ------
    BagError
        Unreadable bag, or no usable event topic.
    RecordingError
        The sensor size changes within the bag.
    """
    start = time.perf_counter()
    if pool is None or not pool.parallel:
        info, decoder, driver, read_error = _process_range(
            path, config, topic, None, keep_results, progress or (lambda *_: None), origin_ns)
        session = driver.one_camera(info.name)
    else:
        info, ranges = _shares(path, config, topic, pool.jobs, origin_ns)
        tasks = [(path, config, info.name, share) for share in ranges]
        shares = pool.map(_share, tasks, on_wait=None if progress is None else
                          lambda done: progress(done, info.count, None))
        sizes = {size for _, _, parts, _ in shares for size, _ in parts}
        if len(sizes) > 1:
            raise RecordingError(f'the sensor size changes within {info.name} '
                                 f'({", ".join(f"{w}x{h}" for w, h in sorted(sizes))}): one '
                                 'camera per calibration (split the recording, or set '
                                 'sensor_width and sensor_height)')
        decoder = EventStreamDecoder(info.msgtype)
        for _, counters, _, _ in shares:
            decoder.counters.add(counters)
        read_error = next((e for *_, e in shares if e), None)
        if read_error is None and decoder.counters.messages < info.count:
            read_error = (f'the bag is corrupt: {decoder.counters.messages} of the '
                          f'{info.count} messages of {info.name} it declares could be read')
            log.warning('%s; calibrating from what was read', read_error)
        session = None
        if sizes:
            session = CalibrationSession(config, *sizes.pop(), keep_results=keep_results)
            results = sorted((r for _, _, parts, _ in shares for _, rs in parts for r in rs),
                             key=lambda r: r.t_ref_ns)
            for r in results:
                session.record(r)
        if progress is not None:
            progress(info.count, info.count, session)
    if session is None:
        c = decoder.counters
        raise BagError(f'{info.name} in {path} holds no decodable events '
                       f'({c.messages} messages: {c.bad_messages} bad, '
                       f'{c.unknown_encoding} of unknown encoding, '
                       f'{sum(c.dropped_events.values())} events dropped)')
    return OfflineRun(session, decoder, info.name, info.msgtype, time.perf_counter() - start,
                      read_error=read_error)


def _started(_) -> int:
    return os.getpid()


class WorkerPool:
    """Worker processes for :func:`process_inputs`, :func:`process_bag` and the views'
    refinement, as a context; passed to them explicitly.

    The workers are forked when the context is entered, before this process starts
    threads or reads anything, so they start at once (no imports) and safely. A worker
    that dies (a crash in a third-party decoder, the out-of-memory killer) fails the
    run with a :class:`~ibec3_ros.errors.RecordingError`; nothing waits for it forever.

    Parameters
    ----------
    jobs : int
        Worker processes; 1 runs everything in this process.
    """

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, int(jobs))
        self._executor = None
        self._progress = None

    @property
    def parallel(self) -> bool:
        return self._executor is not None

    def __enter__(self) -> 'WorkerPool':
        if self.jobs > 1:
            from concurrent.futures import ProcessPoolExecutor
            context = multiprocessing.get_context('fork')
            self._progress = context.Array('q', self.jobs, lock=False)
            slots = context.Value('i', 0)
            self._executor = ProcessPoolExecutor(self.jobs, mp_context=context,
                                                 initializer=_init_worker,
                                                 initargs=(self._progress, slots))
            # Fork every worker now, while this process has no other thread.
            list(self._executor.map(_started, range(self.jobs)))
        return self

    def map(self, fn, items, *, on_wait: Callable[[int], None] | None = None) -> list:
        """``[fn(item) for item in items]`` in the workers (here without them);
        ``on_wait(messages done by all workers)`` every 0.2 s meanwhile.

        Raises
        ------
        RecordingError
            A worker process died.
        """
        if self._executor is None:
            return list(map(fn, items))
        from concurrent.futures import FIRST_EXCEPTION, wait
        from concurrent.futures.process import BrokenProcessPool
        for k in range(self.jobs):
            self._progress[k] = 0
        futures = [self._executor.submit(fn, item) for item in items]
        try:
            while True:
                done, pending = wait(futures, timeout=0.2, return_when=FIRST_EXCEPTION)
                if on_wait is not None:
                    on_wait(int(sum(self._progress[:self.jobs])))
                if not pending or any(f.exception() is not None for f in done):
                    break
            return [f.result() for f in futures]
        except BrokenProcessPool as err:
            raise RecordingError('a worker process died (out of memory, or a crash in a '
                                 'decoder); run with -j 1 to see where') from err
        finally:
            for f in futures:
                f.cancel()

    def __exit__(self, *exc) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None


def calibrate_run(run: OfflineRun, config: Ibec3Config, pool: 'WorkerPool | None' = None
                  ) -> OfflineRun:
    """Calibrate from the views of a processed bag (sets ``run.result``); see
    :func:`calibrate_bag`.

    Raises
    ------
    CalibrationError
        With ``details``: the windows' counts, rejections and hints.
    """
    session = run.session
    start = time.perf_counter()
    if len(session.views) < config.min_views:
        cov = session.coverage()
        raise CalibrationError(f'only {len(session.views)} views from '
                               f'{session.stats.windows_processed} windows: {cov.missing}',
                               window_counts(session))
    try:
        run.result = session.calibrate(require_ready=False,
                                       map_views=pool.map if pool is not None else map)
    except CalibrationError as err:
        raise CalibrationError(str(err), window_counts(session)) from err
    run.seconds += time.perf_counter() - start
    return run


def calibrate_bag(path: str | Path, config: Ibec3Config, *, topic: str | None = None,
                  progress: Callable[[int, int, CalibrationSession | None], None] | None = None,
                  jobs: int = 1) -> OfflineRun:
    """Process a bag and calibrate from its views.

    A recording is what it is, so calibration runs once there are ``min_views`` views
    even if the coverage bars are not full (the caller can warn about it).

    ``jobs``: worker processes for the windows and the views' refinement.

    Raises
    ------
    BagError, CalibrationError
    """
    with WorkerPool(jobs) as pool:
        run = process_bag(path, config, topic=topic, progress=progress, pool=pool)
        return calibrate_run(run, config, pool)
