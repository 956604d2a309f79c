"""Several cameras at once: the extrinsics of a rig and the offsets of its clocks.

Each camera is calibrated alone first (its own views, :mod:`.calibration`). The rig is
then fitted to the instants at which camera 0 and at least one other camera saw the
board: with the same window grid in every camera (one ``origin_ns``), a window index is
one instant, and each window's IWE shows the board at that instant whatever the motion.

Unknowns: every other camera's pose relative to camera 0 (``R_cn_c0``, ``t_cn_c0``:
x_cn = R x_c0 + t), the board's pose in camera 0 at every instant and, where the clocks
are not shared, each camera's clock offset ``dt_n`` (camera n's clock minus camera 0's,
seconds). A window of camera n stamped T shows the board as it was at camera 0's time
T - dt_n; its corners sit ``dt_n * v`` behind where the board is at T, v being the
window's fitted image velocity (px/s). So the prediction of a corner is
``project_n(R_n (R_b X + t_b) + t_n) - dt_n * v`` and all of it is one sparse robust
least-squares problem with the intrinsics held (:func:`calibrate_rig`); an instant
whose residual is an outlier is dropped and the fit repeated. Initial values
come from each observation's own board pose (PnP on undistorted rays) and a consensus
over the instants, which also settles the board's 180-degree ambiguity: a checkerboard
with even times odd squares looks the same turned round, so two cameras may number its
corners from opposite ends; the numbering that agrees with the consensus is taken.

Outputs for ROS users: the rectification of a pair (:func:`stereo_rectification`, as
``cv2.stereoRectify`` gives camera_calibration's stereo mode), the epipolar error of the
rectified corners (:func:`epipolar_errors`) and Kalibr's camchain YAML
(:func:`camchain_yaml`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix, lil_matrix
from scipy.spatial.transform import Rotation

from ..errors import ArgumentError, CalibrationError
from .calibration import IntrinsicsCovariance
from .camera import CameraModel
from .corners import seen

__all__ = ['RigObservation', 'RigCalibration', 'calibrate_rig', 'stereo_rectification',
           'epipolar_errors', 'rectified_rows', 'camchain_yaml', 'board_numberings', 'angle_deg',
           'MIN_INSTANTS']

# Fewest instants seen by camera 0 and another camera that a rig is fitted from.
MIN_INSTANTS = 5
# Relative rotations of one instant may differ from the consensus by this much and still
# count as agreeing with it (a wrong numbering is off by about 180 degrees).
CONSENSUS_DEG = 5.0
# An instant whose rms residual after the fit exceeds this many times the median
# instant's (and 1 px) is dropped and the fit repeated once.
OUTLIER_FACTOR = 4.0


@dataclass(frozen=True)
class RigObservation:
    """One camera's view of the board at one instant.

    Attributes
    ----------
    camera : int
        Index of the camera in the rig (0 is the reference).
    instant : int
        Key of the instant (the window's grid index): equal keys, one instant.
    corners : (rows * cols, 2) ndarray
        Row-major corners, pixels (the camera's own numbering of the board); NaN where
        a partial view did not see them.
    velocity_px_s : (2,) or (rows * cols, 2) ndarray, or None
        Image velocity, px/s (for the clock offset): an event window's fitted one, or
        each corner's (a frame camera's, from its neighbouring frames); None: still.
    """

    camera: int
    instant: int
    corners: np.ndarray
    velocity_px_s: np.ndarray | None = None


@dataclass
class RigCalibration:
    """Result of :func:`calibrate_rig`; arrays are indexed by camera (0: the reference).

    Attributes
    ----------
    cameras : list of CameraModel
        The intrinsics used (held).
    rotations : (N, 3, 3) ndarray
        ``R_cn_c0``: camera 0's frame to camera n's.
    translations : (N, 3) ndarray
        ``t_cn_c0``, metres (camera 0's origin in camera n's frame).
    time_offsets_s : (N,) ndarray
        Camera n's clock offset fitted from the velocities, seconds (0 where not
        estimated): what is left of it after ``time_shifts_s``.
    time_shifts_s : (N,) ndarray
        Offsets the instants were taken with already (camera 0's windows cut that much
        earlier than camera n's stamps), seconds.
    event_lags_px, std_event_lags_px : (N,) ndarray
        How far each camera's corners trail the board along their image motion, pixels,
        and its standard deviation (0 where not fitted). An event fires once the edge
        has crossed part of its pixel: the IWE's corners trail by a few tenths of a
        pixel whatever the speed, which a clock offset (a shift growing with the speed)
        cannot stand for.
    std_rotation_deg, std_translation_m : (N, 3) ndarray
        Standard deviations of the rotation vector's and the translation's components:
        the fit's own (its Jacobian and residuals clustered by instant: a view's corner
        errors move together) and what the cameras' intrinsics' covariances given to
        :func:`calibrate_rig` carry into them. An error all instants share (a bias) is
        not in them.
    std_time_offset_s : (N,) ndarray
        Likewise for the clock offsets (0 where not estimated).
    rms_px : (N,) ndarray
        Reprojection rms of each camera's observations after the fit.
    instants : list of int
        Instants used.
    instants_dropped : list of int
        Instants left out: an outlier, or a numbering that agrees with no consensus.
    observations : list of RigObservation
        The observations used, with the numbering the fit chose.
    """

    cameras: list[CameraModel]
    rotations: np.ndarray
    translations: np.ndarray
    time_offsets_s: np.ndarray
    std_rotation_deg: np.ndarray
    std_translation_m: np.ndarray
    std_time_offset_s: np.ndarray
    rms_px: np.ndarray
    instants: list[int]
    instants_dropped: list[int] = field(default_factory=list)
    observations: list[RigObservation] = field(default_factory=list)
    time_shifts_s: np.ndarray | None = None
    event_lags_px: np.ndarray | None = None
    std_event_lags_px: np.ndarray | None = None

    @property
    def clock_offsets_s(self) -> np.ndarray:
        """(N,) camera n's clock minus camera 0's, seconds."""
        shifts = 0.0 if self.time_shifts_s is None else self.time_shifts_s
        return self.time_offsets_s + shifts

    def transform(self, n: int) -> np.ndarray:
        """(4, 4) ``T_cn_c0``."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotations[n], self.translations[n]
        return T

    def relative(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of camera ``a``'s frame to camera ``b``'s: x_b = R x_a + t."""
        T = self.transform(b) @ np.linalg.inv(self.transform(a))
        return T[:3, :3], T[:3, 3]


def board_numberings(cols: int, rows: int) -> list[np.ndarray]:
    """Index permutations of a row-major corner array that number the same board from
    another corner with the same look: turned by 180 degrees (and by 90 and 270 for a
    square board). The first is the identity."""
    grid = np.arange(rows * cols).reshape(rows, cols)
    out = [grid.ravel(), grid[::-1, ::-1].ravel()]
    if cols == rows:
        out += [np.rot90(grid, 1).ravel(), np.rot90(grid, 3).ravel()]
    return out


def _board_pose(camera: CameraModel, corners: np.ndarray, object_points: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray] | None:
    """(R, t) of the board in the camera from one view (PnP on undistorted rays of the
    corners seen)."""
    mask = seen(corners)
    if mask.sum() < 4:
        return None
    xn, yn = camera.undistort_normalized(corners[mask, 0], corners[mask, 1])
    rays = np.stack([xn, yn], 1).astype(np.float64)
    if not np.all(np.isfinite(rays)):
        return None
    board = object_points[mask].astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(board, rays, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    ok, rvec, tvec = cv2.solvePnP(board, rays, np.eye(3), None,
                                  rvec, tvec, useExtrinsicGuess=True,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok or tvec[2, 0] <= 0:
        return None
    return cv2.Rodrigues(rvec)[0], tvec.ravel()


def angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """The angle of the rotation from ``Ra`` to ``Rb`` (each (3, 3)), degrees."""
    cos = 0.5 * (np.trace(Ra.T @ Rb) - 1.0)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def _mean_rotation(rotations: list[np.ndarray]) -> np.ndarray:
    """Chordal mean of rotation matrices."""
    u, _, vt = np.linalg.svd(np.sum(rotations, axis=0))
    R = u @ vt
    if np.linalg.det(R) < 0:
        u[:, -1] *= -1
        R = u @ vt
    return R


def _initial_extrinsic(poses0: dict, posesn: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """Consensus (R, t) of camera n from camera 0 over the instants both saw.

    ``poses0``: instant -> (R, t) of camera 0; ``posesn``: instant -> list of (R, t), one
    per numbering. The candidate agreed with by the most instants (within
    :data:`CONSENSUS_DEG`) wins; its agreeing candidates are averaged.
    """
    candidates = []
    for instant, per_numbering in posesn.items():
        R0, t0 = poses0[instant]
        for pose in per_numbering:
            if pose is None:
                continue
            R = pose[0] @ R0.T
            candidates.append((instant, R, pose[1] - R @ t0))
    if not candidates:
        return None
    rotations = np.array([R for _, R, _ in candidates])
    # cos(angle between two rotations) = (trace(Ra^T Rb) - 1) / 2, for all pairs.
    cos = 0.5 * (np.einsum('aij,bij->ab', rotations, rotations) - 1.0)
    close = cos > np.cos(np.radians(CONSENSUS_DEG))
    _, instant = np.unique([i for i, _, _ in candidates], return_inverse=True)
    per_instant = np.zeros((len(candidates), instant.max() + 1), bool)
    for k in range(instant.max() + 1):
        per_instant[:, k] = close[:, instant == k].any(axis=1)
    best = int(np.argmax(per_instant.sum(axis=1)))   # agreed with by the most instants
    agree = np.flatnonzero(close[best])
    return (_mean_rotation(list(rotations[agree])),
            np.median([candidates[k][2] for k in agree], axis=0))


class _RigProblem:
    """The rig's unknowns packed in one vector and its residuals (see module doc).

    Layout: for cameras 1..N-1 a rotation vector and a translation (6 each), then the
    clock offsets of the cameras in ``offset_cameras``, the event lags of those in
    ``lag_cameras``, then for every instant the board's rotation vector and translation
    in camera 0 (6 each).
    """

    def __init__(self, cameras, observations, object_points, offset_cameras, lag_cameras=()):
        self.cameras = list(cameras)
        self.n = len(cameras)
        self.obj = np.asarray(object_points, dtype=np.float64)
        self.observations = observations
        self.instants = sorted({o.instant for o in observations})
        self.slot = {k: i for i, k in enumerate(self.instants)}
        self.offset_cameras = list(offset_cameras)
        self.offset_slot = {c: 6 * (self.n - 1) + k for k, c in enumerate(self.offset_cameras)}
        self.lag_slot = {c: 6 * (self.n - 1) + len(self.offset_cameras) + k
                         for k, c in enumerate(lag_cameras)}
        self.board0 = 6 * (self.n - 1) + len(self.offset_cameras) + len(self.lag_slot)
        self.size = self.board0 + 6 * len(self.instants)
        # Per camera: its observations' instant slots, corners and corner velocities.
        self.groups = []
        K = len(self.obj)
        for c in range(self.n):
            obs = [o for o in observations if o.camera == c]
            if not obs:
                continue
            velocity = np.concatenate([np.zeros((K, 2)) if o.velocity_px_s is None
                                       else np.broadcast_to(o.velocity_px_s, (K, 2))
                                       for o in obs])
            speed = np.linalg.norm(velocity, axis=1, keepdims=True)
            direction = np.divide(velocity, speed, out=np.zeros_like(velocity),
                                  where=speed > 0)
            corners = np.concatenate([o.corners for o in obs])
            # A partial view's unseen corners: no residual (0, whatever the unknowns).
            weight = seen(corners).astype(np.float64)[:, None]
            self.groups.append((c, obs, np.array([self.slot[o.instant] for o in obs]),
                                np.nan_to_num(corners), velocity, direction, weight))

    def pack(self, rotations, translations, offsets, board_poses) -> np.ndarray:
        x = np.zeros(self.size)
        for c in range(1, self.n):
            x[6 * (c - 1):6 * (c - 1) + 3] = Rotation.from_matrix(rotations[c]).as_rotvec()
            x[6 * (c - 1) + 3:6 * c] = translations[c]
        for c, slot in self.offset_slot.items():
            x[slot] = offsets[c]
        for k, instant in enumerate(self.instants):
            R, t = board_poses[instant]
            x[self.board0 + 6 * k:self.board0 + 6 * k + 3] = Rotation.from_matrix(R).as_rotvec()
            x[self.board0 + 6 * k + 3:self.board0 + 6 * k + 6] = t
        return x

    def unpack(self, x: np.ndarray):
        rotations = np.tile(np.eye(3), (self.n, 1, 1))
        translations = np.zeros((self.n, 3))
        for c in range(1, self.n):
            rotations[c] = Rotation.from_rotvec(x[6 * (c - 1):6 * (c - 1) + 3]).as_matrix()
            translations[c] = x[6 * (c - 1) + 3:6 * c]
        offsets = np.zeros(self.n)
        for c, slot in self.offset_slot.items():
            offsets[c] = x[slot]
        return rotations, translations, offsets

    def lags(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros(self.n)
        for c, slot in self.lag_slot.items():
            out[c] = x[slot]
        return out

    def residuals(self, x: np.ndarray) -> np.ndarray:
        rotations, translations, offsets = self.unpack(x)
        lags = self.lags(x)
        boards = x[self.board0:].reshape(-1, 6)
        R_b = Rotation.from_rotvec(boards[:, :3]).as_matrix()
        out = []
        for c, obs, slots, corners, velocity, direction, weight in self.groups:
            # Board corners in camera 0 for every observation, then in camera c.
            pts = np.einsum('nij,kj->nki', R_b[slots], self.obj) + boards[slots, None, 3:]
            pts = pts.reshape(-1, 3) @ rotations[c].T + translations[c]
            if np.any(pts[:, 2] <= 1e-6):
                pts[:, 2] = np.maximum(pts[:, 2], 1e-6)
            uv = self.cameras[c].project(pts) - offsets[c] * velocity - lags[c] * direction
            out.append(((uv - corners) * weight).ravel())
        return np.concatenate(out)

    def sparsity(self):
        """Which unknowns each residual depends on."""
        K = len(self.obj)
        rows = sum(2 * K * len(obs) for _, obs, *_ in self.groups)
        J = lil_matrix((rows, self.size), dtype=np.int8)
        r = 0
        for c, obs, slots, *_ in self.groups:
            for slot in slots:
                block = slice(r, r + 2 * K)
                J[block, self.board0 + 6 * slot:self.board0 + 6 * slot + 6] = 1
                if c > 0:
                    J[block, 6 * (c - 1):6 * c] = 1
                if c in self.offset_slot:
                    J[block, self.offset_slot[c]] = 1
                if c in self.lag_slot:
                    J[block, self.lag_slot[c]] = 1
                r += 2 * K
        return J

    def seen_mask(self) -> np.ndarray:
        """(observations, K) bool: the corners each observation saw, in residual order."""
        return np.concatenate([weight[:, 0] > 0 for *_, weight in self.groups]).reshape(
            -1, len(self.obj))

    def instant_rms(self, x: np.ndarray) -> dict[int, float]:
        """Rms residual (px) of each instant over all its observations' corners seen."""
        res = self.residuals(x).reshape(-1, len(self.obj), 2)
        order = [o.instant for _, obs, *_ in self.groups for o in obs]
        sq: dict[int, list] = {}
        for instant, r, mask in zip(order, res, self.seen_mask()):
            sq.setdefault(instant, []).extend(np.sum(r[mask] ** 2, axis=1))
        return {k: float(np.sqrt(np.mean(v))) for k, v in sq.items()}


def _consistent_observations(cameras, observations, object_points, cols, rows):
    """Initial extrinsics and board poses, and the observations renumbered to agree with
    camera 0 (instants without camera 0, or that agree with no consensus, dropped)."""
    numberings = board_numberings(cols, rows)
    by_instant: dict[int, dict[int, RigObservation]] = {}
    for o in observations:
        by_instant.setdefault(o.instant, {})[o.camera] = o
    poses0 = {}
    for instant, views in by_instant.items():
        if 0 in views and len(views) > 1:
            pose = _board_pose(cameras[0], views[0].corners, object_points)
            if pose is not None:
                poses0[instant] = pose
    rotations = [np.eye(3)]
    translations = [np.zeros(3)]
    chosen = {instant: [by_instant[instant][0]] for instant in poses0}
    for c in range(1, len(cameras)):
        per_instant = {}
        for instant in poses0:
            view = by_instant[instant].get(c)
            if view is not None:
                per_instant[instant] = [_board_pose(cameras[c], view.corners[p], object_points)
                                        for p in numberings]
        initial = _initial_extrinsic(poses0, per_instant)
        if initial is None:
            raise CalibrationError(f'camera {c} never saw the board at an instant camera 0 '
                                   'saw it: no extrinsics')
        R, t = initial
        rotations.append(R)
        translations.append(t)
        for instant, per_numbering in per_instant.items():
            R0, _ = poses0[instant]
            angles = [np.inf if pose is None else angle_deg(pose[0] @ R0.T, R)
                      for pose in per_numbering]
            best = int(np.argmin(angles))
            if angles[best] < CONSENSUS_DEG:
                view = by_instant[instant][c]
                chosen[instant].append(RigObservation(c, instant, view.corners[numberings[best]],
                                                      view.velocity_px_s))
    kept = {k: v for k, v in chosen.items() if len(v) > 1}
    shared = {k for k, views in by_instant.items() if 0 in views and len(views) > 1}
    return (np.array(rotations), np.array(translations), {k: poses0[k] for k in kept},
            [o for v in kept.values() for o in v], sorted(shared - set(kept)))


def calibrate_rig(cameras: list[CameraModel], observations: list[RigObservation],
                  object_points: np.ndarray, *, cols: int, rows: int,
                  estimate_time_offsets: bool | list[bool] = False,
                  min_instants: int = MIN_INSTANTS,
                  time_shifts_s: np.ndarray | None = None,
                  estimate_event_lags: list[bool] | None = None,
                  intrinsics: list[IntrinsicsCovariance | None] | None = None
                  ) -> RigCalibration:
    """Extrinsics (and clock offsets) of a rig from views of one board at shared instants.

    Parameters
    ----------
    cameras : list of CameraModel
        Each camera's intrinsics (held fixed), camera 0 first.
    observations : list of RigObservation
        Every camera's views, keyed by instant; only instants seen by camera 0 and
        another camera count.
    object_points : (rows * cols, 3) ndarray
        The board's inner corners in its own frame, metres.
    cols, rows : int
        Inner corners per row and per column.
    estimate_time_offsets : bool or list of bool
        Fit each camera's clock offset (all cameras, or per camera; camera 0's is 0).
        Needs the observations' velocities.
    min_instants : int
        Fewest shared instants per camera.
    time_shifts_s : (N,) ndarray, optional
        Clock offsets the observations were taken with already (see
        :class:`RigCalibration`); kept in the result.
    estimate_event_lags : list of bool, optional
        Per camera: fit how far its corners trail the board along their image motion,
        pixels (an event camera's, :class:`RigCalibration`), observable beside a frame
        camera's (whose blur is symmetric); default none.
    intrinsics : list of IntrinsicsCovariance or None, optional
        Each camera's intrinsics' covariance (its calibration's): their uncertainty is
        carried into the standard deviations of the extrinsics and offsets (None: the
        camera's intrinsics taken as exact).

    Raises
    ------
    CalibrationError
        A camera shares too few instants with camera 0, or the fit failed.
    """
    n = len(cameras)
    if n < 2:
        raise ArgumentError('a rig needs at least two cameras')
    if isinstance(estimate_time_offsets, bool):
        estimate_time_offsets = [estimate_time_offsets] * n
    if len(estimate_time_offsets) != n:
        raise ArgumentError('estimate_time_offsets needs one flag per camera')
    obj = np.asarray(object_points, dtype=np.float64)
    rotations, translations, board_poses, used, dropped = _consistent_observations(
        cameras, observations, obj, cols, rows)
    for c in range(1, n):
        shared = len({o.instant for o in used if o.camera == c})
        if shared < min_instants:
            raise CalibrationError(f'camera {c} saw the board at {shared} instants camera 0 '
                                   f'saw it too; at least {min_instants} are needed')
    offset_cameras = [c for c in range(1, n) if estimate_time_offsets[c]]
    lag_cameras = [c for c in range(n) if estimate_event_lags and estimate_event_lags[c]]
    for attempt in range(2):
        problem = _RigProblem(cameras, used, obj, offset_cameras, lag_cameras)
        x0 = problem.pack(rotations, translations, np.zeros(n), board_poses)
        fit = least_squares(problem.residuals, x0, jac_sparsity=problem.sparsity(),
                            x_scale='jac', method='trf', tr_solver='lsmr')
        if not np.all(np.isfinite(fit.x)):
            raise CalibrationError('the rig fit diverged')
        rms = problem.instant_rms(fit.x)
        limit = max(1.0, OUTLIER_FACTOR * float(np.median(list(rms.values()))))
        bad = [k for k, v in rms.items() if v > limit]
        if attempt == 1 or not bad:
            break
        dropped = sorted(set(dropped) | set(bad))
        used = [o for o in used if o.instant not in set(bad)]
        rotations, translations, _ = problem.unpack(fit.x)
        boards = fit.x[problem.board0:].reshape(-1, 6)
        board_poses = {k: (Rotation.from_rotvec(b[:3]).as_matrix(), b[3:])
                       for k, b in zip(problem.instants, boards) if k not in set(bad)}
    rotations, translations, offsets = problem.unpack(fit.x)
    std_r, std_t, std_dt, std_lag = _standard_deviations(problem, fit, intrinsics or [])
    residuals = problem.residuals(fit.x).reshape(-1, len(obj), 2)
    cams = np.array([o.camera for _, obs, *_ in problem.groups for o in obs])
    squares = np.sum(residuals ** 2, axis=2)
    mask = problem.seen_mask()
    rms_px = np.array([float(np.sqrt(np.mean(squares[cams == c][mask[cams == c]])))
                       if np.any(cams == c) else np.nan for c in range(n)])
    return RigCalibration(list(cameras), rotations, translations, offsets, std_r, std_t,
                          std_dt, rms_px, problem.instants, dropped, used,
                          None if time_shifts_s is None else np.asarray(time_shifts_s, float),
                          problem.lags(fit.x), std_lag)


def _standard_deviations(problem: _RigProblem, fit,
                         intrinsics: list[IntrinsicsCovariance | None]):
    """Standard deviations of the extrinsics, offsets and lags.

    The fit's own part is its covariance clustered by instant (the sandwich ``B M B``,
    ``B`` the inverse normal matrix with the board poses in it, ``M`` the sum over
    instants of each instant's gradient's outer product, times G / (G - 1) for G
    instants). A view's corner errors are not independent: most of them is one shift,
    scale and shear of the whole view (docs/benchmarks.md, what an `indoor` view gets
    wrong), which moves the rig's pose as one error per instant does, not as 48
    independent ones. The Gauss-Newton covariance, which takes every corner's error as
    independent, was 3-8x smaller than the errors of the simulated rigs in the cameras'
    frames; clustered by instant it is about their size. What it cannot see is an error
    every instant shares (a bias).

    Each camera's intrinsics (held in the fit) add ``G C G^T``, ``C`` their covariance
    (``intrinsics``) and ``G = B J^T J_c`` how the fit's unknowns follow them (``J_c``
    the residuals' derivatives by the intrinsics, central differences): a principal
    point a pixel off turns that camera's frame, and the extrinsics with it, by about
    0.2 degrees on a DAVIS346.
    """
    J = fit.jac.tocsr() if hasattr(fit.jac, 'tocsr') else csr_matrix(np.asarray(fit.jac))
    JtJ = (J.T @ J)
    JtJ = JtJ.toarray() if hasattr(JtJ, 'toarray') else np.asarray(JtJ)
    residuals = np.asarray(fit.fun, dtype=np.float64)
    slots = [problem.slot[o.instant] for _, obs, *_ in problem.groups for o in obs]
    instant_of_row = np.repeat(slots, 2 * len(problem.obj))
    n_instants = len(problem.instants)
    # Row g: instant g's share of the cost's gradient, sum of residual x Jacobian row.
    gradients = (csr_matrix((residuals, (instant_of_row, np.arange(residuals.size))),
                            shape=(n_instants, residuals.size)) @ J).toarray()
    try:
        bread = np.linalg.inv(JtJ)
        cov = (bread @ (gradients.T @ gradients) @ bread
               * n_instants / max(n_instants - 1, 1))
        for c, given in enumerate(intrinsics):
            if given is not None and c < problem.n:
                follow = bread @ (J.T @ _intrinsics_jacobian(problem, fit.x, c, given))
                cov += follow @ given.matrix @ follow.T
    except np.linalg.LinAlgError:
        cov = np.full(JtJ.shape, np.nan)
    var = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    n = problem.n
    std_r = np.zeros((n, 3))
    std_t = np.zeros((n, 3))
    std_dt = np.zeros(n)
    for c in range(1, n):
        std_r[c] = np.degrees(var[6 * (c - 1):6 * (c - 1) + 3])
        std_t[c] = var[6 * (c - 1) + 3:6 * c]
    for c, slot in problem.offset_slot.items():
        std_dt[c] = var[slot]
    std_lag = np.zeros(n)
    for c, slot in problem.lag_slot.items():
        std_lag[c] = var[slot]
    return std_r, std_t, std_dt, std_lag


def _intrinsics_jacobian(problem: _RigProblem, x: np.ndarray, c: int,
                         given: IntrinsicsCovariance) -> np.ndarray:
    """(residuals, P) derivatives of the residuals at ``x`` by camera ``c``'s intrinsics
    ``given.names``: central differences of a hundredth of each one's deviation."""
    camera = problem.cameras[c]
    columns = []
    try:
        for k, name in enumerate(given.names):
            step = 1e-2 * float(np.sqrt(max(given.matrix[k, k], 0.0))) or 1e-9
            value = camera.intrinsic(name)
            sides = []
            for sign in (1.0, -1.0):
                problem.cameras[c] = camera.with_intrinsic(name, value + sign * step)
                sides.append(problem.residuals(x))
            columns.append((sides[0] - sides[1]) / (2.0 * step))
    finally:
        problem.cameras[c] = camera
    return np.stack(columns, axis=1)


def stereo_rectification(left: CameraModel, right: CameraModel, R: np.ndarray, t: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R1, R2, P1, P2) of a pair as camera_calibration's stereo mode writes them
    (``cv2.stereoRectify`` with zero disparity at infinity and alpha 0; the fisheye
    version for equidistant lenses). ``R``, ``t``: left's frame to right's."""
    if left.model != right.model and 'equidistant' in (left.model, right.model):
        raise ArgumentError('a pair of an equidistant and a pinhole lens has no common '
                            'rectification in OpenCV')
    size = (left.width, left.height)
    R = np.ascontiguousarray(R, dtype=np.float64)
    t = np.ascontiguousarray(t, dtype=np.float64).reshape(3, 1)
    if left.model == 'equidistant':
        R1, R2, P1, P2, _ = cv2.fisheye.stereoRectify(
            left.K, left.D.reshape(4, 1), right.K, right.D.reshape(4, 1), size, R, t,
            flags=cv2.CALIB_ZERO_DISPARITY, newImageSize=size, balance=0.0)
    else:
        R1, R2, P1, P2, *_ = cv2.stereoRectify(left.K, left.D, right.K, right.D, size, R, t,
                                               flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
    return R1, R2, P1, P2


def rectified_rows(camera: CameraModel, points: np.ndarray, R: np.ndarray,
                   focal_px: float) -> np.ndarray:
    """Rows (N,) of ``points`` (N, 2) in the rectified frame rotated by ``R`` from the
    camera's, in pixels of a focal length ``focal_px`` (undistorted by the camera's own
    converged inverse: OpenCV's undistortPoints stops after 5 steps, hundredths of a
    pixel off in a strongly distorted corner)."""
    xn, yn = camera.undistort_normalized(points[:, 0], points[:, 1])
    rays = np.stack([xn, yn, np.ones_like(xn)], 1) @ np.asarray(R).T
    return focal_px * rays[:, 1] / rays[:, 2]


def epipolar_errors(rig: RigCalibration, a: int = 0, b: int = 1) -> np.ndarray:
    """|y_a - y_b| of every corner both cameras saw at one instant, after rotating both
    into the pair's rectified frame (:func:`stereo_rectification`), in pixels of camera
    a's focal length; camera b's corners moved to camera a's clock by its fitted offset
    and velocity first."""
    R, t = rig.relative(a, b)
    R1, R2, _, _ = stereo_rectification(rig.cameras[a], rig.cameras[b], R, t)
    # Rows in camera a's pixels (the rectified images' own P may be scaled: a pair of
    # different image sizes gets one of a far larger focal length).
    focal = 0.5 * (rig.cameras[a].fx + rig.cameras[a].fy)
    by = {(o.camera, o.instant): o for o in rig.observations}
    dt = rig.time_offsets_s[b] - rig.time_offsets_s[a]
    out = []
    for instant in rig.instants:
        oa, ob = by.get((a, instant)), by.get((b, instant))
        if oa is None or ob is None:
            continue
        both = seen(oa.corners) & seen(ob.corners)
        cb = ob.corners if ob.velocity_px_s is None else ob.corners + dt * ob.velocity_px_s
        out.append(np.abs(rectified_rows(rig.cameras[a], oa.corners[both], R1, focal)
                          - rectified_rows(rig.cameras[b], cb[both], R2, focal)))
    return np.concatenate(out) if out else np.empty(0)


def _kalibr_distortion(camera: CameraModel) -> tuple[str, list[float]] | None:
    """Kalibr's distortion model and coefficients, or None where it has none for it."""
    d = np.asarray(camera.D, dtype=float)
    if camera.model == 'equidistant':
        return 'equidistant', [float(v) for v in d[:4]]
    if camera.model == 'plumb_bob' and (d.size < 5 or d[4] == 0.0):
        return 'radtan', [float(v) for v in d[:4]]
    return None


