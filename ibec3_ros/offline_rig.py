"""Calibrating a rig from recordings: several event cameras, and frame cameras, on one
clock or on clocks whose offsets are fitted.

Every event camera is one input: an event topic of a bag, or a recording of its own.
Each goes through :mod:`ibec3_ros.offline` as if it were alone, but on one window grid
(the earliest first event of all cameras), so that a window index is one instant in
every camera; each camera is calibrated from its own views (the same calibration as
alone, but for where its windows start). The windows that camera 0 and another camera
accepted at one instant have their corners re-located with the cameras' calibrations
(as views are, :mod:`ibec3_ros.core.refine`) and give the rig
(:func:`~ibec3_ros.core.rig.calibrate_rig`).

A frame camera (a sensor_msgs/Image topic) is calibrated from its frames' corners
(:func:`~ibec3_ros.core.frames.find_frame_corners`, the same view selection). Its
instants are its frames: camera 0's events are cut into a window centred on each
frame's stamp (the IWE shows the board at any chosen time, so at the frame's
mid-exposure), and each corner's image velocity from the neighbouring frames carries
the clock offset.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import time

import numpy as np

from .config import Ibec3Config, camera_names_problem
from .core.calibration import CalibrationResult
from .core.camera import Rectifier
from .core.events import window_between
from .core.frames import find_frame_corners, frame_detection, frame_velocities
from .core.pipeline import CalibrationSession, WindowResult, _light, _refine_one, \
    process_window
from .core.rig import RigCalibration, RigObservation, calibrate_rig
from .core.views import View
from .errors import ArgumentError, CalibrationError, RecordingError
from .io.bag import IMAGE, find_event_topic, iter_event_batches, iter_images, open_bag, \
    topic_namespace
from .io.recordings import iter_recording, recording_kind
from .offline import OfflineRun, WorkerPool, calibrate_run, first_event_ns, process_inputs

__all__ = ['RigInput', 'RigRun', 'RigFit', 'FrameInstants', 'process_rig', 'calibrate_rig_run',
           'fit_rig', 'camera_names', 'rig_window']


# Windows at frame times processed at once (memory: one window's events each).
_CHUNK_WINDOWS = 16
# A clock offset larger than this is no offset but a mistake (another recording, a
# stamp in another unit): the windows are not cut again for it.
MAX_CLOCK_OFFSET_S = 1.0
# Instant keys of frame camera j's frame k: FRAME_INSTANTS * (j + 1) + k (the event
# cameras' instants are window indices, far below).
FRAME_INSTANTS = 10 ** 9


@dataclass(frozen=True)
class RigInput:
    """One camera of a rig: a recording, and the bag's event topic (None: the only one,
    or a recording that is not a bag), or with ``images`` a bag's sensor_msgs/Image topic
    (a frame camera)."""

    path: Path
    topic: str | None = None
    images: bool = False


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
    frames: dict[int, 'FrameInstants'] = field(default_factory=dict)
    rig: RigCalibration | None = None
    shared_instants: list[int] = field(default_factory=list)
    unrefined: int = 0
    # Refined corners (None: refinement failed) by (camera, window reference time, ns).
    refined: dict = field(default_factory=dict)


def camera_names(topics: list[str | None], names: list[str] | None) -> list[str]:
    """Camera names of a rig's cameras, by topic (None: a recording of its own): the
    given ones, else each topic's namespace (``/left/events`` -> ``left``), else cam0,
    cam1, ... (camera_info_manager's characters only)."""
    if names:
        problem = camera_names_problem(names, len(topics))
        if problem:
            raise ArgumentError(f'camera names {list(names)}: {problem}')
        return list(names)
    out = []
    for k, topic in enumerate(topics):
        namespace = topic_namespace(topic or '') or ''
        name = ''.join(ch if ch.isalnum() or ch == '_' else '_' for ch in namespace)
        out.append(name or f'cam{k}')
    if len(set(out)) < len(out):
        out = [f'cam{k}' for k in range(len(topics))]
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
    if inputs[0].images:
        raise ArgumentError('the first camera of a rig must be an event camera')
    names = camera_names([item.topic for item in inputs], names)
    start = time.perf_counter()
    events = [item for item in inputs if not item.images]
    firsts = [first_event_ns(item.path, config, item.topic) for item in events]
    for item, first in zip(events, firsts):
        if first is None:
            raise RecordingError(f'{item.path}{" " + item.topic if item.topic else ""} holds '
                                 'no events')
    origin = min(firsts)
    runs, accepted, frames = [], [], {}
    for k, item in enumerate(inputs):
        def step(done, total, session, k=k):
            if progress is not None:
                progress(k, done, total, session)
        if item.images:
            frames[k] = _frame_camera(item, config, pool)
            runs.append(frames[k].run)
            accepted.append([])
            step(1, 1, frames[k].run.session)
            continue
        run = process_inputs([item.path], config, topic=item.topic, pool=pool,
                             keep_results=True, origin_ns=origin, progress=step)
        runs.append(run)
        accepted.append([r for r in run.session.take_results() if rig_window(r)])
    _frame_windows(inputs[0], frames, config, pool)
    return RigRun(list(inputs), names, runs, accepted, origin, time.perf_counter() - start,
                  frames=frames)


def _frame_windows(first: RigInput, frames: dict, config: Ibec3Config,
                   pool: WorkerPool | None) -> None:
    """Set every frame camera's ``event_views``: the first camera's windows centred on
    its frames' stamps, moved to the first camera's clock by its ``shift_s``."""
    times = sorted({s - int(round(f.shift_s * 1e9)) for f in frames.values()
                    for s in f.stamps_ns})
    if not times:
        return
    # A few windows at a time: each holds its own events (a compact copy), and only the
    # light results are kept.
    windows = _windows_at(first, config, times)
    results = []
    while chunk := [(w, config) for _, w in zip(range(_CHUNK_WINDOWS), windows)]:
        results += mapper(pool)(_window_result, chunk)
    at = {int(times[r.index]): r for r in results if rig_window(r)}
    for f in frames.values():
        shift = int(round(f.shift_s * 1e9))
        f.event_views = {k: at[s - shift] for k, s in enumerate(f.stamps_ns) if s - shift in at}


def rig_window(result: WindowResult) -> bool:
    """Whether a window can be a rig's view: accepted, of a moving board, its corners
    placed on the board (a whole board, or a partial view's block placed by the window
    before it: the cameras' views of one instant must share their corners' IDs)."""
    return (result.accepted and result.target == 'moving' and result.motion is not None
            and getattr(result.detection, 'placed', True))


def mapper(pool: WorkerPool | None):
    """``map`` in the pool's workers, or here."""
    return pool.map if pool is not None else (lambda fn, items: list(map(fn, items)))


@dataclass
class FrameInstants:
    """A frame camera's detected frames: stamps (ns, its clock), corners, each corner's
    velocity (px/s, None without a neighbouring frame), its run (views, calibration;
    None live), and camera 0's accepted windows at its stamps less ``shift_s`` (by
    frame): centred on them offline; live, the grid's window nearest, its corners moved
    by its velocity over ``event_dt_s[frame]`` (the stamp less the window's reference
    time, s)."""

    run: OfflineRun | None
    stamps_ns: list[int]
    corners: list[np.ndarray]
    velocities: list[np.ndarray | None]
    event_views: dict[int, WindowResult] = field(default_factory=dict)
    shift_s: float = 0.0
    event_dt_s: dict[int, float] = field(default_factory=dict)


def _corners_of(task) -> np.ndarray | None:
    image, cols, rows, markers = task
    return find_frame_corners(image, cols, rows, markers)


def _frame_camera(item: RigInput, config: Ibec3Config, pool: WorkerPool | None) -> FrameInstants:
    """Read a frame camera's frames, find the board on each, keep its views."""
    start = time.perf_counter()
    reader = open_bag(item.path)
    try:
        frames = list(iter_images(reader, item.topic))
    finally:
        reader.close()
    if not frames:
        raise RecordingError(f'{item.topic} in {item.path} holds no frames')
    sizes = {image.shape for _, image in frames}
    if len(sizes) > 1:
        raise RecordingError(f'the frames of {item.topic} change size: {sorted(sizes)}')
    height, width = sizes.pop()
    cols, rows = config.corner_grid
    found = mapper(pool)(_corners_of, [(image, cols, rows, config.marker_board)
                                       for _, image in frames])
    detected = [(stamp, c) for (stamp, _), c in zip(frames, found) if c is not None]
    session = CalibrationSession(config, width, height)
    for k, ((stamp, image), corners) in enumerate(zip(frames, found)):
        session.record_frame(None if corners is None else
                             frame_detection(corners, cols, rows),
                             stamp, k, image)
    stamps = [s for s, _ in detected]
    run = OfflineRun(session, None, item.topic, IMAGE, time.perf_counter() - start,
                     inputs=[{'path': str(item.path), 'kind': 'rosbag2',
                              'frames': len(frames), 'detected': len(detected)}])
    corners = [c for _, c in detected]
    return FrameInstants(run, stamps, corners,
                         frame_velocities(np.array(stamps, dtype=np.int64), corners))


def _event_batches(item: RigInput, config: Ibec3Config):
    """The event batches of an event camera's input, in time order."""
    if recording_kind(item.path) != 'rosbag2':
        yield from iter_recording(item.path, width=config.sensor_width,
                                  height=config.sensor_height)
        return
    reader = open_bag(item.path)
    try:
        yield from iter_event_batches(reader, find_event_topic(reader, item.topic),
                                      width=config.sensor_width, height=config.sensor_height)
    finally:
        reader.close()


def _windows_at(item: RigInput, config: Ibec3Config, stamps_ns: list[int]):
    """Windows of ``window_s`` centred on each stamp (sorted, ns): EventWindow ``index`` k
    for ``stamps_ns[k]``, times from its start. Stamps without events around are left
    out."""
    half_ns = int(round(config.window_s * 1e9 / 2))
    batches = _event_batches(item, config)
    pending: list = []          # batches that may still hold events of a coming window
    end_ns = None               # time of the last event read
    for k, stamp in enumerate(stamps_ns):
        lo, hi = stamp - half_ns, stamp + half_ns
        while end_ns is None or end_ns < hi:
            batch = next(batches, None)
            if batch is None:
                break
            if len(batch):
                pending.append(batch)
                end_ns = batch.last_ns
        pending = [b for b in pending if b.last_ns >= lo]
        window = window_between(pending, lo, hi, k)
        if window is not None:
            yield window


def _window_result(task) -> WindowResult:
    """One window through the pipeline, as a light result (a pool's task)."""
    window, config = task
    return _light(process_window(window, config))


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
    run.rig = _fit_rig(run, config, pool)
    if run.frames and config.estimate_time_offset:
        # Once more with the first camera's windows cut where each frame camera's clock
        # offset puts its frames: what is left of the offset is small, and so is what
        # the frames' velocities (central differences) carry of it.
        offsets = {k: float(run.rig.clock_offsets_s[k]) for k in run.frames}
        wild = {run.names[k]: v for k, v in offsets.items() if abs(v) > MAX_CLOCK_OFFSET_S}
        if wild:
            raise CalibrationError(
                'clock offsets of ' + ', '.join(f'{n} {v:.3f} s' for n, v in wild.items())
                + f' (more than {MAX_CLOCK_OFFSET_S:g} s): not one rig\'s recording, or '
                'stamps in another unit')
        for k, frames in run.frames.items():
            frames.shift_s = offsets[k]
        _frame_windows(run.inputs[0], run.frames, config, pool)
        run.rig = _fit_rig(run, config, pool)
    run.seconds += time.perf_counter() - start
    return run


def _fit_rig(run: RigRun, config: Ibec3Config, pool: WorkerPool | None) -> RigCalibration:
    """The rig from the windows camera 0 and another camera accepted at one instant."""
    fit = fit_rig([cam_run.result for cam_run in run.runs], run.accepted, config,
                  frames=run.frames, refined=run.refined, pool=pool)
    run.shared_instants, run.unrefined = fit.shared_instants, fit.unrefined
    return fit.rig


@dataclass(frozen=True)
class RigFit:
    """A rig fitted from its cameras' windows: the calibration, the instants camera 0
    shared with another camera, and how many of their windows could not be refined."""

    rig: RigCalibration
    shared_instants: list[int]
    unrefined: int


def fit_rig(calibrations: list[CalibrationResult], accepted: list[list[WindowResult]],
            config: Ibec3Config, *, frames: dict | None = None, refined: dict | None = None,
            pool: WorkerPool | None = None) -> RigFit:
    """Fit a rig from each camera's accepted windows (light results, ``index`` the
    instant on the rig's one window grid) and its calibration (``calibrations``: the
    intrinsics, held, and their covariance, carried into the rig's standard
    deviations): the windows camera 0 and another camera accepted at one instant have
    their corners re-located with the cameras' calibrations (cached in ``refined``, by
    camera and window reference time), frame cameras' observations (``frames``) are
    taken as they are.

    Raises
    ------
    CalibrationError
        Too few shared instants (:func:`~ibec3_ros.core.rig.calibrate_rig`).
    """
    cameras = [c.camera for c in calibrations]
    frames = frames or {}
    refined = {} if refined is None else refined
    unrefined = 0
    moved_s: dict[int, float] = {}      # camera 0's corners moved to a frame's time
    seen_by_first = {r.index for r in accepted[0]}
    shared = set()
    for results in accepted[1:]:
        shared |= seen_by_first & {r.index for r in results}
    shared_instants = sorted(shared)
    # Per camera: (instant, window result) of the windows to refine; frame cameras'
    # observations as they are.
    windows: list[list] = [[] for _ in cameras]
    observations = []
    for k, results in enumerate(accepted):
        windows[k] += [(r.index, r) for r in results if r.index in shared]
    for j, (k, camera_frames) in enumerate(sorted(frames.items())):
        for f, window in camera_frames.event_views.items():
            instant = FRAME_INSTANTS * (j + 1) + f
            if camera_frames.velocities[f] is None:
                continue
            windows[0].append((instant, window))
            moved_s[instant] = camera_frames.event_dt_s.get(f, 0.0)
            observations.append(RigObservation(k, instant, camera_frames.corners[f],
                                               camera_frames.velocities[f]))
            shared_instants.append(instant)
    for k, (picked, camera) in enumerate(zip(windows, cameras)):
        todo = [(instant, r) for instant, r in picked if (k, r.t_ref_ns) not in refined]
        if todo:
            rectifier = Rectifier.from_camera(camera)
            corners = mapper(pool)(_refine_one, [(_as_view(r), rectifier, config)
                                                 for _, r in todo])
            refined.update({(k, r.t_ref_ns): c for (_, r), c in zip(todo, corners)})
        for instant, r in picked:
            corners = refined[(k, r.t_ref_ns)]
            if corners is None:
                unrefined += 1
                continue
            if k == 0 and moved_s.get(instant):
                # The IWE's corners at another time of its window, by its own motion.
                corners = corners + moved_s[instant] * r.motion.velocity_px_s
            observations.append(RigObservation(k, instant, corners, r.motion.velocity_px_s))
    obj = config.board_points
    shifts = np.zeros(len(cameras))
    for k, camera_frames in frames.items():
        shifts[k] = camera_frames.shift_s
    # Beside frame cameras, the event cameras' lags are seen (two event cameras share
    # theirs: what they see of it is the difference, about nothing).
    lags = [bool(frames) and config.estimate_time_offset and k not in frames
            for k in range(len(cameras))]
    cols, rows = config.corner_grid
    rig = calibrate_rig(cameras, observations, obj, cols=cols, rows=rows,
                        estimate_time_offsets=config.estimate_time_offset,
                        time_shifts_s=shifts, estimate_event_lags=lags,
                        intrinsics=[c.covariance for c in calibrations])
    return RigFit(rig, shared_instants, unrefined)
