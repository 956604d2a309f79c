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
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, replace
import math
from pathlib import Path
import threading
import time
from typing import Callable

from .config import Ibec3Config
from .core.camera_info import CameraInfo, write_camera_info
from .core.pipeline import WindowResult, _light
from .core.rig import MIN_INSTANTS, RigCalibration
from .errors import CalibrationError, CameraInfoError
from .live import OK, WARN, CalibrationOutcome, LiveFeeder, StatusReport, result_message
from .offline_rig import fit_rig, rig_window
from .results import (ARCHIVE_NAME, CAMCHAIN_NAME, rig_camera_infos, rig_pairs, rig_values,
                      session_hints, write_camchain)

__all__ = ['LiveRig', 'RigOutcome', 'GRID_LEAD_S', 'MAX_SHARED_INSTANTS']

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


@dataclass(frozen=True)
class RigOutcome:
    """What ``~/calibrate`` of a rig answers: success, a message, and when it succeeded,
    every camera's camera_info and YAML path, the rig and camchain.yaml's path."""

    success: bool
    message: str
    infos: list[CameraInfo] | None = None
    paths: list[Path] | None = None
    rig: RigCalibration | None = None
    camchain: str | None = None


class LiveRig:
    """The event cameras of a rig, live: feeders, their shared windows, the rig's fit.

    Parameters
    ----------
    config : Ibec3Config
    names : list of str
        Camera names (camera_info_manager's), the first the rig's reference.
    topics : list of str
        Each camera's event topic (for camchain.yaml's ``rostopic``).
    clock, ros_clock : callable
        As :class:`~ibec3_ros.live.LiveFeeder`'s.

    The feeders are made by :meth:`start` as each camera's message type becomes known
    (``feeders[k]`` is None before).
    """

    def __init__(self, config: Ibec3Config, names: list[str], topics: list[str], *,
                 clock: Callable[[], float] = time.monotonic,
                 ros_clock: Callable[[], int] = time.time_ns) -> None:
        if len(names) < 2 or len(names) != len(topics):
            raise ValueError('a rig needs two cameras or more, one name and topic each')
        self.config = config
        self.names = list(names)
        self.topics = list(topics)
        self.clock = clock
        self.ros_clock = ros_clock
        self.feeders: list[LiveFeeder | None] = [None] * len(names)
        self._lock = threading.Lock()
        self._calibrate_lock = threading.Lock()
        self._origin_ns: int | None = None
        # Per camera: accepted windows by index, waiting for another camera; and the
        # instants two cameras accepted, with every camera's window of it.
        self._waiting: list[OrderedDict[int, WindowResult]] = [OrderedDict() for _ in names]
        self._shared: OrderedDict[int, dict[int, WindowResult]] = OrderedDict()
        self.instants_forgotten = 0
        self.decimation = 1
        self._dropped_seen: list[int] = []

    # ------------------------------------------------------------------ input

    def start(self, k: int, msgtype: str) -> LiveFeeder:
        """Camera ``k``'s feeder, for its message type."""
        feeder = LiveFeeder(self.config, msgtype, clock=self.clock, ros_clock=self.ros_clock,
                            grid_origin=self._grid_origin, keep_window=self._keep_window)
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

    def shared_instants(self) -> int:
        """Instants accepted by the first camera and another one so far."""
        with self._lock:
            return sum(1 for seen in self._shared.values() if 0 in seen and len(seen) > 1)

    # ------------------------------------------------------------------ control

    def reconfigure(self, config: Ibec3Config) -> None:
        self.config = config
        for feeder in self.feeders:
            if feeder is not None:
                feeder.reconfigure(config)

    def reset(self) -> None:
        """Forget every camera's views and the shared instants."""
        for feeder in self.feeders:
            if feeder is not None:
                feeder.reset()
        with self._lock:
            for waiting in self._waiting:
                waiting.clear()
            self._shared.clear()

    # ------------------------------------------------------------------ results

    def calibrate(self, output_paths: list[Path]) -> RigOutcome:
        """Calibrate every camera, then the rig; write each camera's camera_info YAML
        (the first pair's with its rectification) and camchain.yaml beside the first
        camera's, atomically. No file is touched on failure; one call at a time."""
        if not self._calibrate_lock.acquire(blocking=False):
            return RigOutcome(False, 'a calibration is already running; try again when it '
                              'has answered')
        try:
            return self._calibrate(output_paths)
        finally:
            self._calibrate_lock.release()

    def _calibrate(self, output_paths: list[Path]) -> RigOutcome:
        waiting = [n for n, f in zip(self.names, self.feeders) if f is None or f.session is None]
        if waiting:
            return RigOutcome(False, 'no events received yet from ' + ', '.join(waiting))
        results = []
        for name, feeder in zip(self.names, self.feeders):
            session = feeder.session
            try:
                results.append(session.calibrate(
                    require_ready=self.config.require_full_coverage))
            except CalibrationError as err:
                return RigOutcome(False, f'{name}: ' + '; '.join([str(err),
                                                                  *session_hints(session)]))
        with self._lock:
            instants = [seen for seen in self._shared.values() if 0 in seen]
        step = max(1.0, len(instants) / RIG_INSTANTS)
        accepted = [[] for _ in self.names]
        for seen in (instants[int(i * step)] for i in range(min(len(instants), RIG_INSTANTS))):
            for k, kept in seen.items():
                accepted[k].append(kept)
        try:
            fit = fit_rig([r.camera for r in results], accepted, self.config)
        except CalibrationError as err:
            return RigOutcome(False, f'the rig: {err} (each camera alone: '
                              + '; '.join(f'{n} RMS {r.rms_px:.3f} px' for n, r in
                                          zip(self.names, results)) + ')')
        rig = fit.rig
        infos = rig_camera_infos(rig, self.names)
        try:
            paths = [write_camera_info(path, info) for path, info in zip(output_paths, infos)]
        except (CameraInfoError, OSError) as err:
            return RigOutcome(False, str(err))
        camchain, note = write_camchain(Path(output_paths[0]).with_name(CAMCHAIN_NAME), rig,
                                        self.topics)
        lines = [f'{name}: ' + result_message(feeder.session, result)
                 for name, feeder, result in zip(self.names, self.feeders, results)]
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
        lines.append('written to ' + ', '.join(str(p) for p in paths)
                     + (f', {camchain}' if camchain else f' ({note})'))
        return RigOutcome(True, '; '.join(lines), infos, paths, rig, camchain)

    def save(self, output_paths: list[Path]) -> CalibrationOutcome:
        """Every camera's ``calibrationdata_<name>.tar.gz`` beside its YAML (as
        camera_calibration's SAVE; calibrating the cameras first if needed)."""
        if any(f is None or f.session is None or f.session.last_result is None
               for f in self.feeders):
            outcome = self.calibrate(output_paths)
            if not outcome.success:
                return CalibrationOutcome(False, outcome.message)
        written = []
        for name, feeder, path in zip(self.names, self.feeders, output_paths):
            archive = ARCHIVE_NAME.replace('.tar.gz', f'_{name}.tar.gz')
            outcome = feeder.save(Path(path), name, archive)
            if not outcome.success:
                return CalibrationOutcome(False, f'{name}: {outcome.message}')
            written.append(str(outcome.path))
        return CalibrationOutcome(True, 'every camera\'s views, their IWEs and corners, '
                                  'ost.yaml, report.png and summary.json written to '
                                  + ', '.join(written))

    # ------------------------------------------------------------------ status

    def status(self) -> list[StatusReport]:
        """One diagnostic status per camera (None: no publisher yet), then the rig's."""
        reports = [None if f is None else f.status() for f in self.feeders]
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
