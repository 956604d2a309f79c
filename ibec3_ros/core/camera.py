"""Camera models: projection, precise undistortion and the ray error between two models.

The distortion models are OpenCV's (and ROS's ``distortion_model`` names):

- ``plumb_bob``: (k1, k2, p1, p2, k3), radial-tangential.
- ``rational_polynomial``: (k1, k2, p1, p2, k3, k4, k5, k6).
- ``equidistant``: (k1, k2, k3, k4), OpenCV's fisheye model, theta_d = theta (1 + k1 theta^2
  + ...).

Distortion is evaluated here in numpy from the published formulas (OpenCV's
documentation), so that undistortion can be solved by Newton's method to 1e-9 px,
independently of OpenCV's fixed-iteration ``undistortPoints`` whose default stops well
short of that on strong lenses (and whose options differ between OpenCV 4 and 5).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ArgumentError

__all__ = ['CameraModel', 'DISTORTION_MODELS', 'INTRINSIC_NAMES', 'Rectifier', 'ray_error',
           'aligned_ray_angles', 'RayError']

DISTORTION_MODELS: dict[str, int] = {'plumb_bob': 5, 'rational_polynomial': 8, 'equidistant': 4}
# Each model's intrinsics by name: fx fy cx cy, then its distortion coefficients in
# OpenCV's order.
INTRINSIC_NAMES: dict[str, tuple[str, ...]] = {
    'plumb_bob': ('fx', 'fy', 'cx', 'cy', 'k1', 'k2', 'p1', 'p2', 'k3'),
    'rational_polynomial': ('fx', 'fy', 'cx', 'cy', 'k1', 'k2', 'p1', 'p2', 'k3', 'k4', 'k5',
                            'k6'),
    'equidistant': ('fx', 'fy', 'cx', 'cy', 'k1', 'k2', 'k3', 'k4')}
_K_ENTRIES = {'fx': (0, 0), 'fy': (1, 1), 'cx': (0, 2), 'cy': (1, 2)}


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with lens distortion.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    K : (3, 3) ndarray
        Camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels.
    D : (n,) ndarray
        Distortion coefficients of ``model`` (n = 5, 8 or 4).
    model : {'plumb_bob', 'rational_polynomial', 'equidistant'}
        Distortion model.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    model: str = 'plumb_bob'
    _cache: dict = field(default_factory=dict, compare=False, repr=False, hash=False)

    def __post_init__(self) -> None:
        if self.model not in DISTORTION_MODELS:
            raise ArgumentError(f'unknown distortion model {self.model!r}; '
                                f'expected one of {sorted(DISTORTION_MODELS)}')
        K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        D = np.zeros(DISTORTION_MODELS[self.model])
        given = np.asarray(self.D, dtype=np.float64).ravel()
        if given.size > D.size:
            raise ArgumentError(f'{self.model} takes {D.size} distortion coefficients, '
                                f'got {given.size}')
        D[:given.size] = given
        object.__setattr__(self, 'K', K)
        object.__setattr__(self, 'D', D)

    def intrinsic(self, name: str) -> float:
        """One intrinsic by name (:data:`INTRINSIC_NAMES`): pixels, or a distortion
        coefficient."""
        if name in _K_ENTRIES:
            return float(self.K[_K_ENTRIES[name]])
        return float(self.D[INTRINSIC_NAMES[self.model].index(name) - 4])

    def with_intrinsic(self, name: str, value: float) -> 'CameraModel':
        """The same camera with one intrinsic (by name) set to ``value``."""
        K, D = self.K.copy(), self.D.copy()
        if name in _K_ENTRIES:
            K[_K_ENTRIES[name]] = value
        else:
            D[INTRINSIC_NAMES[self.model].index(name) - 4] = value
        return CameraModel(self.width, self.height, K, D, self.model)

    def __getstate__(self) -> dict:
        # The cache (every pixel's ray, validity masks) is derived from the model and,
        # for a DAVIS346, 3x larger than everything else a refinement task sends a
        # worker process; the receiving side rebuilds what it needs.
        return {**self.__dict__, '_cache': {}}

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height), the order OpenCV wants."""
        return (self.width, self.height)

    # -- distortion in normalized coordinates -------------------------------------------

    def distort_normalized(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply lens distortion to ideal normalized coordinates (x/z, y/z)."""
        d = self.D
        if self.model == 'equidistant':
            r = np.hypot(xn, yn)
            theta = np.arctan(r)
            t2 = theta * theta
            theta_d = theta * (1 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3]))))
            scale = np.where(r > 1e-12, theta_d / np.maximum(r, 1e-12), 1.0)
            return xn * scale, yn * scale
        r2 = xn * xn + yn * yn
        radial = 1 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]))
        if self.model == 'rational_polynomial':
            radial = radial / (1 + r2 * (d[5] + r2 * (d[6] + r2 * d[7])))
        p1, p2 = d[2], d[3]
        xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
        return xd, yd

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points to pixels.

        Parameters
        ----------
        points_cam : (N, 3) ndarray
            Points in the camera frame (z forward), any unit.

        Returns
        -------
        (N, 2) ndarray
            Pixel coordinates (u, v).
        """
        pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        z = pts[:, 2]
        xd, yd = self.distort_normalized(pts[:, 0] / z, pts[:, 1] / z)
        u = self.K[0, 0] * xd + self.K[0, 1] * yd + self.K[0, 2]
        v = self.K[1, 1] * yd + self.K[1, 2]
        return np.stack([u, v], axis=1)

    def undistort_normalized(self, u: np.ndarray, v: np.ndarray, *,
                             iterations: int = 30, tolerance: float = 1e-12
                             ) -> tuple[np.ndarray, np.ndarray]:
        """Invert projection: pixels to ideal normalized coordinates, by Newton's method.

        Parameters
        ----------
        u, v : ndarray
            Pixel coordinates, any matching shapes.

        Returns
        -------
        xn, yn : ndarray
            Normalized coordinates whose distortion reproduces (u, v) to ``tolerance``
            (in normalized units, about 1e-10 px at typical focal lengths).
        """
        u = np.asarray(u, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        yd = (v - self.K[1, 2]) / self.K[1, 1]
        xd = (u - self.K[0, 2] - self.K[0, 1] * yd) / self.K[0, 0]
        if self.model == 'equidistant':
            return self._undistort_equidistant(xd, yd, iterations, tolerance)
        x, y = xd.copy(), yd.copy()
        h = 1e-7
        for _ in range(iterations):
            fx_, fy_ = self.distort_normalized(x, y)
            ex, ey = fx_ - xd, fy_ - yd
            if max(np.max(np.abs(ex), initial=0), np.max(np.abs(ey), initial=0)) < tolerance:
                break
            ax, ay = self.distort_normalized(x + h, y)
            bx, by = self.distort_normalized(x, y + h)
            j11, j21 = (ax - fx_) / h, (ay - fy_) / h
            j12, j22 = (bx - fx_) / h, (by - fy_) / h
            det = j11 * j22 - j12 * j21
            det = np.where(np.abs(det) < 1e-12, 1e-12, det)
            x = x - (j22 * ex - j12 * ey) / det
            y = y - (-j21 * ex + j11 * ey) / det
        return x, y

    def _undistort_equidistant(self, xd, yd, iterations, tolerance):
        d = self.D
        theta_d = np.hypot(xd, yd)
        theta = theta_d.copy()
        for _ in range(iterations):
            t2 = theta * theta
            f = theta * (1 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3])))) - theta_d
            df = 1 + t2 * (3 * d[0] + t2 * (5 * d[1] + t2 * (7 * d[2] + t2 * 9 * d[3])))
            step = f / np.where(np.abs(df) < 1e-12, 1e-12, df)
            theta = theta - step
            if np.max(np.abs(step), initial=0) < tolerance:
                break
        theta = np.clip(theta, 0, np.pi / 2 - 1e-9)
        scale = np.where(theta_d > 1e-12, np.tan(theta) / np.maximum(theta_d, 1e-12), 1.0)
        return xd * scale, yd * scale

    def _fold_radius(self, r_max: float) -> float:
        """Smallest undistorted radius (normalized) where the radial distortion stops
        increasing, up to ``r_max`` (inf if it does not)."""
        d = self.D
        r = np.linspace(0.0, r_max, 4001)
        if self.model == 'equidistant':
            theta = np.arctan(r)
            t2 = theta * theta
            radius = theta * (1 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3]))))
        else:
            r2 = r * r
            radial = 1 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]))
            if self.model == 'rational_polynomial':
                radial = radial / (1 + r2 * (d[5] + r2 * (d[6] + r2 * d[7])))
            radius = r * radial
        falling = np.flatnonzero(np.diff(radius) <= 0)
        return float(r[falling[0]]) if falling.size else float('inf')

    def valid_mask(self, step_px: float = 2.0) -> np.ndarray:
        """Where in the image the model is usable: one ray per pixel, no folding.

        On a grid of pixels every ``step_px``, a pixel is valid when undistortion finds
        a point that distorts back to it (within 0.01 px), the radial distortion keeps
        increasing from the centre out to that point (a fitted polynomial that turns
        back folds the image: two rays for one pixel), and the distortion's Jacobian
        is positive there (tangential terms can fold too).

        Returns
        -------
        (ceil(H / step), ceil(W / step)) bool ndarray
            Read-only (cached per step).
        """
        key = ('valid', float(step_px))
        if key not in self._cache:
            mask = self._valid_mask(step_px)
            mask.setflags(write=False)
            self._cache[key] = mask
        return self._cache[key]

    def _valid_mask(self, step_px: float) -> np.ndarray:
        v, u = np.mgrid[0:self.height:step_px, 0:self.width:step_px].astype(np.float64)
        with np.errstate(all='ignore'):
            xn, yn = self.undistort_normalized(u, v)
            xd, yd = self.distort_normalized(xn, yn)
            back_u = self.K[0, 0] * xd + self.K[0, 1] * yd + self.K[0, 2]
            back_v = self.K[1, 1] * yd + self.K[1, 2]
            converged = np.hypot(back_u - u, back_v - v) < 0.01
            r = np.hypot(xn, yn)
            # Over the pixels that invert only: one that does not can come back at a radius
            # of 1e9, and the fold search's samples up to there would all lie past the fold.
            inverted = np.isfinite(r) & converged
            r_max = float(r[inverted].max()) if inverted.any() else 0.0
            ok = inverted & (r < self._fold_radius(r_max) if r_max > 0 else True)
            h = 1e-6
            ax, ay = self.distort_normalized(xn + h, yn)
            bx, by = self.distort_normalized(xn, yn + h)
            det = (ax - xd) * (by - yd) - (bx - xd) * (ay - yd)
            ok &= det > 0
        return ok

    def valid_fraction(self, step_px: float = 2.0) -> float:
        """Share of the image where the model is usable (:meth:`valid_mask`), 0..1."""
        return float(np.mean(self.valid_mask(step_px)))

    def pixel_rays(self, u: np.ndarray | None = None, v: np.ndarray | None = None) -> np.ndarray:
        """Unit viewing rays of pixels (default: every pixel centre of the image).

        Returns
        -------
        (..., 3) float64 ndarray
            Unit vectors in the camera frame; shape (height, width, 3) by default.
        """
        if u is None or v is None:
            key = 'rays'
            if key not in self._cache:
                vv, uu = np.mgrid[0:self.height, 0:self.width].astype(np.float64)
                self._cache[key] = self.pixel_rays(uu, vv)
            return self._cache[key]
        xn, yn = self.undistort_normalized(u, v)
        rays = np.stack([xn, yn, np.ones_like(xn)], axis=-1)
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True)

    def with_K(self, K: np.ndarray) -> 'CameraModel':
        """Return a copy with another camera matrix."""
        return CameraModel(self.width, self.height, np.array(K, dtype=float), self.D, self.model)


