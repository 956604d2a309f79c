"""A simulated recording written as a ROS 2 bag, with its ground truth beside it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core.camera_info import CameraInfo, atomic_write_text, to_yaml
from ..io.bag import write_event_bag
from ..io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET
from .presets import preset as make_preset
from .rig import rig_frames, rig_preset, simulate_rig
from .simulate import simulate

__all__ = ['simulate_to_bag', 'simulate_rig_to_bag', 'rig_camera_names']


def simulate_to_bag(output: str | Path, *, preset: str, seconds: float, seed: int, sensor: str,
                    msgtype: str, encoding: str, topic: str, storage: str, rate_hz: float,
                    overwrite: bool = False, progress=None, board: dict | None = None
                    ) -> tuple[Path, object]:
    """Simulate a recording into a bag with ``ground_truth.yaml``; return (bag, result).

    Every choice is the caller's (``ibec3 simulate``'s options hold the defaults): the
    preset and sensor (:data:`~ibec3_ros.sim.PRESETS`, :data:`~ibec3_ros.sim.SENSOR_PRESETS`),
    seconds and seed, the message type ('dvs' or 'packet') and payload encoding, topic,
    storage ('sqlite3' or 'mcap') and messages per second; ``board``: fields of the
    preset's :class:`~ibec3_ros.sim.BoardSpec` to change (e.g. a ChArUco board's
    ``marker_size_m``).
    """
    spec = make_preset(preset, duration_s=seconds, seed=seed, sensor=sensor)
    if board:
        spec = replace(spec, board=replace(spec.board, **board))
    result = simulate(spec, progress=progress)
    out = write_event_bag(output, result.events, topic=topic,
                          msgtype=DVS_EVENT_ARRAY if msgtype == 'dvs' else EVENT_PACKET,
                          encoding=encoding, rate_hz=rate_hz, storage=storage,
                          overwrite=overwrite)
    atomic_write_text(out / 'ground_truth.yaml',
                      _truth(spec, preset, preset, sensor, len(result.events)),
                      keep_backup=False)
    return out, result


def _truth(spec, name: str, preset: str, sensor: str, events: int, rig: str = '') -> str:
    """camera_info YAML of a simulated camera, and how it was simulated."""
    b = spec.board
    return to_yaml(CameraInfo.from_camera(spec.camera, name)) + (
        f'# simulation\nsimulation:\n  preset: {preset}\n  sensor: {sensor}\n'
        f'  seconds: {spec.duration_s}\n  seed: {spec.seed}\n'
        + ''.join(f'  {key}: {value}\n' for key, value in b.config_params.items())
        + f'  events: {events}\n{rig}')


def rig_camera_names(events: int, frames: int = 0) -> list[str]:
    """Names of a simulated rig's cameras: left and right for a pair of event cameras,
    else cam0, cam1, ...; then frame0, frame1, ... for its frame cameras."""
    names = ['left', 'right'] if (events, frames) == (2, 0) else [f'cam{k}' for k in range(events)]
    return names + [f'frame{k}' for k in range(frames)]


def simulate_rig_to_bag(output: str | Path, *, rig: str, seconds: float, seed: int, sensor: str,
                        msgtype: str, encoding: str, storage: str, rate_hz: float,
                        clock_offset_s: float | None = None, overwrite: bool = False,
                        progress=None) -> tuple[Path, list]:
    """Simulate a rig (:data:`~ibec3_ros.sim.rig.RIG_PRESETS`) into one bag, a topic
    ``/<name>/events`` per event camera and ``/<name>/image_raw`` (sensor_msgs/Image)
    per frame camera (:func:`rig_camera_names`), with ``ground_truth_<name>.yaml`` per
    camera (camera_info, and ``R_cn_c0``, ``t_cn_c0`` and the clock offset relative to
    the first camera); return (bag, event cameras' results)."""
    spec = rig_preset(rig, sensor=sensor, duration_s=seconds, seed=seed,
                      clock_offset_s=clock_offset_s)
    results = simulate_rig(spec, progress=progress)
    names = rig_camera_names(len(results), len(spec.frames))
    frame_names = names[len(results):]
    images = {f'/{n}/image_raw': rig_frames(spec, results[0].trajectory, k)
              for k, n in enumerate(frame_names)}
    out = write_event_bag(output, {f'/{n}/events': r.events for n, r in zip(names, results)},
                          msgtype=DVS_EVENT_ARRAY if msgtype == 'dvs' else EVENT_PACKET,
                          encoding=encoding, rate_hz=rate_hz, storage=storage,
                          overwrite=overwrite, images=images)
    cameras = [(r.spec, len(r.events)) for r in results] + [
        (replace(spec.first, camera=fc.camera), 0) for fc in spec.frames]
    poses = [(np.eye(3), np.zeros(3), 0.0)] + [(c.rotation, c.translation, c.clock_offset_s)
                                               for c in spec.others + spec.frames]
    for name, (cam_spec, events), (R, t, offset) in zip(names, cameras, poses):
        extra = (f'  R_cn_c0: {[float(v) for v in R.ravel()]}\n'
                 f'  t_cn_c0_m: {[float(v) for v in t]}\n  clock_offset_s: {offset}\n')
        atomic_write_text(out / f'ground_truth_{name}.yaml',
                          _truth(cam_spec, name, rig, sensor, events, extra), keep_backup=False)
    return out, results
