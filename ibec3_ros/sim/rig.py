"""Simulated camera rigs: one board waved in front of several event cameras, and frame
cameras beside them.

The first camera's simulation draws the hand's motion; every other camera sees the same
board from its own pose (``R_cn_c0``, ``t_cn_c0``), through its own lens and pixels
(its own seed), and stamps its events on a clock that may run ``clock_offset_s`` ahead
of the first camera's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterator

import numpy as np

from ..core.camera import CameraModel
from ..errors import ArgumentError
from .motion import _TrajectoryBase, rotation_matrix
from .presets import _with_sensor, camera_scene
from .frames import render_frame
from .simulate import SimulationResult, SimulationSpec, simulate

__all__ = ['RigCamera', 'FrameCamera', 'RigSpec', 'SeenFrom', 'simulate_rig', 'rig_frames',
           'RIG_PRESETS', 'rig_preset']


@dataclass(frozen=True)
class RigCamera:
    """A camera of a rig beside the first one.

    Attributes
    ----------
    camera : CameraModel
    rotation_deg : (float, float, float)
        ``R_cn_c0`` as angles about x, y, z (Rz @ Ry @ Rx), degrees.
    translation_m : (float, float, float)
        ``t_cn_c0``: the first camera's origin in this camera's frame, metres (a camera
        10 cm to the right of the first has (-0.1, 0, 0)).
    clock_offset_s : float
        This camera's clock minus the first's, seconds.
    seed : int
        Its pixels' own randomness (thresholds, noise).
    """

    camera: CameraModel
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    translation_m: tuple[float, float, float] = (-0.1, 0.0, 0.0)
    clock_offset_s: float = 0.0
    seed: int = 1

    @property
    def rotation(self) -> np.ndarray:
        return rotation_matrix(*np.radians(self.rotation_deg))

    @property
    def translation(self) -> np.ndarray:
        return np.asarray(self.translation_m, dtype=float)


@dataclass(frozen=True)
class FrameCamera:
    """A frame camera of a rig (an RGB camera beside the event camera): poses as
    :class:`RigCamera`'s, frames of ``exposure_s`` at ``rate_hz``, stamped at their
    mid-exposure on a clock ``clock_offset_s`` ahead of the first camera's."""

    camera: CameraModel
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    translation_m: tuple[float, float, float] = (-0.08, 0.0, 0.0)
    clock_offset_s: float = 0.0
    rate_hz: float = 20.0
    exposure_s: float = 0.005
    noise: float = 0.01

    rotation = RigCamera.rotation
    translation = RigCamera.translation


@dataclass(frozen=True)
class RigSpec:
    """The first camera's simulation (board, motion, sensor, duration, seed), the other
    event cameras of the rig and its frame cameras."""

    first: SimulationSpec
    others: tuple[RigCamera, ...]
    frames: tuple[FrameCamera, ...] = ()

    def specs(self) -> list[SimulationSpec]:
        """Every camera's simulation spec (the others: the first's, with their camera,
        seed and clock)."""
        out = [self.first]
        for k, cam in enumerate(self.others, start=1):
            out.append(replace(self.first, camera=cam.camera,
                               seed=int(self.first.seed * 1000 + cam.seed),
                               t0_ns=self.first.t0_ns + int(round(cam.clock_offset_s * 1e9)),
                               name=f'{self.first.name}_cam{k}'))
        return out


class SeenFrom(_TrajectoryBase):
    """Another camera's view of a trajectory: poses in the frame of a camera at
    ``R_cn_c0``, ``t_cn_c0`` from the trajectory's own camera."""

    def __init__(self, trajectory: _TrajectoryBase, spec: SimulationSpec,
                 rotation: np.ndarray, translation: np.ndarray) -> None:
        self.trajectory = trajectory
        self.spec = spec
        self.rotation = np.asarray(rotation, dtype=float)
        self.translation = np.asarray(translation, dtype=float)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        R, T = self.trajectory.pose(t)
        return self.rotation @ R, self.rotation @ T + self.translation


def simulate_rig(rig: RigSpec, *, progress=None) -> list[SimulationResult]:
    """Simulate every camera of a rig; results in the rig's order (the first's
    trajectory is the hand's; the others' are :class:`SeenFrom` it).

    ``progress(fraction)`` is called now and then with the share of the whole rig done.
    """
    specs = rig.specs()
    results: list[SimulationResult] = []

    def part(k):
        return None if progress is None else (lambda f: progress((k + f) / len(specs)))
    results.append(simulate(specs[0], progress=part(0)))
    for k, (spec, cam) in enumerate(zip(specs[1:], rig.others), start=1):
        seen = SeenFrom(results[0].trajectory, spec, cam.rotation, cam.translation)
        results.append(simulate(spec, trajectory=seen, progress=part(k)))
    return results