@dataclass(frozen=True)
class RayError:
    """Difference between two camera models over a set of pixels.

    Attributes
    ----------
    mean_px, max_px, p95_px : float
        Mean, maximum and 95th percentile of the angle between the rays the two models
        assign to each pixel, after the best rotation of the camera frame, in pixels at
        the reference focal length (angle in radians times mean(fx, fy)).
    rotation_deg : float
        Angle of the best rotation, degrees.
    focal_error_pct : (2,) ndarray
        (fx, fy) relative errors in percent.
    principal_point_error_px : float
        Distance between the principal points, pixels.
    pixels : int
        Pixels compared.
    rotation : (3, 3) ndarray or None
        The best rotation itself: a true ray is ``rotation @`` the estimate's ray of the
        same pixel (how the estimate's camera frame sits in the true one; a rig's
        extrinsics estimated with these intrinsics are those of the rotated frames).
    """

    mean_px: float
    max_px: float
    rotation_deg: float
    focal_error_pct: np.ndarray
    principal_point_error_px: float
    p95_px: float = 0.0
    pixels: int = 0
    rotation: np.ndarray | None = None


def _best_rotation(source: np.ndarray, target: np.ndarray,
                   weight: np.ndarray | None = None) -> np.ndarray:
    """Rotation R minimizing sum w_i |R source_i - target_i|^2 (Kabsch), for (N, 3) unit
    vectors."""
    h = (source if weight is None else source * weight[:, None]).T @ target
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles between (N, 3) unit vectors, radians. atan2 of the cross and dot products
    is accurate at any angle; arccos of the dot product loses everything below about
    1e-8 rad to rounding (and rounds differently from one CPU to another)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1))


