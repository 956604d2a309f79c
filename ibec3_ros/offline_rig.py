"""Calibrating a rig from recordings: several event cameras on one clock (or clocks whose
offsets are fitted).

Every camera is one input: an event topic of a bag, or a recording of its own. Each goes
through :mod:`ibec3_ros.offline` as if it were alone, but on one window grid (the
earliest first event of all cameras), so that a window index is one instant in every
camera; each camera is calibrated from its own views (the same calibration as alone,
but for where its windows start). The windows that camera 0 and another camera
accepted at one instant have their corners re-located with the cameras' calibrations
(as views are, :mod:`ibec3_ros.core.refine`) and give the rig
(:func:`~ibec3_ros.core.rig.calibrate_rig`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import time

import numpy as np

from .config import Ibec3Config, valid_camera_name
from .core.camera import Rectifier
from .core.corners import object_points
from .core.pipeline import WindowResult, _refine_one
from .core.rig import RigCalibration, RigObservation, calibrate_rig
from .core.views import View
from .errors import ArgumentError, CalibrationError, RecordingError
from .offline import OfflineRun, WorkerPool, calibrate_run, first_event_ns, process_inputs

__all__ = ['RigInput', 'RigRun', 'process_rig', 'calibrate_rig_run', 'camera_names']


@dataclass(frozen=True)
class RigInput:
    """One camera of a rig: a recording, and the bag's event topic (None: the only one,
    or a recording that is not a bag)."""

    path: Path
    topic: str | None = None


@dataclass
class RigRun:
    """The cameras of a rig processed: one :class:`~ibec3_ros.offline.OfflineRun` each
    (its ``session`` the camera's views; ``result`` set by :func:`calibrate_rig_run`),
    every camera's accepted windows (light results), and the rig."""

    inputs: list[RigInput]
    names: list[str]
    runs: list[OfflineRun]
    accepted: list[list[WindowResult]]
    origin_ns: int
    seconds: float
    rig: RigCalibration | None = None
    shared_instants: list[int] = field(default_factory=list)
    unrefined: int = 0


def camera_names(inputs: list[RigInput], names: list[str] | None) -> list[str]:
    """Camera names: the given ones, else each topic's namespace (``/left/events`` ->
    ``left``), else cam0, cam1, ... (camera_info_manager's characters only)."""
    if names:
        if len(names) != len(inputs):
            raise ArgumentError(f'{len(names)} camera names for {len(inputs)} cameras')
        bad = [n for n in names if not valid_camera_name(n)]
        if bad or len(set(names)) < len(names):
            raise ArgumentError(f'camera names {names}: each one different, of letters, '
                                'digits and _ only (camera_info_manager)')
        return list(names)
    out = []
    for k, item in enumerate(inputs):
        parts = [p for p in (item.topic or '').split('/') if p]
        name = ''.join(ch if ch.isalnum() or ch == '_' else '_' for ch in parts[0]) \
            if len(parts) > 1 else ''
        out.append(name or f'cam{k}')
    if len(set(out)) < len(out):
        out = [f'cam{k}' for k in range(len(inputs))]
    return out


def process_rig(inputs: list[RigInput], config: Ibec3Config, *, names: list[str] | None = None,
                pool: WorkerPool | None = None, progress=None) -> RigRun:
    """Process every camera of a rig on one window grid (see the module doc).

    ``progress(camera index, done, total, session)`` follows each camera's inputs.

    Raises
    ------
    RecordingError, BagError
        An input unreadable or without events.
    """
    if len(inputs) < 2:
        raise ArgumentError('a rig needs at least two cameras (inputs or topics)')
    names = camera_names(inputs, names)
    start = time.perf_counter()
    firsts = [first_event_ns(item.path, config, item.topic) for item in inputs]
    for item, first in zip(inputs, firsts):
        if first is None:
            raise RecordingError(f'{item.path}{" " + item.topic if item.topic else ""} holds '
                                 'no events')
    origin = min(firsts)
    runs, accepted = [], []
    for k, item in enumerate(inputs):
        def step(done, total, session, k=k):
            if progress is not None:
                progress(k, done, total, session)
        run = process_inputs([item.path], config, topic=item.topic, pool=pool,
                             keep_results=True, origin_ns=origin, progress=step)
        runs.append(run)
        accepted.append([r for r in run.session.take_results()
                         if r.accepted and r.target == 'moving'])
    return RigRun(list(inputs), names, runs, accepted, origin,
                  time.perf_counter() - start)


def _as_view(result: WindowResult) -> View:
    return View(corners=result.detection.corners, params=np.zeros(4),
                sharpness_px=result.quality.edge_width_px, t_ref_ns=result.t_ref_ns,
                window_index=result.index, events=result.corner_events,
                velocity_px_s=result.motion.velocity_px_s, t_ref=result.t_ref)


def calibrate_rig_run(run: RigRun, config: Ibec3Config, pool: WorkerPool | None = None
                      ) -> RigRun:
    """Calibrate every camera from its views, then the rig from the instants camera 0
    and another camera shared (corners refined by each camera's calibration; a window
    whose refinement fails is left out, as views are). Sets ``run.runs[k].result`` and
    ``run.rig``.

    Raises
    ------
    CalibrationError
        A camera that cannot be calibrated (named), or too few shared instants.
    """
    start = time.perf_counter()
    for name, cam_run in zip(run.names, run.runs):
        try:
            calibrate_run(cam_run, config, pool)
        except CalibrationError as err:
            raise CalibrationError(f'camera {name}: {err}', err.details) from err
    seen_by_first = {r.index for r in run.accepted[0]}
    shared = set()
    for results in run.accepted[1:]:
        shared |= seen_by_first & {r.index for r in results}
    run.shared_instants = sorted(shared)
    observations = []
    mapper = pool.map if pool is not None else (lambda fn, items: list(map(fn, items)))
    for k, (results, cam_run) in enumerate(zip(run.accepted, run.runs)):
        picked = [r for r in results if r.index in shared]
        rectifier = Rectifier.from_camera(cam_run.result.camera)
        refined = mapper(_refine_one, [(_as_view(r), rectifier, config) for r in picked])
        for r, corners in zip(picked, refined):
            if corners is None:
                run.unrefined += 1
                continue
            observations.append(RigObservation(k, r.index, corners, r.motion.velocity_px_s))
    obj = object_points(config.board_cols, config.board_rows, config.square_size_m)
    run.rig = calibrate_rig([cam_run.result.camera for cam_run in run.runs], observations, obj,
                            cols=config.board_cols, rows=config.board_rows,
                            estimate_time_offsets=config.estimate_time_offset)
    run.seconds += time.perf_counter() - start
    return run
