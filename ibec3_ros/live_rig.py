"""A rig calibrated live, without ROS: one :class:`~ibec3_ros.live.LiveFeeder` per event
camera, on one window grid.

Every camera's stream is windowed, processed and calibrated as if it were alone; the
feeders share the window grid's origin (the first event any camera sent, less
:data:`GRID_LEAD_S`), so that on one clock a window index is one instant in every
camera. Each camera's accepted windows are kept (light: corners, velocity and the events
near the corners) as long as another camera may still accept the same instant; those
that two cameras accepted are kept up to :data:`MAX_SHARED_INSTANTS`. Where the
cameras cannot process every window, they process the same ones: every
``decimation``-th instant, raised whenever a camera has dropped windows (each camera
dropping windows of its own would leave few instants two cameras saw). ``~/calibrate``
calibrates every camera from its views, then the rig from the shared instants, as
``ibec3 calibrate --rig`` does (:func:`~ibec3_ros.offline_rig.fit_rig`).

Frame cameras (:class:`LiveFrameCamera`, the rig's last cameras) find the board on
their frames in a worker thread of their own and keep their views and their detected
frames. For each frame it found the board on, the first camera cuts a window centred on
the frame's stamp from the events it keeps (:meth:`~ibec3_ros.live.LiveFeeder.window_at`)
and processes it when no window of its grid waits; accepted, it pairs with the frame,
as offline a window is cut centred on each frame. The clocks' offset is fitted from the
frames' corner velocities, as offline's first fit (offline then cuts the windows once
more where the fitted offset puts the frames: the events of the past are gone live).
"""

from __future__ import annotations

from collections import OrderedDict, deque
from dataclasses import dataclass, replace
import math
from pathlib import Path
import threading
import time
from typing import Callable

import numpy as np

from .config import Ibec3Config
from .core.camera_info import CameraInfo
from .core.frames import find_frame_corners, frame_detection, frame_velocities
from .core.pipeline import CalibrationSession, WindowResult, _light
from .core.rig import MIN_INSTANTS, RigCalibration
from .errors import CalibrationError, CameraInfoError
from .io.bag import IMAGE, find_event_topic, image_frame, iter_topics_messages, open_bag
from .io.msgdefs import typestore
from .live import (OK, WARN, CalibrationOutcome, LiveFeeder, StatusReport, result_message,
                   save_session, session_status)
from .offline_rig import FrameInstants, fit_rig, rig_window
from .results import (ARCHIVE_NAME, rig_camera_infos, rig_pairs, rig_values, session_hints,
                      write_rig_files)
from .workers import WindowWorkers

__all__ = ['LiveRig', 'LiveFrameCamera', 'RigOutcome', 'replay_bag', 'GRID_LEAD_S',
           'MAX_SHARED_INSTANTS']

# The grid starts this long before the first event any camera sent: a camera whose
# driver started up to this much earlier is still on it.
GRID_LEAD_S = 60.0
# A camera's window waits this long (stream time) for another camera to accept its
# instant; windows no other camera shared by then are forgotten.
SHARE_HORIZON_S = 5.0
# Instants shared by two cameras kept at most (the oldest forgotten first): each holds
# the events near every camera's corners.
MAX_SHARED_INSTANTS = 400
# Instants the rig is fitted from, evenly spread over those kept: every one has its
# corners re-located with each new calibration (tens of ms per camera), and the rig's
# six parameters per camera are settled long before.
RIG_INSTANTS = 60
# The instants processed are every decimation-th: raised whenever a camera has dropped
# windows, lowered while the slowest camera's time per window, times this margin, would
# fit in the time it has for one.
DECIMATION_MARGIN = 1.3
MAX_DECIMATION = 50
# Detected frames kept (stamp and corners: their corners' velocities and instants).
MAX_FRAMES = 20000