def ray_error(truth: CameraModel, estimate: CameraModel, *, step_px: int = 1,
              region: np.ndarray | None = None) -> RayError:
    """Compare an estimated camera model with the true one pixel by pixel.

    For each pixel centre (every ``step_px``-th), the angle between the ray of the true
    model and that of the estimate, after the rotation of the estimate's camera frame
    that best aligns all rays (a rotation absorbs a principal-point shift that harms no
    user of the calibration: it only re-defines the optical axis).

    Parameters
    ----------
    truth, estimate : CameraModel
        Of one image size.
    step_px : int
        Pixel grid spacing.
    region : (height, width) bool ndarray, optional
        Pixels to compare (e.g. those a board reached). Pixels where the true model has
        no ray (:meth:`CameraModel.valid_mask`: a fitted polynomial that turns back)
        are left out in any case, and so are pixels the estimate cannot undistort.

    Returns
    -------
    RayError
    """
    if (truth.width, truth.height) != (estimate.width, estimate.height):
        raise ArgumentError('camera models of different image sizes')
    vv, uu = np.mgrid[0:truth.height:step_px, 0:truth.width:step_px]
    keep = truth.valid_mask(step_px=1)[vv, uu]
    if region is not None:
        region = np.asarray(region, bool)
        if region.shape != (truth.height, truth.width):
            raise ArgumentError(f'region of shape {region.shape}; expected '
                                f'{(truth.height, truth.width)}')
        keep &= region[vv, uu]
    uu, vv = uu[keep].astype(np.float64), vv[keep].astype(np.float64)
    rt = truth.pixel_rays(uu, vv).reshape(-1, 3)
    with np.errstate(all='ignore'):
        re = estimate.pixel_rays(uu, vv).reshape(-1, 3)
    finite = np.all(np.isfinite(re), axis=1) & np.all(np.isfinite(rt), axis=1)
    rt, re = rt[finite], re[finite]
    if rt.shape[0] < 3:
        raise ArgumentError('fewer than three pixels to compare')
    rotation = _best_rotation(re, rt)
    angle = _angles(re @ rotation.T, rt)
    # Kabsch minimizes squared chord length; two Weiszfeld-like reweighting passes move it
    # towards the minimum of the mean angle, which is what is reported.
    for _ in range(2):
        candidate = _best_rotation(re, rt, 1.0 / np.maximum(angle, 1e-9))
        cand_angle = _angles(re @ candidate.T, rt)
        if cand_angle.mean() < angle.mean():
            rotation, angle = candidate, cand_angle
    f_ref = 0.5 * (truth.fx + truth.fy)
    rot_angle = np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0)))
    return RayError(
        mean_px=float(angle.mean() * f_ref),
        max_px=float(angle.max() * f_ref),
        rotation_deg=float(rot_angle),
        focal_error_pct=100.0 * np.array([estimate.fx / truth.fx - 1, estimate.fy / truth.fy - 1]),
        principal_point_error_px=float(np.hypot(estimate.cx - truth.cx, estimate.cy - truth.cy)),
        p95_px=float(np.percentile(angle, 95) * f_ref),
        pixels=int(angle.size),
        rotation=rotation,
    )


