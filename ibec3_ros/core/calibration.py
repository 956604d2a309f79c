"""Intrinsic calibration from the kept views (IBEC3 Sec. 3.4) with OpenCV.

``cv2.calibrateCameraExtended`` for ``plumb_bob`` and ``rational_polynomial`` (which
report the standard deviation of every intrinsic), ``cv2.fisheye.calibrate`` for
``equidistant`` (whose standard deviations are computed here from the Jacobian of the
reprojection, with the board poses eliminated by a Schur complement). Image size is
passed as (width, height), as OpenCV expects (the upstream research code passed
(height, width)).

Views whose own reprojection error is an outlier among all views (above the median by
more than ``outlier_mads`` robust standard deviations) are dropped one at a time and
the calibration is repeated, so that one bad detection cannot bend the result.

A model that folds inside the image (where the board never reached, a fitted
polynomial may turn back: two rays for one pixel, an undistortion no one can use) is
not returned as it is: the fit is repeated holding the highest terms at zero (k3, then
k2; fisheye k4, then k3, k2), and of the fits, the one with the lowest error on views
held out of it (k-fold) among those valid on the whole image is kept (else the one
valid on most of it). ``valid_fraction`` tells how much of the image the result covers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import CalibrationError
from .camera import DISTORTION_MODELS, CameraModel

__all__ = ['CalibrationResult', 'calibrate', 'reprojection_errors', 'orientation_diversity',
           'MIN_ORIENTATION_DIVERSITY', 'held_out_rms', 'FULLY_VALID', 'covered_region']

# A model valid on this share of the image counts as valid everywhere (grid sampling).
FULLY_VALID = 0.999
_PINHOLE_FIX = {'k1': cv2.CALIB_FIX_K1, 'k2': cv2.CALIB_FIX_K2, 'k3': cv2.CALIB_FIX_K3,
                'k4': cv2.CALIB_FIX_K4, 'k5': cv2.CALIB_FIX_K5, 'k6': cv2.CALIB_FIX_K6}
_FISHEYE_FIX = {'k1': cv2.fisheye.CALIB_FIX_K1, 'k2': cv2.fisheye.CALIB_FIX_K2,
                'k3': cv2.fisheye.CALIB_FIX_K3, 'k4': cv2.fisheye.CALIB_FIX_K4}
# Fewer terms to try, in order, when a model folds inside the image.
_REDUCTIONS = {'plumb_bob': (('k3',), ('k2', 'k3')),
               'rational_polynomial': (('k4', 'k5', 'k6'), ('k3', 'k4', 'k5', 'k6')),
               'equidistant': (('k4',), ('k3', 'k4'), ('k2', 'k3', 'k4'))}

_PINHOLE_STD_NAMES = ('fx', 'fy', 'cx', 'cy', 'k1', 'k2', 'p1', 'p2', 'k3', 'k4', 'k5', 'k6')


@dataclass(frozen=True)
class CalibrationResult:
    """Outcome of :func:`calibrate`.

    Attributes
    ----------
    camera : CameraModel
        Estimated intrinsics and distortion.
    rms_px : float
        Root-mean-square reprojection error over all points of the views used, pixels.
    per_view_rms_px : (V,) ndarray
        RMS reprojection error of each view used, pixels.
    std : dict[str, float]
        Standard deviation of each intrinsic (fx, fy, cx, cy, then the distortion
        coefficients by name), from the calibration's covariance.
    views_used : list[int]
        Indices (into the input lists) of the views in the final calibration.
    views_dropped : list[int]
        Indices of the views dropped as outliers, in the order they were dropped.
    rvecs, tvecs : list[ndarray]
        Board poses of the views used.
    residuals : list[(K, 2) ndarray]
        Reprojection residuals (observed - projected) of each view used, pixels.
    valid_fraction : float
        Share of the image where the model is usable (one ray per pixel, no folding:
        :meth:`~ibec3_ros.core.camera.CameraModel.valid_fraction`).
    fixed_terms : tuple of str
        Distortion coefficients held at zero (``fix_k3``, or to keep the model valid).
    """

    camera: CameraModel
    rms_px: float
    per_view_rms_px: np.ndarray
    std: dict[str, float]
    views_used: list[int]
    views_dropped: list[int] = field(default_factory=list)
    rvecs: list[np.ndarray] = field(default_factory=list)
    tvecs: list[np.ndarray] = field(default_factory=list)
    residuals: list[np.ndarray] = field(default_factory=list)
    valid_fraction: float = 1.0
    fixed_terms: tuple[str, ...] = ()


def _project(camera: CameraModel, obj: np.ndarray, rvec: np.ndarray, tvec: np.ndarray):
    """Project object points and return (points (K, 2), jacobian (2K, n))."""
    if camera.model == 'equidistant':
        pts, jac = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3).astype(np.float64), rvec,
                                             tvec, camera.K, camera.D)
        return pts.reshape(-1, 2), jac
    pts, jac = cv2.projectPoints(obj.astype(np.float64), rvec, tvec, camera.K, camera.D)
    return pts.reshape(-1, 2), jac


def reprojection_errors(camera: CameraModel, object_points: np.ndarray,
                        image_points: list[np.ndarray], rvecs, tvecs) -> list[np.ndarray]:
    """Residuals (observed - projected) of each view, pixels."""
    return [np.asarray(img, float).reshape(-1, 2) - _project(camera, object_points, r, t)[0]
            for img, r, t in zip(image_points, rvecs, tvecs)]


def _fisheye_std(camera: CameraModel, obj: np.ndarray, images: list[np.ndarray],
                 rvecs, tvecs, rms: float) -> dict[str, float]:
    """Standard deviations of fisheye intrinsics: Schur complement over board poses."""
    # fisheye jacobian columns: fx fy cx cy k1..k4 rvec(3) tvec(3) alpha
    n_int = 8
    info = np.zeros((n_int, n_int))
    dof = 0
    for img, r, t in zip(images, rvecs, tvecs):
        _, jac = _project(camera, obj, r, t)
        j_int = jac[:, :n_int]
        j_ext = jac[:, 8:14]
        a = j_int.T @ j_int
        b = j_int.T @ j_ext
        c = j_ext.T @ j_ext
        info += a - b @ np.linalg.pinv(c) @ b.T
        dof += jac.shape[0] - 6
    dof -= n_int
    sigma2 = (rms ** 2) * 2 * sum(len(i) for i in images) / max(dof, 1)
    try:
        cov = np.linalg.inv(info) * sigma2
    except np.linalg.LinAlgError:
        return {}
    names = ('fx', 'fy', 'cx', 'cy', 'k1', 'k2', 'k3', 'k4')
    return {n: float(np.sqrt(max(cov[k, k], 0.0))) for k, n in enumerate(names)}


def _calibrate_once(object_points: np.ndarray, image_points: list[np.ndarray],
                    image_size: tuple[int, int], model: str, fixed: tuple[str, ...],
                    initial: CameraModel | None):
    width, height = image_size
    obj = [object_points.astype(np.float32).reshape(-1, 3)] * len(image_points)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    if model == 'equidistant':
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        for name in fixed:
            flags |= _FISHEYE_FIX[name]
        K0 = np.eye(3)
        D0 = np.zeros((4, 1))
        if initial is not None and initial.model == 'equidistant':
            K0, D0 = initial.K.copy(), initial.D.reshape(4, 1).copy()
            D0[[int(name[1]) - 1 for name in fixed]] = 0.0
            flags |= cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
        objs = [o.reshape(-1, 1, 3).astype(np.float64) for o in obj]
        imgs = [np.asarray(i, np.float64).reshape(-1, 1, 2) for i in image_points]
        rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
            objs, imgs, (width, height), K0, D0, flags=flags, criteria=criteria)
        camera = CameraModel(width, height, K, D.ravel(), model)
        std = _fisheye_std(camera, object_points, image_points, rvecs, tvecs, rms)
    else:
        flags = 0
        if model == 'rational_polynomial':
            flags |= cv2.CALIB_RATIONAL_MODEL
        for name in fixed:
            flags |= _PINHOLE_FIX[name]
        K0 = None
        D0 = None
        if initial is not None and initial.model == model:
            K0, D0 = initial.K.copy(), initial.D.copy()
            D0[[_PINHOLE_STD_NAMES.index(name) - 4 for name in fixed]] = 0.0
            flags |= cv2.CALIB_USE_INTRINSIC_GUESS
        imgs = [np.asarray(i, np.float32).reshape(-1, 1, 2) for i in image_points]
        out = cv2.calibrateCameraExtended(obj, imgs, (width, height), K0, D0, flags=flags,
                                          criteria=criteria)
        rms, K, D, rvecs, tvecs, std_int = out[:6]
        n_dist = DISTORTION_MODELS[model]
        camera = CameraModel(width, height, K, np.asarray(D).ravel()[:n_dist], model)
        std_int = np.asarray(std_int).ravel()
        names = _PINHOLE_STD_NAMES[:4 + n_dist]
        std = {n: float(std_int[k]) for k, n in enumerate(names) if k < std_int.size}
    residuals = reprojection_errors(camera, object_points, image_points, rvecs, tvecs)
    per_view = np.array([np.sqrt(np.mean(np.sum(r * r, axis=1))) for r in residuals])
    total = float(np.sqrt(np.mean(np.concatenate([np.sum(r * r, axis=1) for r in residuals]))))
    return camera, total, per_view, std, list(rvecs), list(tvecs), residuals


def held_out_rms(object_points: np.ndarray, image_points: list[np.ndarray],
                 image_size: tuple[int, int], model: str, fixed: tuple[str, ...] = (),
                 folds: int = 5) -> float:
    """RMS reprojection error of views held out of the calibration (k-fold), pixels.

    Each fold is calibrated without its views; each held-out view's pose is then found
    from its corners with the fold's model, and its residuals measured. Unlike the RMS
    of a fit, this grows when more terms only fit the noise of the views.
    """
    n = len(image_points)
    folds = max(2, min(folds, n))
    squares = []
    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    for k in range(folds):
        test = list(range(k, n, folds))
        train = [image_points[j] for j in range(n) if j % folds != k]
        try:
            camera = _calibrate_once(object_points, train, image_size, model, fixed, None)[0]
        except cv2.error:
            return float('inf')
        for j in test:
            pts = np.asarray(image_points[j], np.float64).reshape(-1, 2)
            with np.errstate(all='ignore'):
                xn, yn = camera.undistort_normalized(pts[:, 0], pts[:, 1])
            if not (np.all(np.isfinite(xn)) and np.all(np.isfinite(yn))):
                return float('inf')
            ok, rvec, tvec = cv2.solvePnP(obj, np.stack([xn, yn], 1), np.eye(3), None)
            if not ok:
                return float('inf')
            residual = pts - _project(camera, obj, rvec, tvec)[0]
            squares.append(np.sum(residual * residual, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(squares))))


def _board_outline(corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """Outline of a view's checkered area, (M, 2) pixels: its border corners, each moved
    out by one square (extrapolated from its inner neighbour, which follows the lens's
    curvature better than a straight quad)."""
    g = np.asarray(corners, np.float64).reshape(rows, cols, 2)
    if rows < 2 or cols < 2:
        return g.reshape(-1, 2)
    ext = np.empty((rows + 2, cols + 2, 2))
    ext[1:-1, 1:-1] = g
    ext[0, 1:-1] = 2 * g[0] - g[1]
    ext[-1, 1:-1] = 2 * g[-1] - g[-2]
    ext[:, 0] = 2 * ext[:, 1] - ext[:, 2]
    ext[:, -1] = 2 * ext[:, -2] - ext[:, -3]
    return np.concatenate([ext[0, :], ext[1:, -1], ext[-1, -2::-1], ext[-2:0:-1, 0]])


def covered_region(image_points: list[np.ndarray], cols: int, rows: int,
                   image_size: tuple[int, int], *, margin_px: float = 0.0) -> np.ndarray:
    """Pixels the views' boards covered: the union of their checkered areas.

    Parameters
    ----------
    image_points : list of (cols * rows, 2) ndarray
        Row-major corners of each view, pixels.
    cols, rows : int
        Inner corners per row and per column.
    image_size : (int, int)
        (width, height).
    margin_px : float
        Grow the region by this many pixels.

    Returns
    -------
    (height, width) bool ndarray
    """
    width, height = int(image_size[0]), int(image_size[1])
    mask = np.zeros((height, width), np.uint8)
    shift = 4   # sub-pixel polygon vertices (fillPoly's fixed point)
    for pts in image_points:
        outline = _board_outline(pts, cols, rows)
        if not np.all(np.isfinite(outline)):
            continue
        poly = np.round(outline * (1 << shift)).astype(np.int64)
        poly = np.clip(poly, -(1 << 28), 1 << 28).astype(np.int32)
        cv2.fillPoly(mask, [poly.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=shift)
    if margin_px >= 1:
        radius = int(round(margin_px))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
        mask = cv2.dilate(mask, kernel)
    return mask.astype(bool)


# Below this, the views leave the focal length and principal point free (see
# orientation_diversity): one pose repeated, or boards all parallel to the image, measure
# 0.000-0.002 with 0.1 px of noise; three views tilted 15 degrees apart measure 0.012.
MIN_ORIENTATION_DIVERSITY = 0.003


def orientation_diversity(image_points: list[np.ndarray], object_points: np.ndarray,
                          image_size: tuple[int, int]) -> float:
    """How much the views constrain the intrinsics, from their homographies (Zhang).

    Each view's homography H = K [r1 r2 t] gives two linear constraints on
    B = K^-T K^-1 (6 unknowns up to scale, with zero skew as one more). Views of one
    orientation give the same two constraints whatever their position, and B stays
    undetermined. Returned: the fifth singular value of the stacked, row-normalized
    constraints over the largest, in image coordinates scaled to [-1, 1]; 0 when the
    views cannot fix the intrinsics, about 0.05-0.2 for a well-waved board.
    """
    width, height = image_size
    scale = max(width, height) / 2.0
    plane = np.asarray(object_points, np.float64)[:, :2]
    rows = [np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])]        # zero skew
    for pts in image_points:
        uv = (np.asarray(pts, np.float64).reshape(-1, 2) - [width / 2.0, height / 2.0]) / scale
        H, _ = cv2.findHomography(plane, uv, 0)
        if H is None:
            continue
        h1, h2 = H[:, 0], H[:, 1]

        def v(a, b):
            return np.array([a[0] * b[0], a[0] * b[1] + a[1] * b[0], a[1] * b[1],
                             a[2] * b[0] + a[0] * b[2], a[2] * b[1] + a[1] * b[2], a[2] * b[2]])
        for row in (v(h1, h2), v(h1, h1) - v(h2, h2)):
            norm = np.linalg.norm(row)
            if norm > 0:
                rows.append(row / norm)
    if len(rows) < 5:
        return 0.0
    singular = np.linalg.svd(np.array(rows), compute_uv=False)
    return float(singular[4] / singular[0])


def calibrate(
    image_points: list[np.ndarray],
    object_points: np.ndarray,
    image_size: tuple[int, int],
    *,
    model: str = 'plumb_bob',
    fix_k3: bool = False,
    min_views: int = 4,
    outlier_mads: float = 4.0,
    max_dropped_fraction: float = 0.25,
    initial: CameraModel | None = None,
) -> CalibrationResult:
    """Calibrate intrinsics from views of a planar board.

    Parameters
    ----------
    image_points : list of (K, 2) ndarray
        Corners of each view, pixels, in the order of ``object_points``.
    object_points : (K, 3) ndarray
        Board corners in the board frame, metres.
    image_size : (int, int)
        (width, height) in pixels.
    model : {'plumb_bob', 'rational_polynomial', 'equidistant'}
        Distortion model.
    fix_k3 : bool
        Hold k3 at zero (plumb_bob and rational_polynomial).
    min_views : int
        Fewest views to calibrate from; outlier removal stops there too.
    outlier_mads : float
        A view is an outlier when its RMS exceeds the median by this many robust
        standard deviations (1.4826 x median absolute deviation), and by 50 %.
    max_dropped_fraction : float
        Never drop more than this fraction of the views.
    initial : CameraModel, optional
        Starting intrinsics (warm start), used when of the same model.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        Too few views, views of one orientation only (:func:`orientation_diversity`), or
        OpenCV failed.
    """
    if model not in DISTORTION_MODELS:
        raise CalibrationError(f'unknown distortion model {model!r}; '
                               f'expected one of {sorted(DISTORTION_MODELS)}')
    if len(image_points) < min_views:
        raise CalibrationError(f'{len(image_points)} views; at least {min_views} are needed')
    width, height = int(image_size[0]), int(image_size[1])
    if width <= 0 or height <= 0:
        raise CalibrationError(f'invalid image size {image_size}; expected (width, height)')
    n_points = object_points.shape[0]
    for k, pts in enumerate(image_points):
        if np.asarray(pts).reshape(-1, 2).shape[0] != n_points:
            raise CalibrationError(f'view {k} has {np.asarray(pts).size // 2} corners, '
                                   f'the board {n_points}')
        if not np.all(np.isfinite(pts)):
            raise CalibrationError(f'view {k} has non-finite corners')
    diversity = orientation_diversity(image_points, object_points, (width, height))
    if diversity < MIN_ORIENTATION_DIVERSITY:
        raise CalibrationError(
            f'the {len(image_points)} views do not fix the focal length and principal point: '
            f'they show the board in (nearly) one orientation (diversity {diversity:.4f} < '
            f'{MIN_ORIENTATION_DIVERSITY}); tilt the board differently between views')
    used = list(range(len(image_points)))
    dropped: list[int] = []
    max_drop = int(max_dropped_fraction * len(image_points))
    fixed: tuple[str, ...] = ('k3',) if fix_k3 and model != 'equidistant' else ()
    while True:
        try:
            camera, rms, per_view, std, rvecs, tvecs, residuals = _calibrate_once(
                object_points, [image_points[k] for k in used], (width, height), model, fixed,
                initial)
        except cv2.error as err:
            raise CalibrationError(f'OpenCV could not calibrate: {err}') from err
        if not np.all(np.isfinite(camera.K)) or not np.all(np.isfinite(camera.D)):
            raise CalibrationError('calibration diverged (non-finite intrinsics)')
        median = float(np.median(per_view))
        mad = 1.4826 * float(np.median(np.abs(per_view - median)))
        worst = int(np.argmax(per_view))
        limit = max(median + outlier_mads * mad, 1.5 * median)
        if per_view[worst] <= limit or len(used) <= min_views or len(dropped) >= max_drop:
            break
        dropped.append(used.pop(worst))
    fit = (camera, rms, per_view, std, rvecs, tvecs, residuals)
    valid = camera.valid_fraction()
    if valid < FULLY_VALID:
        fit, fixed, valid = _valid_fit(object_points, [image_points[k] for k in used],
                                       (width, height), model, fixed, fit, valid)
    camera, rms, per_view, std, rvecs, tvecs, residuals = fit
    return CalibrationResult(camera=camera, rms_px=rms, per_view_rms_px=per_view, std=std,
                             views_used=used, views_dropped=dropped, rvecs=rvecs, tvecs=tvecs,
                             residuals=residuals, valid_fraction=valid, fixed_terms=fixed)


def _valid_fit(object_points, image_points, image_size, model, fixed, fit, valid):
    """The fit to keep when ``fit`` folds inside the image (see the module's notes):
    (fit, fixed terms, valid fraction)."""
    candidates = [(fit, fixed, valid)]
    for extra in _REDUCTIONS[model]:
        terms = tuple(sorted(set(fixed) | set(extra)))
        if terms == fixed or any(terms == c[1] for c in candidates):
            continue
        try:
            reduced = _calibrate_once(object_points, image_points, image_size, model, terms,
                                      None)
        except cv2.error:
            continue
        if np.all(np.isfinite(reduced[0].K)) and np.all(np.isfinite(reduced[0].D)):
            candidates.append((reduced, terms, reduced[0].valid_fraction()))
    usable = [c for c in candidates if c[2] >= FULLY_VALID]
    if not usable:
        return max(candidates, key=lambda c: c[2])

    def held_out(candidate):
        return held_out_rms(object_points, image_points, image_size, model, candidate[1])
    return min(usable, key=held_out)