class LiveFrameCamera:
    """A frame camera of a live rig: frames pushed as they arrive (grey, (H, W) uint8),
    the board found on each by :meth:`step` (its worker's loop, :meth:`work`), a view
    offered per frame it was found on, and the detected frames (stamp, corners) kept
    for the rig. ``on_detected(stamp_ns, corners)`` is called for each."""

    def __init__(self, config: Ibec3Config,
                 on_detected: Callable[[int, np.ndarray], None] | None = None) -> None:
        self.config = config
        self.on_detected = on_detected
        self.session: CalibrationSession | None = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._pending: deque = deque()
        self.detected: deque = deque(maxlen=MAX_FRAMES)
        self.frames_received = self.frames_dropped = self.frames_refused = 0
        self._index = 0
        self._process_ms: deque = deque(maxlen=100)

    def push(self, stamp_ns: int, image: np.ndarray | None) -> None:
        """A frame as it arrives (None: of an encoding that cannot be read, counted); the
        oldest waiting frame is dropped beyond ``max_pending_windows`` (finding the board
        takes tens of milliseconds a frame, and the person waving it wants current
        feedback)."""
        with self._lock:
            self.frames_received += 1
            if image is None:
                self.frames_refused += 1
                return
            self._pending.append((int(stamp_ns), image))
            while len(self._pending) > self.config.max_pending_windows:
                self._pending.popleft()
                self.frames_dropped += 1
        self._wake.set()

    def step(self) -> list[tuple[int, np.ndarray, np.ndarray | None]]:
        """Find the board on every frame waiting: (stamp, frame, corners or None) each."""
        out = []
        while True:
            with self._lock:
                if not self._pending:
                    return out
                stamp, image = self._pending.popleft()
                if self.session is None:
                    self.session = CalibrationSession(self.config, image.shape[1],
                                                      image.shape[0])
                session, index = self.session, self._index
                self._index += 1
            if image.shape != (session.height, session.width):
                with self._lock:
                    self.frames_refused += 1
                continue
            start = time.perf_counter()
            cols, rows = self.config.corner_grid
            corners = find_frame_corners(image, cols, rows, self.config.marker_board)
            session.record_frame(None if corners is None else
                                 frame_detection(corners, cols, rows), stamp, index, image)
            self._process_ms.append(1e3 * (time.perf_counter() - start))
            if corners is not None:
                with self._lock:
                    self.detected.append((stamp, corners))
                if self.on_detected is not None:
                    self.on_detected(stamp, corners)
            out.append((stamp, image, corners))

    def work(self, stop: threading.Event,
             on_frame: Callable[[int, np.ndarray, np.ndarray | None], None] | None = None,
             on_error: Callable[[Exception], None] | None = None) -> None:
        """Worker loop until ``stop`` is set: frames found as they come, each handed to
        ``on_frame``; an error is handed to ``on_error`` and the loop goes on."""
        while not stop.is_set():
            self._wake.wait(0.1)
            self._wake.clear()
            try:
                for item in self.step():
                    if on_frame is not None:
                        on_frame(*item)
            except Exception as err:  # noqa: BLE001 - counted by the caller, never fatal
                if on_error is not None:
                    on_error(err)

    def wake(self) -> None:
        self._wake.set()

    def instants(self, pairs: dict[int, WindowResult]) -> FrameInstants:
        """The detected frames (stamp order), their corners' velocities, and the first
        camera's windows paired with them by stamp (``pairs``), moved to their times."""
        with self._lock:
            frames = sorted(self.detected, key=lambda item: item[0])
        stamps = [s for s, _ in frames]
        corners = [c for _, c in frames]
        by_stamp = {s: k for k, s in enumerate(stamps)}
        views = {by_stamp[s]: w for s, w in pairs.items() if s in by_stamp}
        return FrameInstants(None, stamps, corners,
                             frame_velocities(np.array(stamps, dtype=np.int64), corners),
                             views, 0.0, {k: (stamps[k] - w.t_ref_ns) * 1e-9
                                          for k, w in views.items()})

    def status(self) -> StatusReport:
        with self._lock:
            received, dropped, refused = (self.frames_received, self.frames_dropped,
                                          self.frames_refused)
            pending = len(self._pending)
        values = [('image_type', IMAGE), ('frames_received', str(received)),
                  ('frames_pending', str(pending)), ('frames_dropped', str(dropped)),
                  ('frames_refused', str(refused)), ('frames_detected', str(len(self.detected)))]
        if self._process_ms:
            values.append(('process_ms_median', f'{np.median(self._process_ms):.1f}'))
        if self.session is None:
            return StatusReport(OK, 'waiting for frames', values)
        message, more, ready = session_status(self.session, self.config)
        return StatusReport(OK, message, values + more, ready)

    def reconfigure(self, config: Ibec3Config) -> None:
        self.config = config
        if self.session is not None:
            self.session.reconfigure(config)

    def reset(self) -> None:
        """Forget the views and the detected frames (counters are kept)."""
        if self.session is not None:
            self.session.reset()
        with self._lock:
            self.detected.clear()


