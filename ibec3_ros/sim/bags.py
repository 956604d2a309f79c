"""A simulated recording written as a ROS 2 bag, with its ground truth beside it."""

from __future__ import annotations

from pathlib import Path

from ..core.camera_info import CameraInfo, atomic_write_text, to_yaml
from ..io.bag import write_event_bag
from ..io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET
from .presets import preset as make_preset
from .simulate import simulate

__all__ = ['simulate_to_bag']


def simulate_to_bag(output: str | Path, *, preset: str, seconds: float, seed: int, sensor: str,
                    msgtype: str, encoding: str, topic: str, storage: str, rate_hz: float,
                    overwrite: bool = False, progress=None) -> tuple[Path, object]:
    """Simulate a recording into a bag with ``ground_truth.yaml``; return (bag, result).

    Every choice is the caller's (``ibec3 simulate``'s options hold the defaults): the
    preset and sensor (:data:`~ibec3_ros.sim.PRESETS`, :data:`~ibec3_ros.sim.SENSOR_PRESETS`),
    seconds and seed, the message type ('dvs' or 'packet') and payload encoding, topic,
    storage ('sqlite3' or 'mcap') and messages per second.
    """
    spec = make_preset(preset, duration_s=seconds, seed=seed, sensor=sensor)
    result = simulate(spec, progress=progress)
    out = write_event_bag(output, result.events, topic=topic,
                          msgtype=DVS_EVENT_ARRAY if msgtype == 'dvs' else EVENT_PACKET,
                          encoding=encoding, rate_hz=rate_hz, storage=storage,
                          overwrite=overwrite)
    b = spec.board
    truth = to_yaml(CameraInfo.from_camera(spec.camera, preset)) + (
        f'# simulation\nsimulation:\n  preset: {preset}\n  sensor: {sensor}\n'
        f'  seconds: {seconds}\n  seed: {seed}\n'
        f'  board_cols: {b.cols}\n  board_rows: {b.rows}\n  square_size_m: {b.square_size_m}\n'
        f'  events: {len(result.events)}\n')
    atomic_write_text(out / 'ground_truth.yaml', truth, keep_backup=False)
    return out, result