def camchain_yaml(rig: RigCalibration, topics: list[str]) -> str:
    """Kalibr's camchain YAML of the rig: per camera ``camera_model`` pinhole,
    ``intrinsics`` [fu, fv, pu, pv], ``distortion_model`` radtan or equidistant and its
    coefficients, ``resolution``, ``rostopic``, ``cam_overlaps``, and from the second on
    ``T_cn_cnm1`` (the previous camera's frame to this one's, 4x4). ``timeshift_cam_imu``
    is 0: it is the IMU's, for Kalibr to fill.

    Raises
    ------
    ArgumentError
        A camera whose model Kalibr cannot hold (k3 not zero, rational_polynomial):
        calibrate it with ``fix_k3`` or the equidistant model for a camchain.
    """
    lines = []
    n = len(rig.cameras)
    for c, (camera, topic) in enumerate(zip(rig.cameras, topics)):
        kalibr = _kalibr_distortion(camera)
        if kalibr is None:
            raise ArgumentError(f'camera {c} ({camera.model}, k3 {camera.D[4]:.4g}) has no '
                                'Kalibr distortion model (radtan holds k1 k2 p1 p2)')
        model, coeffs = kalibr
        intrinsics = (camera.fx, camera.fy, camera.cx, camera.cy)
        lines.append(f'cam{c}:')
        if c > 0:
            T = rig.transform(c) @ np.linalg.inv(rig.transform(c - 1))
            lines.append('  T_cn_cnm1:')
            lines += ['  - [' + ', '.join(repr(float(v)) for v in row) + ']' for row in T]
        lines += [f'  cam_overlaps: [{", ".join(str(k) for k in range(n) if k != c)}]',
                  '  camera_model: pinhole',
                  f'  distortion_coeffs: [{", ".join(repr(v) for v in coeffs)}]',
                  f'  distortion_model: {model}',
                  f'  intrinsics: [{", ".join(repr(float(v)) for v in intrinsics)}]',
                  f'  resolution: [{camera.width}, {camera.height}]',
                  f'  rostopic: {topic}',
                  '  timeshift_cam_imu: 0.0']
    return '\n'.join(lines) + '\n'