@dataclass(frozen=True)
class RigOutcome:
    """What ``~/calibrate`` of a rig answers: success, a message, and when it succeeded,
    every camera's camera_info and YAML path, the rig, camchain.yaml's path (None where
    Kalibr has no model for a lens) and rig.yaml's."""

    success: bool
    message: str
    infos: list[CameraInfo] | None = None
    paths: list[Path] | None = None
    rig: RigCalibration | None = None
    camchain: str | None = None
    rig_yaml: str | None = None


class LiveRig:
    """The event cameras of a rig, live: feeders, their shared windows, the rig's fit.

    Parameters
    ----------
    config : Ibec3Config
    names : list of str
        Camera names (camera_info_manager's), the first the rig's reference.
    topics : list of str
        Each camera's event or image topic (for camchain.yaml's ``rostopic``).
    frame_cameras : int
        How many of the cameras, the last ones, are frame cameras (``frames[j]`` is
        camera ``len(feeders) + j``); the first camera is an event camera.
    clock, ros_clock : callable
        As :class:`~ibec3_ros.live.LiveFeeder`'s.

    The feeders are made by :meth:`start` as each event camera's message type becomes
    known (``feeders[k]`` is None before).
    """

    def __init__(self, config: Ibec3Config, names: list[str], topics: list[str], *,
                 frame_cameras: int = 0, clock: Callable[[], float] = time.monotonic,
                 ros_clock: Callable[[], int] = time.time_ns) -> None:
        if len(names) < 2 or len(names) != len(topics) or not 0 <= frame_cameras < len(names):
            raise ValueError('a rig needs two cameras or more, one name and topic each, the '
                             'first an event camera')
        self.config = config
        self.names = list(names)
        self.topics = list(topics)
        self.clock = clock
        self.ros_clock = ros_clock
        n_events = len(names) - frame_cameras
        self.feeders: list[LiveFeeder | None] = [None] * n_events
        self.frames = [LiveFrameCamera(config, on_detected=lambda s, c, j=j: self.on_frame(j, s))
                       for j in range(frame_cameras)]
        # The frames whose window the first camera was asked for (by stamp: the frame
        # cameras that found the board then), and each frame camera's pairs.
        self._frames_asked: OrderedDict[int, list[int]] = OrderedDict()
        self._frame_pairs: list[OrderedDict] = [OrderedDict() for _ in self.frames]
        self._lock = threading.Lock()
        self._calibrate_lock = threading.Lock()
        self._origin_ns: int | None = None
        # Per camera: accepted windows by index, waiting for another camera; and the
        # instants two cameras accepted, with every camera's window of it.
        self._waiting: list[OrderedDict] = [OrderedDict() for _ in self.feeders]
        self._shared: OrderedDict[int, dict[int, WindowResult]] = OrderedDict()
        self.instants_forgotten = 0
        self.decimation = 1
        self._dropped_seen: list[int] = []

    # ------------------------------------------------------------------ input

    def start(self, k: int, msgtype: str, workers: WindowWorkers | None = None) -> LiveFeeder:
        """Camera ``k``'s feeder, for its message type (``workers`` as
        :class:`~ibec3_ros.live.LiveFeeder`'s)."""
        feeder = LiveFeeder(self.config, msgtype, clock=self.clock, ros_clock=self.ros_clock,
                            grid_origin=self._grid_origin, keep_window=self._keep_window,
                            workers=workers,
                            on_window_at=self._on_window_at if k == 0 and self.frames
                            else None)
        self.feeders[k] = feeder
        return feeder

    def _grid_origin(self, first_event_ns: int) -> int:
        with self._lock:
            if self._origin_ns is None:
                self._origin_ns = first_event_ns - int(GRID_LEAD_S * 1e9)
            return self._origin_ns

    def _keep_window(self, index: int) -> bool:
        return index % self.decimation == 0

    def _update_decimation(self) -> None:
        """One more instant skipped each time a camera has dropped windows since the last
        look (its queue overflowed); one fewer once every queue is empty and the slowest
        camera's time per window says the cameras would keep up."""
        cfg = self.config
        feeders = [f for f in self.feeders if f is not None]
        dropped = [f.counters().windows_dropped for f in feeders]
        grew = any(now > before for now, before in zip(dropped, self._dropped_seen))
        self._dropped_seen = dropped
        if grew:
            self.decimation = min(self.decimation + 1, MAX_DECIMATION)
            return
        step_ms = 1e3 * cfg.window_s * (1.0 - cfg.window_overlap) * cfg.worker_threads
        times = [t for t in (f.process_ms_median for f in feeders) if t is not None]
        fits = math.ceil(DECIMATION_MARGIN * max(times) / step_ms) if times else 1
        if self.decimation > max(1, fits) and all(f.pending_windows == 0 for f in feeders):
            self.decimation -= 1

    def on_result(self, k: int, result: WindowResult) -> None:
        """Keep camera ``k``'s window result if it can be part of a shared instant."""
        with self._lock:        # every camera's worker calls this
            self._update_decimation()
        if not rig_window(result):
            return
        kept = replace(_light(result), iwe=None)
        step_s = self.config.window_s * (1.0 - self.config.window_overlap)
        horizon = int(SHARE_HORIZON_S / step_s) + 1
        with self._lock:
            index = result.index
            if index in self._shared:
                self._shared[index][k] = kept
                return
            others = {j: w[index] for j, w in enumerate(self._waiting)
                      if j != k and index in w}
            if others:
                for j in others:
                    del self._waiting[j][index]
                self._shared[index] = {**others, k: kept}
                while len(self._shared) > MAX_SHARED_INSTANTS:
                    self._shared.popitem(last=False)
                    self.instants_forgotten += 1
            else:
                self._waiting[k][index] = kept
            for waiting in self._waiting:
                while waiting and next(iter(waiting)) < index - horizon:
                    waiting.popitem(last=False)

    def on_frame(self, j: int, stamp_ns: int) -> None:
        """Frame camera ``j`` found the board on its frame of ``stamp_ns``: ask the first
        camera for the window centred there."""
        feeder = self.feeders[0]
        if feeder is None:
            return
        with self._lock:
            asked = self._frames_asked
            first = stamp_ns not in asked
            asked.setdefault(stamp_ns, []).append(j)
            # Windows the first camera could not cut (their events gone) never answer.
            while asked and next(iter(asked)) < stamp_ns - SHARE_HORIZON_S * 1e9:
                asked.popitem(last=False)
        if first:
            feeder.window_at(stamp_ns)

    def _on_window_at(self, centre_ns: int, result: WindowResult) -> None:
        """The first camera's window centred on a frame: paired with the frame cameras
        that asked for it, if it can be a rig's view."""
        with self._lock:
            cameras = self._frames_asked.pop(centre_ns, [])
            if rig_window(result):
                kept = replace(_light(result), iwe=None)
                for j in cameras:
                    self._pair(j, centre_ns, kept)

    def _pair(self, j: int, stamp_ns: int, window: WindowResult) -> None:
        pairs = self._frame_pairs[j]
        pairs[stamp_ns] = window
        while len(pairs) > MAX_SHARED_INSTANTS:
            pairs.popitem(last=False)
            self.instants_forgotten += 1

    def shared_instants(self) -> int:
        """Instants accepted by the first camera and another one so far (a frame
        camera's: its frames paired with a window of the first camera)."""
        with self._lock:
            return (sum(1 for seen in self._shared.values() if 0 in seen and len(seen) > 1)
                    + sum(len(pairs) for pairs in self._frame_pairs))

    # ------------------------------------------------------------------ control

    def reconfigure(self, config: Ibec3Config) -> None:
        self.config = config
        for feeder in self.feeders:
            if feeder is not None:
                feeder.reconfigure(config)
        for frames in self.frames:
            frames.reconfigure(config)

    def reset(self) -> None:
        """Forget every camera's views and the shared instants."""
        for feeder in self.feeders:
            if feeder is not None:
                feeder.reset()
        for frames in self.frames:
            frames.reset()
        with self._lock:
            for waiting in [*self._waiting, *self._frame_pairs, self._frames_asked]:
                waiting.clear()
            self._shared.clear()

    # ------------------------------------------------------------------ results

    def calibrate(self, output_paths: list[Path]) -> RigOutcome:
        """Calibrate every camera, then the rig; write each camera's camera_info YAML
        (the first pair's with its rectification), camchain.yaml and rig.yaml beside the
        first camera's, atomically. No file is touched on failure; one call at a time."""
        if not self._calibrate_lock.acquire(blocking=False):
            return RigOutcome(False, 'a calibration is already running; try again when it '
                              'has answered')
        try:
            return self._calibrate(output_paths)
        finally:
            self._calibrate_lock.release()

    def sessions(self) -> list[CalibrationSession | None]:
        """Every camera's session (None before its first events or frame)."""
        return ([None if f is None else f.session for f in self.feeders]
                + [frames.session for frames in self.frames])

    def _calibrate(self, output_paths: list[Path]) -> RigOutcome:
        sessions = self.sessions()
        waiting = [n for n, s in zip(self.names, sessions) if s is None]
        if waiting:
            return RigOutcome(False, 'nothing received yet from ' + ', '.join(waiting))
        results = []
        for name, session in zip(self.names, sessions):
            try:
                results.append(session.calibrate(
                    require_ready=self.config.require_full_coverage))
            except CalibrationError as err:
                return RigOutcome(False, f'{name}: ' + '; '.join([str(err),
                                                                  *session_hints(session)]))
        with self._lock:
            instants = [seen for seen in self._shared.values() if 0 in seen]
            pairs = [dict(p) for p in self._frame_pairs]
        accepted = [[] for _ in self.names]
        for seen in _spread(instants):
            for k, kept in seen.items():
                accepted[k].append(kept)
        n_events = len(self.feeders)
        frames = {n_events + j: camera_frames.instants({s: paired[s]
                                                        for s in _spread(sorted(paired))})
                  for j, (camera_frames, paired) in enumerate(zip(self.frames, pairs))}
        try:
            fit = fit_rig(results, accepted, self.config, frames=frames)
        except CalibrationError as err:
            return RigOutcome(False, f'the rig: {err} (each camera alone: '
                              + '; '.join(f'{n} RMS {r.rms_px:.3f} px' for n, r in
                                          zip(self.names, results)) + ')')
        rig = fit.rig
        infos = rig_camera_infos(rig, self.names)
        try:
            files = write_rig_files(output_paths, infos, rig, self.names, self.topics)
        except (CameraInfoError, OSError) as err:
            return RigOutcome(False, f'nothing written: {err}')
        lines = [f'{name}: ' + result_message(session, result)
                 for name, session, result in zip(self.names, sessions, results)]
        pairs = rig_pairs(rig, self.names)
        for k in range(1, len(self.names)):
            v = rig_values(rig, k)
            pair = pairs[f'{self.names[0]}-{self.names[k]}']
            line = (f'{self.names[k]} from {self.names[0]}: baseline {v["baseline_m"]:.4f} m, '
                    f'rotation {v["rotation_deg"]:.3f} deg (+-{max(v["std_rotation_deg"]):.3f}),'
                    f' clock offset {1e3 * v["time_offset_s"]:.3f} ms '
                    f'(+-{1e3 * v["std_time_offset_s"]:.3f}), rig RMS {v["rms_px"]:.3f} px')
            if pair['corners']:
                line += f', epipolar error median {pair["epipolar_median_px"]:.3f} px'
            lines.append(line)
        lines.append(f'{len(rig.instants)} shared instants ({len(rig.instants_dropped)} '
                     'dropped as outliers)')
        lines.append('written to ' + ', '.join(str(p) for p in files.paths)
                     + (f', {files.camchain}' if files.camchain else f' ({files.camchain_note})')
                     + f', {files.rig_yaml}')
        return RigOutcome(True, '; '.join(lines), infos, files.paths, rig, files.camchain,
                          files.rig_yaml)

    def save(self, output_paths: list[Path]) -> CalibrationOutcome:
        """Every camera's ``calibrationdata_<name>.tar.gz`` beside its YAML (as
        camera_calibration's SAVE; calibrating the cameras first if needed)."""
        if any(s is None or s.last_result is None for s in self.sessions()):
            outcome = self.calibrate(output_paths)
            if not outcome.success:
                return CalibrationOutcome(False, outcome.message)
        written = []
        for k, (name, path) in enumerate(zip(self.names, output_paths)):
            archive = ARCHIVE_NAME.replace('.tar.gz', f'_{name}.tar.gz')
            if k < len(self.feeders):
                outcome = self.feeders[k].save(Path(path), name, archive)
            else:
                outcome = save_session(self.frames[k - len(self.feeders)].session, self.config,
                                       IMAGE, Path(path), name, archive)
            if not outcome.success:
                return CalibrationOutcome(False, f'{name}: {outcome.message}')
            written.append(str(outcome.path))
        return CalibrationOutcome(True, 'every camera\'s views, their images and corners, '
                                  'ost.yaml, report.png and summary.json written to '
                                  + ', '.join(written))

    # ------------------------------------------------------------------ status

    def status(self) -> list[StatusReport]:
        """One diagnostic status per camera (None: no publisher yet), then the rig's."""
        reports = ([None if f is None else f.status() for f in self.feeders]
                   + [frames.status() for frames in self.frames])
        shared = self.shared_instants()
        ready = all(r is not None and r.ready for r in reports) and shared >= MIN_INSTANTS
        if ready:
            message = f'ready to calibrate the rig ({shared} shared instants): call ~/calibrate'
        else:
            lacking = [n for n, r in zip(self.names, reports) if r is None or not r.ready]
            message = (f'collecting: {shared} instants seen by {self.names[0]} and another '
                       'camera' + (f'; {", ".join(lacking)} not ready' if lacking else ''))
        values = [('cameras', ' '.join(self.names)), ('instants_shared', str(shared)),
                  ('instants_processed', f'every {self.decimation}'),
                  ('instants_forgotten', str(self.instants_forgotten)),
                  ('calibration_ready', str(ready).lower())]
        level = WARN if any(r is not None and r.level != OK for r in reports) else OK
        return reports + [StatusReport(level, message, values, ready)]


def _spread(items: list) -> list:
    """At most :data:`RIG_INSTANTS` of ``items`` (in time order), evenly spread over
    them."""
    step = max(1.0, len(items) / RIG_INSTANTS)
    return [items[int(i * step)] for i in range(min(len(items), RIG_INSTANTS))]


def replay_bag(rig: LiveRig, path, topics: list[str]) -> None:
    """Hand a bag's messages of ``topics`` (the rig's, in its order: event topics, then
    image topics) to ``rig`` in recorded order, as its subscriptions would, each
    processed at once (what it pairs and fits, not how fast this machine is)."""
    store = typestore()
    n_events = len(rig.feeders)
    reader = open_bag(path)
    try:
        feeders = [rig.start(k, find_event_topic(reader, t).msgtype)
                   for k, t in enumerate(topics[:n_events])]
        for topic, _, raw in iter_topics_messages(reader, topics):
            k = topics.index(topic)
            if k < n_events:
                feeders[k].push(bytes(raw))
                for result, _ in feeders[k].step():
                    rig.on_result(k, result)
            else:
                frames = rig.frames[k - n_events]
                frames.push(*image_frame(store.deserialize_cdr(raw, IMAGE)))
                frames.step()
    finally:
        reader.close()
