"""How the board moves: hand-like waving (:class:`Trajectory`, drawn from a seed) or a
constant velocity (:class:`LinearTrajectory`, for tests with a known motion)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .scene import _ARM_M, board_object_points

if TYPE_CHECKING:
    from .simulate import SimulationSpec

__all__ = ['MotionSpec', 'Trajectory', 'LinearTrajectory', 'rotation_matrix']


@dataclass(frozen=True)
class MotionSpec:
    """Hand-like waving of the board.

    Attributes
    ----------
    distance_m : (float, float)
        Range of the board's distance from the camera, metres.
    sweep : float
        Fraction of the half field of view the board centre sweeps (1 reaches the
        image border).
    sweep_center : (float, float)
        Centre of the sweep, as fractions of the half field of view along x and y
        (0, 0: the image centre; (0.5, 0.5) with a sweep of 0.4 keeps the board in the
        lower right quarter).
    sweep_hz : (float, float)
        Range of the main waving frequencies, Hz.
    tilt_deg : float
        Peak tilt of the board out of the image plane, degrees.
    roll_deg : float
        Peak in-plane rotation of the board, degrees (on top of ``roll_offset_deg``).
    roll_offset_deg : float
        Mean in-plane rotation, degrees.
    tremor_m : float
        Amplitude of the hand's tremor (about 8 Hz), metres.
    """

    distance_m: tuple[float, float] = (0.33, 0.7)
    sweep: float = 0.85
    sweep_center: tuple[float, float] = (0.0, 0.0)
    sweep_hz: tuple[float, float] = (0.5, 1.3)
    tilt_deg: float = 30.0
    roll_deg: float = 25.0
    roll_offset_deg: float = 10.0
    tremor_m: float = 0.0006


def rotation_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation matrix Rz @ Ry @ Rx for angles in radians."""
    cx, sx = np.cos(rx), np.sin(rx)
    cy, sy = np.cos(ry), np.sin(ry)
    cz, sz = np.cos(rz), np.sin(rz)
    r_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    r_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    r_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return r_z @ r_y @ r_x


class _TrajectoryBase:
    """Shared geometry of trajectories: subclasses define :meth:`pose`."""

    spec: SimulationSpec

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def project_corners(self, t: float) -> np.ndarray:
        """True image positions of the board's inner corners at time ``t``, (K, 2) pixels."""
        R, T = self.pose(t)
        pts = board_object_points(self.spec.board) @ R.T + T
        return self.spec.camera.project(pts)

    def outline_points(self, t: float) -> np.ndarray:
        """Image points along the outline of the whole card (for render bounds), (M, 2)."""
        b = self.spec.board
        u0, u1, v0, v1 = b.pattern_box_m
        u0, u1 = u0 - b.margin_m - (_ARM_M if b.hand else 0.0), u1 + b.margin_m
        v0, v1 = v0 - b.margin_m, v1 + b.margin_m
        k = np.linspace(0, 1, 9)
        border = np.concatenate([
            np.stack([u0 + (u1 - u0) * k, np.full_like(k, v0)], 1),
            np.stack([u0 + (u1 - u0) * k, np.full_like(k, v1)], 1),
            np.stack([np.full_like(k, u0), v0 + (v1 - v0) * k], 1),
            np.stack([np.full_like(k, u1), v0 + (v1 - v0) * k], 1)])
        R, T = self.pose(t)
        pts = np.concatenate([border, np.zeros((border.shape[0], 1))], 1) @ R.T + T
        if np.any(pts[:, 2] <= 1e-3):
            return np.empty((0, 2))
        return self.spec.camera.project(pts)