def rig_frames(rig: RigSpec, trajectory: _TrajectoryBase, index: int = 0
               ) -> Iterator[tuple[int, np.ndarray]]:
    """(stamp ns, (H, W) uint8 frame) of frame camera ``index`` of a rig, ``trajectory``
    being the first camera's (:func:`simulate_rig`'s first result's)."""
    fc = rig.frames[index]
    spec = replace(rig.first, camera=fc.camera, name=f'{rig.first.name}_frame{index}')
    seen = SeenFrom(trajectory, spec, fc.rotation, fc.translation)
    rays = fc.camera.pixel_rays().astype(np.float32)
    rng = np.random.default_rng([rig.first.seed, 0xF4A, index])
    half = 0.5 * fc.exposure_s
    for mid_s in np.arange(half, rig.first.duration_s - half, 1.0 / fc.rate_hz):
        frame = render_frame(spec, seen, float(mid_s), exposure_s=fc.exposure_s,
                             noise=fc.noise, rng=rng, rays=rays)
        yield rig.first.t0_ns + int(round((mid_s + fc.clock_offset_s) * 1e9)), frame


def _pinhole(size, fx, fy, cx, cy, *dist) -> CameraModel:
    return CameraModel(*size, np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]),
                       np.array(dist, dtype=float), 'plumb_bob')


# The first camera of every rig is the paper's DAVIS346 lens (sim.PRESETS['davis346_paper'],
# but with k3 at zero: a camchain for Kalibr holds k1 k2 p1 p2 only).
_LEFT = _pinhole((346, 260), 292.0, 293.0, 163.0, 130.0, -0.43, 0.21, 0.0012, -0.0008, 0.0)
_RIGHT = _pinhole((346, 260), 288.5, 289.0, 176.0, 124.5, -0.41, 0.19, -0.0006, 0.0009, 0.0)
# A DAVIS240 pair (240 x 180, 18.5 um pixels, lenses like the 2.5 mm ones sold with it).
_LEFT240 = _pinhole((240, 180), 199.1, 198.9, 121.5, 89.0, -0.35, 0.14, 0.0005, -0.0003, 0.0)
# A VGA frame camera (6 um pixels) with a 3.1 mm lens.
_VGA = _pinhole((640, 480), 521.0, 520.4, 322.5, 238.0, -0.12, 0.08, 0.0005, -0.0003, 0.0)
_QVGA = _pinhole((320, 240), 265.0, 264.6, 161.5, 119.0, -0.15, 0.09, 0.0004, -0.0002, 0.0)
_RIGHT240 = _pinhole((240, 180), 200.3, 200.0, 118.7, 91.2, -0.34, 0.13, -0.0004, 0.0006, 0.0)

RIG_PRESETS: dict[str, RigSpec] = {
    # Two DAVIS346 10 cm apart, the right one turned 3 degrees towards the left one
    # (their fields of view overlap from 0.35 m on), one clock.
    'davis346_stereo': RigSpec(
        first=SimulationSpec(camera=_LEFT, name='davis346_stereo'),
        others=(RigCamera(_RIGHT, rotation_deg=(0.3, -3.0, 0.4),
                          translation_m=(-0.1, 0.001, 0.002)),)),
    # A DAVIS346 and a VGA frame camera 8 cm to its right, its clock 5 ms ahead.
    'davis346_frame': RigSpec(
        first=SimulationSpec(camera=_LEFT, name='davis346_frame'), others=(),
        frames=(FrameCamera(_VGA, rotation_deg=(0.5, -2.5, 0.3),
                            translation_m=(-0.08, 0.002, 0.001), clock_offset_s=0.005),)),
    # The same geometry with two DAVIS240 (the smallest sensors: quick to simulate).
    'davis240_stereo': RigSpec(
        first=camera_scene(_LEFT240, name='davis240_stereo'),
        others=(RigCamera(_RIGHT240, rotation_deg=(0.3, -3.0, 0.4),
                          translation_m=(-0.1, 0.001, 0.002)),)),
    # Both, and a QVGA frame camera between them.
    'davis240_rig': RigSpec(
        first=camera_scene(_LEFT240, name='davis240_rig'),
        others=(RigCamera(_RIGHT240, rotation_deg=(0.3, -3.0, 0.4),
                          translation_m=(-0.1, 0.001, 0.002)),),
        frames=(FrameCamera(_QVGA, rotation_deg=(0.5, -1.5, 0.3),
                            translation_m=(-0.05, 0.002, 0.001)),)),
}


def rig_preset(name: str, *, sensor: str | None = None, clock_offset_s: float | None = None,
               **overrides) -> RigSpec:
    """A named rig (:data:`RIG_PRESETS`) with the first camera's spec fields replaced by
    ``overrides`` (duration_s, seed, ...), a sensor behaviour for all cameras (a
    :data:`~ibec3_ros.sim.SENSOR_PRESETS` name) and optionally every other camera's
    clock offset."""
    try:
        rig = RIG_PRESETS[name]
    except KeyError:
        raise ArgumentError(f'unknown rig preset {name!r}; choose one of {sorted(RIG_PRESETS)}')
    overrides.setdefault('name', name if sensor in (None, 'ideal') else f'{name}_{sensor}')
    first = _with_sensor(rig.first, sensor, overrides)
    others, frames = rig.others, rig.frames
    if clock_offset_s is not None:
        others = tuple(replace(c, clock_offset_s=float(clock_offset_s)) for c in others)
        frames = tuple(replace(c, clock_offset_s=float(clock_offset_s)) for c in frames)
    return RigSpec(first, others, frames)