def aligned_ray_angles(rays: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Angles between (N, 3) unit rays and their ``reference`` after the rotation of
    ``rays`` that best aligns the two sets (Kabsch): :func:`ray_error`'s first step,
    radians, (N,)."""
    return _angles(rays @ _best_rotation(rays, reference).T, reference)


@dataclass(frozen=True)
class Rectifier:
    """Maps sensor pixels to an undistorted (pinhole) image of the same camera, and back.

    In the undistorted image a plane's motion is the simple field of
    :class:`~ibec3_ros.core.motion.PlanarFlow` and the board is one homography, which is
    what makes motion compensation and corner checks exact there. The canvas keeps the
    sensor's focal length and holds every pixel up to ``max_angle_deg`` off the axis
    (a wide lens's canvas is large, but it is only ever used cropped to one board).

    Attributes
    ----------
    camera : CameraModel
        The (estimated) camera whose distortion is removed.
    K : (3, 3) ndarray
        Pinhole camera matrix of the canvas.
    width, height : int
        Canvas size, pixels.
    map_x, map_y : (H, W) float32 ndarray
        Canvas coordinates of every sensor pixel centre.
    """

    camera: CameraModel
    K: np.ndarray
    width: int
    height: int
    map_x: np.ndarray
    map_y: np.ndarray

    @classmethod
    def from_camera(cls, camera: CameraModel, *, pad_px: int = 6,
                    max_angle_deg: float = 80.0) -> 'Rectifier':
        """Build the canvas and the per-pixel map of ``camera``.

        Pixels whose rays are more than ``max_angle_deg`` off the optical axis, or where
        the model does not invert or folds (:meth:`CameraModel.valid_mask`), cannot be
        shown in a pinhole image; they map outside the canvas and their events are left
        out.
        """
        rays = camera.pixel_rays()
        with np.errstate(divide='ignore', invalid='ignore'):
            xn = rays[..., 0] / rays[..., 2]
            yn = rays[..., 1] / rays[..., 2]
        limit = np.tan(np.radians(max_angle_deg))
        ok = np.isfinite(xn) & np.isfinite(yn) & (np.hypot(xn, yn) < limit) & (rays[..., 2] > 0)
        ok &= camera.valid_mask(step_px=1)
        if not ok.any():
            raise ArgumentError('the camera model maps no pixel to a ray in front of it')
        f = 0.5 * (camera.fx + camera.fy)
        x_lo, x_hi = float(xn[ok].min()), float(xn[ok].max())
        y_lo, y_hi = float(yn[ok].min()), float(yn[ok].max())
        fv = f  # the sensor's resolution at the centre; views are cropped to their board
        cx = pad_px - fv * x_lo
        cy = pad_px - fv * y_lo
        width = int(np.ceil(fv * (x_hi - x_lo))) + 2 * pad_px + 1
        height = int(np.ceil(fv * (y_hi - y_lo))) + 2 * pad_px + 1
        K = np.array([[fv, 0.0, cx], [0.0, fv, cy], [0.0, 0.0, 1.0]])
        map_x = np.where(ok, fv * xn + cx, -1e4).astype(np.float32)
        map_y = np.where(ok, fv * yn + cy, -1e4).astype(np.float32)
        return cls(camera, K, width, height, map_x, map_y)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    def events(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Canvas coordinates (float32) of events at sensor pixels (x, y)."""
        return self.map_x[y, x], self.map_y[y, x]

    def to_canvas(self, points: np.ndarray) -> np.ndarray:
        """Sensor pixel coordinates (N, 2) to canvas coordinates (N, 2)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        xn, yn = self.camera.undistort_normalized(pts[:, 0], pts[:, 1])
        return np.stack([self.K[0, 0] * xn + self.K[0, 2], self.K[1, 1] * yn + self.K[1, 2]], 1)

    def to_sensor(self, points: np.ndarray) -> np.ndarray:
        """Canvas coordinates (N, 2) back to sensor pixel coordinates (N, 2)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        xn = (pts[:, 0] - self.K[0, 2]) / self.K[0, 0]
        yn = (pts[:, 1] - self.K[1, 2]) / self.K[1, 1]
        return self.camera.project(np.stack([xn, yn, np.ones_like(xn)], 1))