class LinearTrajectory(_TrajectoryBase):
    """A board gliding at constant velocity, for tests with a known image-plane motion.

    Parameters
    ----------
    spec : SimulationSpec
    R : (3, 3) ndarray
        Fixed orientation (board to camera).
    T0 : (3,) ndarray
        Position of the board origin at t = 0, metres.
    velocity_m_s : (3,) ndarray
        Constant velocity, metres per second.
    """

    def __init__(self, spec: SimulationSpec, R: np.ndarray, T0: np.ndarray,
                 velocity_m_s: np.ndarray) -> None:
        self.spec = spec
        self.R = np.asarray(R, dtype=float)
        self.T0 = np.asarray(T0, dtype=float)
        self.velocity_m_s = np.asarray(velocity_m_s, dtype=float)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.R, self.T0 + t * self.velocity_m_s


class Trajectory(_TrajectoryBase):
    """Board pose as a smooth function of time: board frame to camera frame.

    The board's centre moves in angle (so it sweeps the field of view at any distance)
    and in distance; the board turns about its centre.
    """

    def __init__(self, spec: SimulationSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        m = spec.motion
        cam = spec.camera
        b = spec.board
        corners = board_object_points(b)
        self.center_board = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
        # Half field of view in normalized coordinates along x and y (through the edges).
        xs, _ = cam.undistort_normalized(np.array([0.0, cam.width - 1.0]),
                                         np.array([cam.cy, cam.cy]))
        _, ys = cam.undistort_normalized(np.array([cam.cx, cam.cx]),
                                         np.array([0.0, cam.height - 1.0]))
        self.half_fov = np.array([np.abs(xs).min(), np.abs(ys).min()])
        self.cam_center = np.array([
            0.5 * (xs[0] + xs[1]), 0.5 * (ys[0] + ys[1])])

        def waves(count: int, lo: float, hi: float) -> list[tuple[float, float, float]]:
            freqs = rng.uniform(lo, hi, count)
            phases = rng.uniform(0, 2 * np.pi, count)
            weights = rng.uniform(0.5, 1.0, count)
            weights = weights / weights.sum()
            return list(zip(freqs, phases, weights))

        lo, hi = m.sweep_hz
        self._waves = {
            'x': waves(3, lo, hi), 'y': waves(3, lo, hi),
            'z': waves(2, 0.1, 0.35),
            'rx': waves(2, 0.15, 0.5), 'ry': waves(2, 0.15, 0.5), 'rz': waves(2, 0.1, 0.4),
        }
        self._tremor = [waves(2, 6.0, 10.0) for _ in range(3)]

    @staticmethod
    def _eval(waves: list[tuple[float, float, float]], t: float) -> float:
        return float(sum(w * np.sin(2 * np.pi * f * t + ph) for f, ph, w in waves))

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Board pose at time ``t`` (seconds from the start).

        Returns
        -------
        R : (3, 3) ndarray
            Rotation from board frame to camera frame.
        T : (3,) ndarray
            Position of the board frame's origin in the camera frame, metres.
        """
        m = self.spec.motion
        d_lo, d_hi = m.distance_m
        z = d_lo + (d_hi - d_lo) * 0.5 * (1 + self._eval(self._waves['z'], t))
        # Normalized sweep (shrinks with the board's apparent size so it stays mostly
        # in view), then back to metres at distance z.
        sx, sy = m.sweep_center
        ax = self.cam_center[0] + self.half_fov[0] * (
            sx + m.sweep * self._eval(self._waves['x'], t))
        ay = self.cam_center[1] + self.half_fov[1] * (
            sy + m.sweep * self._eval(self._waves['y'], t))
        tremor = np.array([m.tremor_m * self._eval(w, t) for w in self._tremor])
        center_cam = np.array([ax * z, ay * z, z]) + tremor
        tilt = np.radians(m.tilt_deg)
        rx = tilt * self._eval(self._waves['rx'], t)
        ry = tilt * self._eval(self._waves['ry'], t)
        rz = np.radians(m.roll_offset_deg) + np.radians(m.roll_deg) * self._eval(
            self._waves['rz'], t)
        R = rotation_matrix(rx, ry, rz)
        T = center_cam - R @ self.center_board
        return R, T
