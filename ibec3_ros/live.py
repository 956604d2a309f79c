"""Live calibration without ROS: what the node's callbacks and worker threads share.

:class:`LiveFeeder` takes serialized event messages as they arrive (:meth:`~LiveFeeder.push`
only appends, so a subscription callback returns at once), and its workers
(:meth:`~LiveFeeder.work`) decode them, cut sliding windows and run each window through a
:class:`~ibec3_ros.core.pipeline.CalibrationSession`. Memory is bounded three ways, and
every drop is counted:

- raw messages beyond ``buffer_max_events`` worth of bytes, or older than
  ``buffer_max_s``, are dropped oldest first (``messages_dropped``);
- events waiting for their window beyond ``buffer_max_events`` are dropped oldest first
  (``events_dropped``);
- windows waiting for a worker beyond ``max_pending_windows``, or holding more than
  ``buffer_max_events`` events together, are dropped oldest first (``windows_dropped``):
  whole windows, so what is processed stays current and the feeder never falls behind
  without bound; windows asked at given times (:meth:`~LiveFeeder.window_at`) wait
  behind them, at most ``buffer_max_s`` of the stream and ``buffer_max_events`` events
  (``windows_at_missed``).

:meth:`~LiveFeeder.status` reports all of it; :meth:`~LiveFeeder.calibrate` is what the
node's ``~/calibrate`` does. The node (:mod:`ibec3_ros.node`) is glue around this class,
as ROS's camera_calibration keeps its calibrator apart from its node.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, field
import logging
from pathlib import Path
import threading
import time
from typing import Callable

import numpy as np

from .config import Ibec3Config
from .core.camera_info import CameraInfo, write_camera_info
from .core.events import EventBatch, EventWindow, window_between
from .core.pipeline import CalibrationSession, WindowResult, process_window
from .driver import SessionDriver
from .errors import CalibrationError, CameraInfoError
from .io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET
from .io.decode import EventStreamDecoder
from .results import (ARCHIVE_NAME, calibration_summary, coverage_note, session_hints,
                      write_calibration_data)
from .workers import WindowWorkers

__all__ = ['LiveFeeder', 'FeederCounters', 'StatusReport', 'CalibrationOutcome', 'OK', 'WARN',
           'ERROR']

log = logging.getLogger(__name__)

# diagnostic_msgs/DiagnosticStatus levels.
OK, WARN, ERROR = 0, 1, 2

# Bytes per event of each message type, to bound the raw buffer by an event count
# (EventPacket encodings take 2-8 bytes per event; 4 is a middle).
_BYTES_PER_EVENT = {DVS_EVENT_ARRAY: 16, EVENT_PACKET: 4}
# Messages decoded in one go by a worker: small enough that the windows they complete
# are known to within a few messages' arrival, large enough to amortize per-call costs.
_DRAIN_CHUNK = 64
# Decoded events kept for windows asked at given times (a frame camera's frames, once
# its board is found on them: tens of milliseconds after the frame), seconds.
WINDOW_AT_HISTORY_S = 0.5
# Asked windows waiting for the stream to pass their end, at most (the oldest let go).
_MAX_ASKED = 1000


@dataclass
class FeederCounters:
    """What the feeder has received, dropped and done (all cumulative)."""

    messages_received: int = 0
    messages_dropped: int = 0
    events_dropped: int = 0
    windows_received: int = 0
    windows_skipped: int = 0
    windows_dropped: int = 0
    worker_errors: int = 0
    sensor_changes: int = 0
    windows_at_asked: int = 0
    windows_at_missed: int = 0


@dataclass(frozen=True)
class StatusReport:
    """One diagnostic status: level (OK, WARN, ERROR), message and key/value pairs."""

    level: int
    message: str
    values: list[tuple[str, str]]
    ready: bool = False


@dataclass(frozen=True)
class CalibrationOutcome:
    """What ``~/calibrate`` answers: success, a message, and the result when there is one."""

    success: bool
    message: str
    info: CameraInfo | None = None
    path: Path | None = None


class _RateCounter:
    """Events per second over the last few seconds."""

    def __init__(self, span_s: float = 2.0, clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.span_s = span_s
        self.clock = clock
        self.samples: deque[tuple[float, int]] = deque()

    def add(self, count: int) -> None:
        now = self.clock()
        self.samples.append((now, count))
        while self.samples and now - self.samples[0][0] > self.span_s:
            self.samples.popleft()

    def rate(self) -> float:
        samples = list(self.samples)
        if len(samples) < 2:
            return 0.0
        span = samples[-1][0] - samples[0][0]
        return sum(c for _, c in samples[1:]) / span if span > 0 else 0.0


@dataclass
class _Pending:
    """A window waiting for a worker, and when the message that completed it arrived."""

    window: EventWindow
    arrived_s: float = field(compare=False)


class LiveFeeder:
    """Raw event messages in; windows decoded, cut, processed and counted.

    Parameters
    ----------
    config : Ibec3Config
    msgtype : str
        Message type of the subscription (``dvs_msgs/msg/EventArray`` or
        ``event_camera_msgs/msg/EventPacket``).
    clock : callable
        Monotonic clock in seconds (tests pass their own).
    ros_clock : callable
        ROS time in nanoseconds (the node's clock), to stamp results in ROS time when
        the stream's clock is the sensor's own (evt3).
    grid_origin : callable, optional
        The window grid's origin (ns) for a stream whose first event is at the time
        given (ns): the cameras of a rig share one, so that a window index is one
        instant in every camera (:mod:`ibec3_ros.live_rig`). Default: the first event.
    keep_window : callable, optional
        Whether to process the window of an index; the others are counted
        (``windows_skipped``) and let go at once. A rig's cameras skip the same
        instants (:mod:`ibec3_ros.live_rig`) rather than each dropping its own.
    workers : WindowWorkers, optional
        Worker processes that run the windows (:mod:`ibec3_ros.workers`); without them
        the worker threads run them in this process.
    on_window_at : callable, optional
        Receives ``(centre_ns, result)`` for every window asked by :meth:`window_at`
        (a rig's frame camera asks for one centred on each frame it found the board on);
        these windows are processed when no window of the grid waits, and do not enter
        the camera's views.

    Thread safety: :meth:`push` may be called from any thread while workers run;
    one worker at a time decodes (decoder and window cutter are sequential), any number
    process windows; counters change under a lock.
    """

    def __init__(self, config: Ibec3Config, msgtype: str, *,
                 clock: Callable[[], float] = time.monotonic,
                 ros_clock: Callable[[], int] = time.time_ns,
                 grid_origin: Callable[[int], int] | None = None,
                 keep_window: Callable[[int], bool] | None = None,
                 workers: WindowWorkers | None = None,
                 on_window_at: Callable[[int, WindowResult], None] | None = None) -> None:
        self.config = config
        self.workers = workers
        self.run = process_window if workers is None else workers.process_window
        self.grid_origin = grid_origin
        self.keep_window = keep_window
        self.msgtype = msgtype
        self.clock = clock
        self.ros_clock = ros_clock
        # ROS time of arrival minus stream time of the newest event, per drained chunk:
        # their minimum is the stream's clock offset plus the smallest transport delay.
        self._offsets_ns: deque[int] = deque(maxlen=256)
        self.decoder = EventStreamDecoder(msgtype, width=config.sensor_width,
                                          height=config.sensor_height)
        self.driver = SessionDriver(config)
        self._lock = threading.Lock()
        self._drain_lock = threading.Lock()
        self._calibrate_lock = threading.Lock()
        self._wake = threading.Event()
        self._raw: deque[tuple[float, bytes]] = deque()
        self._raw_bytes = 0
        self._pending: deque[_Pending] = deque()
        self._pending_events = 0
        self._counters = FeederCounters()
        self._latencies_ms: deque[float] = deque(maxlen=200)
        self._process_ms: deque[float] = deque(maxlen=200)
        self._event_rate = _RateCounter(clock=clock)
        self._last_status: dict[str, int] = {}
        # Windows asked at given times (:meth:`window_at`): the decoded events kept for
        # them, the centres waiting for their events, the windows waiting for a worker.
        self.on_window_at = on_window_at
        self._history: deque[EventBatch] = deque()
        self._history_events = 0
        self._history_from_start = True
        self._asked: list[int] = []
        self._cut_at: deque[tuple[int, EventWindow]] = deque()
        self._cut_at_events = 0

    # ------------------------------------------------------------------ input

    def push(self, data: bytes) -> None:
        """Buffer one serialized message (called by the subscription; never blocks long)."""
        now = self.clock()
        cfg = self.config
        limit_bytes = cfg.buffer_max_events * _BYTES_PER_EVENT[self.msgtype]
        with self._lock:
            self._raw.append((now, data))
            self._raw_bytes += len(data)
            self._counters.messages_received += 1
            while self._raw and (self._raw_bytes > limit_bytes or
                                 now - self._raw[0][0] > cfg.buffer_max_s):
                _, old = self._raw.popleft()
                self._raw_bytes -= len(old)
                self._counters.messages_dropped += 1
        self._wake.set()

    def window_at(self, centre_ns: int) -> None:
        """Ask for a window of ``window_s`` centred on ``centre_ns`` (the stream's
        clock), handed to ``on_window_at`` once processed. It is cut as soon as the
        stream has passed its end, from the events of the last
        :data:`WINDOW_AT_HISTORY_S`; older than that, it is counted as missed."""
        with self._lock:
            self._counters.windows_at_asked += 1
            self._asked.append(int(centre_ns))
            if len(self._asked) > _MAX_ASKED:       # a stream that stopped: no end comes
                del self._asked[0]
                self._counters.windows_at_missed += 1
        self._wake.set()

    def _keep(self, batch: EventBatch) -> None:
        """(Drain's thread.) Keep a decoded batch for asked windows, and forget what is
        older than :data:`WINDOW_AT_HISTORY_S` or beyond ``buffer_max_events``."""
        history = self._history
        span_ns = int(WINDOW_AT_HISTORY_S * 1e9)
        if history and batch.first_ns < history[-1].last_ns - span_ns:
            history.clear()         # the stream's clock went back
            self._history_events, self._history_from_start = 0, False
        history.append(batch)
        self._history_events += len(batch)
        while history and (history[0].last_ns < batch.last_ns - span_ns
                           or self._history_events > self.config.buffer_max_events):
            self._history_events -= len(history.popleft())
            self._history_from_start = False

    def _cut_asked(self) -> None:
        """(Drain's thread.) Cut the asked windows the kept events hold; count those
        they no longer reach."""
        history = self._history
        newest, oldest = history[-1].last_ns, history[0].first_ns
        half = int(round(self.config.window_s * 1e9 / 2))
        with self._lock:
            ready = [c for c in self._asked if c + half <= newest]
            self._asked = [c for c in self._asked if c + half > newest]
        missed = 0
        for centre in ready:
            # Before the kept events: missed, unless they go back to the stream's start
            # (a window there holds what there is, as offline).
            reach = centre - half >= oldest or self._history_from_start
            window = (window_between(list(history), centre - half, centre + half, 0)
                      if reach else None)
            if window is None:
                missed += 1
                continue
            with self._lock:
                self._cut_at.append((centre, window))
                self._cut_at_events += len(window.events)
        # They wait behind the grid's windows (only a rig's calibration needs them, not the
        # person's feedback): as long as the stream's buffer would keep their events.
        oldest_ns = newest - int(round(self.config.buffer_max_s * 1e9))
        with self._lock:
            cut = self._cut_at
            while cut and (cut[0][0] < oldest_ns or (
                    self._cut_at_events > self.config.buffer_max_events and len(cut) > 1)):
                self._cut_at_events -= len(cut.popleft()[1].events)
                missed += 1
        if missed:
            with self._lock:
                self._counters.windows_at_missed += missed

    def process_window_at(self) -> bool:
        """Process the oldest asked window waiting and hand it to ``on_window_at``;
        False when there is none."""
        with self._lock:
            if not self._cut_at:
                return False
            centre, window = self._cut_at.popleft()
            self._cut_at_events -= len(window.events)
        result = self.run(window, self.config)
        if self.on_window_at is not None:
            self.on_window_at(centre, result)
        return True

    def drain(self) -> int:
        """Decode the messages buffered now into pending windows; return how many were cut.

        Only what is buffered when it starts: under a flood, a worker alternates between
        decoding and processing instead of decoding for ever. Only one thread drains at
        a time; a second caller returns 0 at once.
        """
        if not self._drain_lock.acquire(blocking=False):
            return 0
        try:
            with self._lock:
                todo = len(self._raw)
            cut = 0
            while todo > 0:
                with self._lock:
                    n = min(_DRAIN_CHUNK, todo, len(self._raw))
                    chunk = [self._raw.popleft() for _ in range(n)]
                    self._raw_bytes -= sum(len(d) for _, d in chunk)
                if not chunk:
                    break
                todo -= n
                cut += self._cut(chunk)
            return cut
        finally:
            self._drain_lock.release()

    def _cut(self, chunk: list[tuple[float, bytes]]) -> int:
        cfg = self.config
        arrived = chunk[-1][0]
        now_ros = self.ros_clock()
        windows: list[EventWindow] = []
        driver = self.driver
        for batch in self.decoder.decode_many([data for _, data in chunk]):
            self._event_rate.add(len(batch))
            self._offsets_ns.append(now_ros - (batch.t0_ns + int(float(batch.t[-1]) * 1e9)))
            if self.grid_origin is not None and driver.cutter.origin_ns is None and len(batch):
                driver.cutter.origin_ns = self.grid_origin(batch.first_ns)
            changes = driver.size_changes
            cut = driver.push(batch)
            if driver.size_changes != changes:
                # Another camera: what waits for the old one is not processed.
                with self._lock:
                    self._counters.sensor_changes += 1
                    self._counters.windows_dropped += len(self._pending) + len(windows)
                    self._pending.clear()
                    self._pending_events = 0
                windows.clear()
                self._history.clear()
                self._history_events, self._history_from_start = 0, True
            if self.on_window_at is not None and len(batch):
                self._keep(batch)
            windows += cut
            if driver.cutter.pending_events > cfg.buffer_max_events:
                last = batch.t0_ns + int(batch.t[-1] * 1e9)
                dropped = driver.cutter.drop_before(last - int(cfg.buffer_max_s * 1e9))
                with self._lock:
                    self._counters.events_dropped += dropped
        if self._history:
            self._cut_asked()
        received = len(windows)
        if self.keep_window is not None:
            windows = [w for w in windows if self.keep_window(w.index)]
        with self._lock:
            self._counters.windows_received += received
            self._counters.windows_skipped += received - len(windows)
            self._pending.extend(_Pending(w, arrived) for w in windows)
            self._pending_events += sum(len(w.events) for w in windows)
            while len(self._pending) > cfg.max_pending_windows or (
                    self._pending_events > cfg.buffer_max_events and len(self._pending) > 1):
                self._pending_events -= len(self._pending.popleft().window.events)
                self._counters.windows_dropped += 1
        return len(windows)

    # ------------------------------------------------------------------ processing

    def process_next(self) -> tuple[WindowResult, EventWindow] | None:
        """Process the oldest pending window; None when there is none (or no session)."""
        with self._lock:
            if not self._pending:
                return None
            item = self._pending.popleft()
            self._pending_events -= len(item.window.events)
            more = bool(self._pending)
        if more:
            self._wake.set()   # another worker may take the next one
        start = time.perf_counter()
        result = self.driver.process(item.window, self.run)
        if result is None:
            return None
        self._process_ms.append(1e3 * (time.perf_counter() - start))
        self._latencies_ms.append(1e3 * (self.clock() - item.arrived_s))
        return result, item.window

    def step(self) -> list[tuple[WindowResult, EventWindow]]:
        """Drain, then process every pending window (tests and single-threaded use)."""
        self.drain()
        out = []
        while (item := self.process_next()) is not None:
            out.append(item)
        while self.process_window_at():
            pass
        return out

    def work(self, stop: threading.Event,
             on_result: Callable[[WindowResult, EventWindow], None] | None = None,
             on_error: Callable[[Exception], None] | None = None) -> None:
        """Worker loop until ``stop`` is set: drain, process, hand results to ``on_result``.

        An exception is counted (``worker_errors``), passed to ``on_error`` and the loop
        goes on: a bad window never stops the worker nor loses the views.
        """
        while not stop.is_set():
            self._wake.wait(0.1)
            self._wake.clear()
            while not stop.is_set():
                try:
                    self.drain()
                    item = self.process_next()
                    if item is None:
                        # Asked windows only when no window of the grid waits: the
                        # person's feedback comes first.
                        if self.process_window_at():
                            continue
                        break
                    if on_result is not None:
                        on_result(*item)
                except Exception as err:  # noqa: BLE001 - counted, reported, and survived
                    with self._lock:
                        self._counters.worker_errors += 1
                    if on_error is not None:
                        on_error(err)

    @property
    def session(self) -> CalibrationSession | None:
        """The current camera's session (None before the first events)."""
        return self.driver.session

    def wake(self) -> None:
        self._wake.set()

    def ros_time_ns(self, t_ns: int) -> int:
        """The ROS time of a stream time: itself when the stream's clock is ROS time (within
        a day of it), else shifted by the clock offset seen at arrival (a sensor's own
        clock, as evt3's, which would otherwise stamp messages in 1970)."""
        offsets = list(self._offsets_ns)
        if not offsets:
            return int(t_ns)
        offset = min(offsets)
        return int(t_ns) if abs(offset) < 86_400 * 10**9 else int(t_ns) + offset

    # ------------------------------------------------------------------ control

    def reconfigure(self, config: Ibec3Config) -> None:
        """Apply run-time parameters (thresholds); start-up ones are the node's to refuse."""
        self.config = config
        self.driver.reconfigure(config)

    def reset(self) -> None:
        """Forget the views and the windows asked; counters are kept."""
        self.driver.reset()
        with self._lock:
            self._asked.clear()
            self._cut_at.clear()
            self._cut_at_events = 0

    def counters(self) -> FeederCounters:
        """A consistent copy of the counters."""
        with self._lock:
            return FeederCounters(**asdict(self._counters))

    @property
    def process_ms_median(self) -> float | None:
        """Median time to process one window lately, ms (None before the first)."""
        process = list(self._process_ms)
        return float(np.median(process)) if process else None

    @property
    def pending_windows(self) -> int:
        with self._lock:
            return len(self._pending)

    @property
    def buffered_bytes(self) -> int:
        with self._lock:
            return self._raw_bytes

    def calibrate(self, output_path: Path, camera_name: str) -> CalibrationOutcome:
        """Calibrate from the views, write the camera_info YAML atomically.

        From ``min_views`` views on, whatever the coverage (unless
        ``require_full_coverage``): what the coverage still lacks goes into the message,
        with the standard deviations that say how much it matters. One calibration at a
        time: a second call while one runs is answered at once. No file is touched on
        failure.
        """
        if not self._calibrate_lock.acquire(blocking=False):
            return CalibrationOutcome(False, 'a calibration is already running; try again '
                                      'when it has answered')
        try:
            session = self.session
            if session is None:
                return CalibrationOutcome(False, 'no events received yet')
            try:
                result = session.calibrate(require_ready=self.config.require_full_coverage)
                info = CameraInfo.from_camera(result.camera, camera_name)
                path = write_camera_info(output_path, info)
            except CalibrationError as err:
                hints = session_hints(session)
                return CalibrationOutcome(False, '; '.join([str(err), *hints]))
            except (CameraInfoError, OSError) as err:
                return CalibrationOutcome(False, str(err))
            message = result_message(session, result) + f'; written to {path}'
            return CalibrationOutcome(True, message, info, path)
        finally:
            self._calibrate_lock.release()

    def save(self, output_path: Path, camera_name: str, archive_name: str = ARCHIVE_NAME
             ) -> CalibrationOutcome:
        """Write ``archive_name`` (``calibrationdata.tar.gz``) beside the YAML (calibrating
        first if there is no calibration yet), as camera_calibration's SAVE."""
        session = self.session
        if session is None:
            return CalibrationOutcome(False, 'no events received yet')
        if session.last_result is None:
            outcome = self.calibrate(output_path, camera_name)
            if not outcome.success:
                return outcome
        with self._calibrate_lock:
            return save_session(session, self.config, self.msgtype, output_path, camera_name,
                                archive_name)

    # ------------------------------------------------------------------ status

    def status(self) -> StatusReport:
        """Diagnostics of the whole live pipeline.

        WARN while something goes wrong: messages, events or windows dropped, bad or lost
        packets, or worker errors since the previous report; OK again once they stop.
        """
        counters = asdict(self.counters())
        dec = self.decoder.counters
        values = self._stream_values(counters)
        watched = {**{k: counters[k] for k in ('messages_dropped', 'events_dropped',
                                               'windows_dropped', 'worker_errors')},
                   'bad_messages': dec.bad_messages, 'lost_packets': dec.lost_packets}
        problems = [k for k, v in watched.items() if v > self._last_status.get(k, 0)]
        self._last_status = watched
        session = self.session
        ready = False
        if session is None:
            message = 'waiting for events'
        else:
            message, session_values, ready = session_status(session, self.config)
            values += session_values
        if problems:
            message += ' (dropping: ' + ', '.join(p.replace('_', ' ') for p in problems) + ')'
        return StatusReport(WARN if problems else OK, message, values, ready)

    def _stream_values(self, counters: dict) -> list[tuple[str, str]]:
        """Status values of the stream: rates, the feeder's and the decoder's counters,
        the cutter's time resets and jumps, latency and processing time."""
        dec = self.decoder.counters
        values = [('event_type', self.msgtype),
                  ('event_rate_hz', f'{self._event_rate.rate():.0f}')]
        values += [(k if k != 'events_dropped' else 'events_dropped.buffer_full', str(v))
                   for k, v in counters.items()]
        values += [('windows_pending', str(self.pending_windows)),
                   ('events_decoded', str(dec.events)), ('lost_packets', str(dec.lost_packets)),
                   ('seq_resets', str(dec.seq_resets)), ('bad_messages', str(dec.bad_messages)),
                   ('unknown_encoding', str(dec.unknown_encoding)),
                   ('sensor_size_changes', str(dec.size_changes))]
        values += [(f'events_dropped.{reason}', str(n))
                   for reason, n in sorted(dec.dropped_events.items()) if n]
        values += [('time_resets', str(self.driver.cutter.time_resets)),
                   ('time_jumps', str(self.driver.cutter.time_jumps))]
        latencies, process = list(self._latencies_ms), self.process_ms_median
        if latencies:
            values.append(('latency_ms_median', f'{np.median(latencies):.0f}'))
        if process is not None:
            values.append(('process_ms_median', f'{process:.1f}'))
        if self.workers is not None:
            values += [('worker_processes', str(self.workers.processes)),
                       ('worker_restarts', str(self.workers.restarts))]
        return values


def result_message(session: CalibrationSession, result) -> str:
    """One line of a camera's calibration: RMS, views, intrinsics, the model, and what
    the coverage still lacks."""
    cam = result.camera
    message = (f'RMS {result.rms_px:.3f} px over {len(result.views_used)} views; '
               f'fx {cam.fx:.2f} fy {cam.fy:.2f} cx {cam.cx:.2f} cy {cam.cy:.2f}; '
               f'{result.model_note()}')
    note = coverage_note(session.coverage(), result)
    return message + (f'; {note}' if note else '')


def save_session(session: CalibrationSession, config: Ibec3Config, msgtype: str,
                 output_path: Path, camera_name: str, archive_name: str = ARCHIVE_NAME
                 ) -> CalibrationOutcome:
    """Write a calibrated session's ``archive_name`` beside its YAML (views, their
    images and corners, ost.yaml, report.png, summary.json), as camera_calibration's
    SAVE; ``msgtype`` the stream's message type for the summary."""
    result, views = session.last_result, session.last_views
    if result is None:
        return CalibrationOutcome(False, 'the views were reset: calibrate again')
    info = CameraInfo.from_camera(result.camera, camera_name)
    summary = calibration_summary(session, result, views, camera_name=camera_name,
                                  event_type=msgtype)
    try:
        path = write_calibration_data(Path(output_path).with_name(archive_name), views,
                                      result, info, summary, cols=config.corner_grid[0],
                                      title=camera_name)
    except OSError as err:
        return CalibrationOutcome(False, f'cannot write the archive: {err}')
    return CalibrationOutcome(True, f'{len(views)} views, their images and corners, ost.yaml, '
                              f'report.png and summary.json written to {path}', info, path)


def session_status(session: CalibrationSession, config: Ibec3Config
                   ) -> tuple[str, list[tuple[str, str]], bool]:
    """A camera's status from its session: message, values, and whether it is ready to
    calibrate (``min_views`` views, and full coverage if ``require_full_coverage``)."""
    cov = session.coverage()
    ready = cov.views >= config.min_views and (cov.ready or not config.require_full_coverage)
    if ready:
        message = f'ready to calibrate ({cov.views} views): call ~/calibrate'
        if not cov.ready:
            message += f'; more coverage would help: {cov.missing}'
    else:
        message = f'collecting views ({cov.views} kept): {cov.missing}'
    return message, _session_values(session, cov, ready), ready


def _session_values(session: CalibrationSession, cov, ready: bool) -> list[tuple[str, str]]:
    """Status values of a session: windows, views, rejections by reason, coverage, and
    the last calibration's error and image support."""
    st = session.stats
    values = [('sensor', f'{session.width}x{session.height}'),
              ('windows_processed', str(st.windows_processed)),
              ('windows_accepted', str(st.windows_accepted)),
              ('views_kept', str(cov.views)),
              ('flicker_windows', str(st.flicker_windows)),
              ('flicker_events_removed', str(st.flicker_events_removed)),
              ('leading_event_windows', str(st.leading_event_windows)),
              ('partial_windows', str(st.partial_windows)),
              ('partial_placed', str(st.partial_placed)),
              ('partial_views', str(session.views.partial_views))]
    values += [(f'rejected.{reason}', str(n)) for reason, n in sorted(st.rejections.items())]
    values += [(f'coverage.{name}', f'{v:.2f}') for name, v in cov.as_dict().items()]
    values.append(('calibration_ready', str(ready).lower()))
    last = session.last_result
    if last is not None:
        values += [('last_rms_px', f'{last.rms_px:.3f}'),
                   ('model_valid_fraction', f'{last.valid_fraction:.3f}')]
        if last.support is not None:
            values += [(f'image_{name}', f'{v:.1f}') for name, v in last.support.as_dict().items()]
        if last.expected_error is not None:
            values += [(f'expected_ray_error_{name}', f'{v:.3f}')
                       for name, v in last.expected_error.as_dict().items()]
    if cov.missing:
        values.append(('missing', cov.missing))
    return values
