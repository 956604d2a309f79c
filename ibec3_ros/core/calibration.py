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

How many distortion terms the views support is chosen from the views themselves
(:func:`select_model`). The candidates are the full model and the fits with its highest
terms held at zero (k3, then k2 as well; fisheye k4, then k3, k2). A candidate may fold
(turn back: two rays for one pixel, an undistortion no one can use) only where no view
ever reached: outside the region the views' corners covered plus a margin of half a
corner spacing (:func:`covered_region`). Among those, each is judged by its error on views
held out of its fit (k-fold) and by the significance of its terms: a term is held at
zero only when its fitted value is within two standard deviations of zero and holding
it does not make the held-out error worse (:func:`select_model`). Real lenses' free-k3
fits often turn back in the outermost image corners where no board was; that is
allowed, and said (:class:`ImageSupport`: covered, extrapolated and folding shares of
the image).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np

from ..errors import CalibrationError
from .camera import DISTORTION_MODELS, INTRINSIC_NAMES, CameraModel, aligned_ray_angles
from .corners import seen, seen_block

__all__ = ['CalibrationResult', 'ExpectedRayError', 'ImageSupport', 'IntrinsicsCovariance',
           'ModelCandidate', 'calibrate', 'expected_ray_error',
           'reprojection_errors', 'orientation_diversity', 'MIN_ORIENTATION_DIVERSITY',
           'held_out_rms', 'covered_region', 'image_support', 'select_model',
           'SUPPORT_STEP_PX']

# Grid spacing of the validity and support maps, pixels.
SUPPORT_STEP_PX = 2.0
# Share of the covered region's grid points a candidate may fold on (grid sampling at the
# fold's edge; a fold through the views' region is far above it).
_MAX_FOLD_IN_COVERED = 0.002
# Difference in folding share of the image two candidates may have and still count as
# equally valid (a fit folding in the outermost corners is no worse than one that does
# not, where no view was).
_FOLD_TOLERANCE = 0.01
_PINHOLE_FIX = {'k1': cv2.CALIB_FIX_K1, 'k2': cv2.CALIB_FIX_K2, 'k3': cv2.CALIB_FIX_K3,
                'k4': cv2.CALIB_FIX_K4, 'k5': cv2.CALIB_FIX_K5, 'k6': cv2.CALIB_FIX_K6}
_FISHEYE_FIX = {'k1': cv2.fisheye.CALIB_FIX_K1, 'k2': cv2.fisheye.CALIB_FIX_K2,
                'k3': cv2.fisheye.CALIB_FIX_K3, 'k4': cv2.fisheye.CALIB_FIX_K4}
# Fewer terms to try, in order, when a model folds inside the image.
_REDUCTIONS = {'plumb_bob': (('k3',), ('k2', 'k3')),
               'rational_polynomial': (('k4', 'k5', 'k6'), ('k3', 'k4', 'k5', 'k6')),
               'equidistant': (('k4',), ('k3', 'k4'), ('k2', 'k3', 'k4'))}

_PINHOLE_STD_NAMES = INTRINSIC_NAMES['rational_polynomial']


@dataclass(frozen=True)
class IntrinsicsCovariance:
    """Covariance of a calibration's free intrinsics (the terms held at zero have none).

    Attributes
    ----------
    names : tuple of str
        The intrinsics, in the matrix's order (fx fy cx cy, then distortion terms:
        :data:`~ibec3_ros.core.camera.INTRINSIC_NAMES`).
    matrix : (P, P) ndarray
        Their covariance, pixels^2 (and the coefficients' units).
    """

    names: tuple[str, ...]
    matrix: np.ndarray

    def std(self) -> dict[str, float]:
        """Standard deviation of each intrinsic by name."""
        return {n: float(np.sqrt(max(self.matrix[k, k], 0.0))) for k, n in enumerate(self.names)}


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
    views_unrefined : list[int]
        Indices of views left out because their refinement failed (see
        :meth:`~ibec3_ros.core.pipeline.CalibrationSession.calibrate`).
    rvecs, tvecs : list[ndarray]
        Board poses of the views used.
    residuals : list[(K, 2) ndarray]
        Reprojection residuals (observed - projected) of each view used, pixels.
    valid_fraction : float
        Share of the image where the model is usable (one ray per pixel, no folding:
        :meth:`~ibec3_ros.core.camera.CameraModel.valid_fraction`).
    fixed_terms : tuple of str
        Distortion coefficients held at zero (``fix_k3``, or chosen by
        :func:`select_model`).
    support : ImageSupport or None
        Where the views covered the image, where the model extrapolates, where it folds.
    candidates : tuple of ModelCandidate
        The models :func:`select_model` compared (empty when it had no choice to make).
    covariance : IntrinsicsCovariance or None
        The free intrinsics' covariance (None from the cheaper passes, ``selection``
        'valid'): what a rig's extrinsics inherit of this camera's uncertainty.
    expected_error : ExpectedRayError or None
        The ray error that covariance implies (:func:`expected_ray_error`; None with it).
    """

    camera: CameraModel
    rms_px: float
    per_view_rms_px: np.ndarray
    std: dict[str, float]
    views_used: list[int]
    views_dropped: list[int] = field(default_factory=list)
    views_unrefined: list[int] = field(default_factory=list)
    rvecs: list[np.ndarray] = field(default_factory=list)
    tvecs: list[np.ndarray] = field(default_factory=list)
    residuals: list[np.ndarray] = field(default_factory=list)
    valid_fraction: float = 1.0
    fixed_terms: tuple[str, ...] = ()
    support: ImageSupport | None = None
    candidates: tuple[ModelCandidate, ...] = ()
    covariance: IntrinsicsCovariance | None = None
    expected_error: ExpectedRayError | None = None

    def model_note(self) -> str:
        """What model was kept, why, and what share of the image it stands on (one line
        for the CLI, ``~/calibrate``'s answer and the report)."""
        held = f'{", ".join(self.fixed_terms)} held at 0' if self.fixed_terms else 'all terms'
        compared = [c for c in self.candidates if np.isfinite(c.held_out_px)]
        why = (f' (by held-out error among {len(compared)} models)' if len(compared) > 1
               else '')
        text = f'{self.camera.model} with {held}{why}'
        if self.support is not None:
            text += '; ' + self.support.describe()
        if self.expected_error is not None:
            text += '; ' + self.expected_error.describe()
        return text


@dataclass(frozen=True)
class ImageSupport:
    """Where a calibration stands on its views and where it does not.

    Attributes
    ----------
    map : (ceil(H / step), ceil(W / step)) uint8 ndarray
        Per grid point: :attr:`COVERED` (within the corners of a view, or half a corner
        spacing from them), :attr:`EXTRAPOLATED` (no view reached it; the model is
        valid there but says nothing it was measured on) or :attr:`FOLDING` (the model
        turns back or does not invert there: undistorting points there is meaningless).
    step_px : float
        Grid spacing, pixels.
    covered_fraction, extrapolated_fraction, folding_fraction : float
        Shares of the image, summing to 1.
    """

    COVERED = 0
    EXTRAPOLATED = 1
    FOLDING = 2

    map: np.ndarray
    step_px: float
    covered_fraction: float
    extrapolated_fraction: float
    folding_fraction: float

    def describe(self) -> str:
        """One sentence for people: what share of the image the calibration stands on."""
        text = (f'views covered {100 * self.covered_fraction:.0f} % of the image; the model '
                f'extrapolates on {100 * self.extrapolated_fraction:.0f} %')
        if self.folding_fraction > 0:
            text += (f' and folds on {100 * self.folding_fraction:.1f} % (where no view '
                     'was: do not undistort points there)')
        return text

    def as_dict(self) -> dict[str, float]:
        return {'covered_pct': round(100 * self.covered_fraction, 2),
                'extrapolated_pct': round(100 * self.extrapolated_fraction, 2),
                'folding_pct': round(100 * self.folding_fraction, 2)}


@dataclass(frozen=True)
class ModelCandidate:
    """One distortion model :func:`select_model` compared.

    Attributes
    ----------
    fixed_terms : tuple of str
        Coefficients held at zero.
    rms_px : float
        RMS reprojection error of its fit to all views, pixels.
    held_out_px : float
        RMS error on views held out of its fit (k-fold), pixels; inf when not computed
        (it folds where the views were) or when a fold failed.
    folds_where_covered : bool
        It turns back inside the covered region (plus margin): not admissible.
    chosen : bool
    """

    fixed_terms: tuple[str, ...]
    rms_px: float
    held_out_px: float
    folds_where_covered: bool
    chosen: bool = False

    def as_dict(self) -> dict:
        return {'fixed_terms': list(self.fixed_terms), 'rms_px': round(self.rms_px, 5),
                'held_out_px': (None if not np.isfinite(self.held_out_px)
                                else round(self.held_out_px, 5)),
                'folds_where_covered': self.folds_where_covered, 'chosen': self.chosen}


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
    """Residuals (observed - projected) of each view's corners seen, pixels, (K_v, 2)."""
    obj = np.asarray(object_points).reshape(-1, 3)
    out = []
    for img, r, t in zip(image_points, rvecs, tvecs):
        pts = np.asarray(img, float).reshape(-1, 2)
        mask = seen(pts)
        out.append(pts[mask] - _project(camera, obj[mask], r, t)[0])
    return out


def intrinsics_covariance(camera: CameraModel, object_points: np.ndarray,
                          image_points: list[np.ndarray], rvecs, tvecs,
                          fixed: tuple[str, ...] = ()) -> IntrinsicsCovariance | None:
    """Gauss-Newton covariance of the free intrinsics of a fit, the board poses
    eliminated (Schur complement of each view's 6 pose parameters), every corner's error
    taken as independent with the residuals' variance; None if singular.

    The same as OpenCV's ``calibrateCameraExtended`` standard deviations (to 3e-6), with
    the correlations. Independent errors are not what event views have (a view's corners
    err together), but a view's own pose absorbs most of what its corners share: on 50
    simulated pinhole recordings (December 22; presets and lens zoo, 19-79 views each)
    the errors of fx, fy, cx, cy had rms 0.96, 0.97, 0.99, 0.91 of these standard
    deviations (clustered by view, as the rig's are by instant: 1.23, 1.23, 1.15, 1.24,
    too small). On 12 equidistant ones the focal lengths' errors were 2.7-2.9
    of them (a bias of the fisheye fits), the principal point's 0.7.

    Parameters
    ----------
    camera : CameraModel
        The fitted model.
    object_points : (K, 3) ndarray
        Board corners, metres.
    image_points : list of (K, 2) ndarray
        Each view's corners, pixels (NaN: unseen), with its pose in ``rvecs``, ``tvecs``.
    fixed : tuple of str
        Terms held at zero.
    """
    names = tuple(n for n in INTRINSIC_NAMES[camera.model] if n not in fixed)
    columns = [INTRINSIC_NAMES[camera.model].index(n) for n in names]
    # OpenCV's Jacobian columns: fisheye fx fy cx cy k1-k4 rvec tvec alpha; pinhole rvec
    # tvec fx fy cx cy and the distortion terms.
    if camera.model == 'equidistant':
        pose = slice(8, 14)
    else:
        columns = [6 + c for c in columns]
        pose = slice(0, 6)
    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    info = np.zeros((len(names), len(names)))
    squares, count = 0.0, 0
    for img, r, t in zip(image_points, rvecs, tvecs):
        pts = np.asarray(img, np.float64).reshape(-1, 2)
        mask = seen(pts)
        projected, jac = _project(camera, obj[mask], np.asarray(r, np.float64),
                                  np.asarray(t, np.float64))
        jac = np.asarray(jac)
        a, b = jac[:, columns], jac[:, pose]
        info += a.T @ a - a.T @ b @ np.linalg.pinv(b.T @ b) @ b.T @ a
        squares += float(np.sum((pts[mask] - projected) ** 2))
        count += 2 * int(mask.sum()) - 6
    sigma2 = squares / max(count - len(names), 1)
    try:
        cov = np.linalg.inv(info) * sigma2
    except np.linalg.LinAlgError:
        return None
    return IntrinsicsCovariance(names, 0.5 * (cov + cov.T))


# Draws of the intrinsics behind expected_ray_error (its Monte-Carlo spread is about a
# tenth of its value at 32), and its grid of pixels (every 12th: 2100 at 640x480).
EXPECTED_ERROR_DRAWS = 32
EXPECTED_ERROR_STEP_PX = 12.0
# A fisheye fit's variances are taken as twice the Gauss-Newton ones (see _fisheye_std).
_FISHEYE_VARIANCE_FACTOR = 2.0


@dataclass(frozen=True)
class ExpectedRayError:
    """The ray error a calibration's own uncertainty implies (:func:`expected_ray_error`).

    Attributes
    ----------
    covered_px : float
        Mean ray error where the views covered the image, pixels at the focal length.
    valid_px : float
        The same over every pixel where the model is valid (covered and extrapolated).
    """

    covered_px: float
    valid_px: float

    def describe(self) -> str:
        return (f'expected ray error {self.covered_px:.3f} px where the views were, '
                f'{self.valid_px:.3f} px over the valid image (from the intrinsics\' '
                'uncertainty)')

    def as_dict(self) -> dict[str, float]:
        return {'covered_px': round(self.covered_px, 4), 'valid_px': round(self.valid_px, 4)}


def expected_ray_error(camera: CameraModel, covariance: IntrinsicsCovariance | None,
                       support: ImageSupport, *, draws: int = EXPECTED_ERROR_DRAWS,
                       seed: int = 0) -> ExpectedRayError | None:
    """How far the true camera's rays may be from ``camera``'s, by its own covariance.

    The mean, over ``draws`` draws of the free intrinsics from ``covariance`` (a normal
    distribution; a fisheye's variances doubled as its standard deviations are), of the
    draw's mean ray error against ``camera`` (:func:`~.camera.ray_error`'s measure,
    without its reweighting: :func:`~.camera.aligned_ray_angles`), on a
    grid of pixels every ``EXPECTED_ERROR_STEP_PX`` where ``support`` says the views
    covered the image, and where the model is valid. Reproducible (``seed``).

    It is what the views' scatter says of the intrinsics' accuracy, in the unit of a
    ray error against the truth; a bias every view's corners share is not in it. None
    without a covariance.
    """
    if covariance is None or not covariance.names:
        return None
    matrix = covariance.matrix * (_FISHEYE_VARIANCE_FACTOR if camera.model == 'equidistant'
                                  else 1.0)
    # A factor of the covariance that tolerates a (numerically) singular one.
    eigenvalues, vectors = np.linalg.eigh(0.5 * (matrix + matrix.T))
    factor = vectors * np.sqrt(np.clip(eigenvalues, 0.0, None))
    sub = max(1, int(round(EXPECTED_ERROR_STEP_PX / support.step_px)))
    grid = support.map[::sub, ::sub]
    rows, cols = np.nonzero(grid != ImageSupport.FOLDING)
    u, v = cols * sub * support.step_px, rows * sub * support.step_px
    covered = grid[rows, cols] == ImageSupport.COVERED
    if not covered.any():
        return None
    with np.errstate(all='ignore'):
        reference = camera.pixel_rays(u, v).reshape(-1, 3)
    values = np.array([camera.intrinsic(n) for n in covariance.names])
    rng = np.random.default_rng(seed)
    errors = []
    for z in rng.standard_normal((draws, len(values))):
        draw = camera
        for name, value in zip(covariance.names, values + factor @ z):
            draw = draw.with_intrinsic(name, value)
        with np.errstate(all='ignore'):
            rays = draw.pixel_rays(u, v).reshape(-1, 3)
        finite = np.all(np.isfinite(rays), axis=1) & np.all(np.isfinite(reference), axis=1)
        if np.count_nonzero(finite & covered) < 3:
            continue
        f_px = 0.5 * (draw.fx + draw.fy)
        errors.append([f_px * aligned_ray_angles(rays[m], reference[m]).mean()
                       for m in (finite & covered, finite)])
    if not errors:
        return None
    covered_px, valid_px = np.mean(errors, axis=0)
    return ExpectedRayError(float(covered_px), float(valid_px))


def _fisheye_std(camera: CameraModel, object_points: np.ndarray, views: list[np.ndarray],
                 rvecs, tvecs, fixed: tuple[str, ...] = ()) -> dict[str, float]:
    """Standard deviations of a fisheye fit's free intrinsics: :func:`intrinsics_covariance`'s
    times sqrt(2) (``_FISHEYE_VARIANCE_FACTOR``; OpenCV's fisheye calibration gives none).

    The factor is kept on the evidence, not on principle. It came from a residual variance
    that counted every corner twice; with the correct deviations (December 25) the model
    choice was the same on 29 of 30 equidistant recordings (the zoo's three equidistant
    lenses, the fisheye preset, the fisheye in a quarter of the image; `ideal` and
    `indoor`, 3 seeds) and worse on the other (the preset, `ideal`, seed 3: k3 kept, 0.192
    -> 0.246 px over the image); frames of the same motions chose otherwise on 6 of 30, 2
    better, 3 worse. The fisheye fits' focal lengths also err by 2.7-2.9 of the correct
    deviations (a bias), so the larger ones are nearer what a user should read.
    """
    cov = intrinsics_covariance(camera, object_points, views, rvecs, tvecs, fixed)
    scale = np.sqrt(_FISHEYE_VARIANCE_FACTOR)
    return {} if cov is None else {n: float(scale * v) for n, v in cov.std().items()}


def _calibrate_once(object_points: np.ndarray, image_points: list[np.ndarray],
                    image_size: tuple[int, int], model: str, fixed: tuple[str, ...],
                    initial: CameraModel | None, *, with_std: bool = True):
    """One OpenCV fit: (camera, RMS, per-view RMS, standard deviations of the
    intrinsics by name, rvecs, tvecs, residuals). ``with_std`` False leaves the standard
    deviations out (an empty dict): OpenCV's covariance of every parameter, poses
    included, costs more than the fit itself, and a held-out fold needs only the model."""
    width, height = image_size
    views = image_points
    board = object_points.astype(np.float32).reshape(-1, 3)
    masks = [seen(i) for i in image_points]
    obj = [board[m] for m in masks]
    image_points = [np.asarray(i).reshape(-1, 2)[m] for i, m in zip(image_points, masks)]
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
        std = _fisheye_std(camera, object_points, views, rvecs, tvecs, fixed) if with_std else {}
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
        n_dist = DISTORTION_MODELS[model]
        std = {}
        if with_std:
            out = cv2.calibrateCameraExtended(obj, imgs, (width, height), K0, D0,
                                              flags=flags, criteria=criteria)
            rms, K, D, rvecs, tvecs, std_int = out[:6]
            std_int = np.asarray(std_int).ravel()
            names = _PINHOLE_STD_NAMES[:4 + n_dist]
            std = {n: float(std_int[k]) for k, n in enumerate(names)
                   if k < std_int.size and n not in fixed}
        else:   # the same optimisation, without the covariance
            rms, K, D, rvecs, tvecs = cv2.calibrateCamera(obj, imgs, (width, height), K0, D0,
                                                          flags=flags, criteria=criteria)
        camera = CameraModel(width, height, K, np.asarray(D).ravel()[:n_dist], model)
    residuals = [np.asarray(i, float) - _project(camera, o, r, t)[0]
                 for i, o, r, t in zip(image_points, obj, rvecs, tvecs)]
    per_view = np.array([np.sqrt(np.mean(np.sum(r * r, axis=1))) for r in residuals])
    total = float(np.sqrt(np.mean(np.concatenate([np.sum(r * r, axis=1) for r in residuals]))))
    return camera, total, per_view, std, list(rvecs), list(tvecs), residuals


def _held_out_squares(object_points: np.ndarray, image_points: list[np.ndarray],
                      image_size: tuple[int, int], model: str,
                      candidates: list[tuple[tuple[str, ...], CameraModel | None]],
                      folds: int, map_fits: Callable = map) -> list[np.ndarray]:
    """Mean squared residual of each view held out of the calibration (k-fold), px^2, for
    each candidate (its fixed terms and starting model): (V,) float64 ndarrays, inf for
    every view of a candidate one of whose folds fails.

    Each fold is calibrated without its views; each held-out view's pose is then found
    from its corners with the fold's model, and its residuals measured. Unlike the RMS
    of a fit, this grows when more terms only fit the noise of the views. The folds are
    independent fits, run through ``map_fits`` (a process pool's ``map``: the same
    results on more cores).
    """
    n = len(image_points)
    folds = max(2, min(folds, n))
    tasks = [(object_points, image_points, image_size, model, fixed, initial, folds, k)
             for fixed, initial in candidates for k in range(folds)]
    parts = list(map_fits(_fold_squares, tasks))
    out = []
    for c in range(len(candidates)):
        squares = np.full(n, np.inf)
        mine = parts[c * folds:(c + 1) * folds]
        if all(part is not None for part in mine):
            for test, values in mine:
                squares[test] = values
        out.append(squares)
    return out


def _fold_squares(task) -> tuple[list[int], np.ndarray] | None:
    """One fold of :func:`_held_out_squares`: (indices of the held-out views, their mean
    squared residuals, px^2), or None when the fold fails."""
    object_points, image_points, image_size, model, fixed, initial, folds, k = task
    n = len(image_points)
    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    test = list(range(k, n, folds))
    train = [image_points[j] for j in range(n) if j % folds != k]
    try:
        camera = _calibrate_once(object_points, train, image_size, model, fixed, initial,
                                 with_std=False)[0]
    except cv2.error:
        return None
    squares = np.empty(len(test))
    for m, j in enumerate(test):
        pts = np.asarray(image_points[j], np.float64).reshape(-1, 2)
        mask = seen(pts)
        pts, view_obj = pts[mask], obj[mask]
        with np.errstate(all='ignore'):
            xn, yn = camera.undistort_normalized(pts[:, 0], pts[:, 1])
        if not (np.all(np.isfinite(xn)) and np.all(np.isfinite(yn))):
            return None
        ok, rvec, tvec = cv2.solvePnP(view_obj, np.stack([xn, yn], 1), np.eye(3), None)
        if not ok:
            return None
        residual = pts - _project(camera, view_obj, rvec, tvec)[0]
        squares[m] = float(np.mean(np.sum(residual * residual, axis=1)))
    return test, squares


def held_out_rms(object_points: np.ndarray, image_points: list[np.ndarray],
                 image_size: tuple[int, int], model: str, fixed: tuple[str, ...] = (),
                 folds: int = 5) -> float:
    """RMS reprojection error of views held out of the calibration (k-fold), pixels
    (inf when a fold fails)."""
    squares = _held_out_squares(object_points, image_points, image_size, model,
                                [(fixed, None)], folds)[0]
    return float(np.sqrt(np.mean(squares)))


def _board_outline(corners: np.ndarray, cols: int, rows: int, squares: int) -> np.ndarray:
    """Outline of a view's board, (M, 2) pixels: through its border corners
    (``squares`` 0), or around its checkered area (1: each border corner moved out by one
    square, extrapolated from its inner neighbour, which follows the lens's curvature
    better than a straight quad)."""
    g = seen_block(corners, cols, rows)
    rows, cols = g.shape[:2]
    if rows < 2 or cols < 2:
        return g.reshape(-1, 2)
    if squares == 0:
        return np.concatenate([g[0, :], g[1:, -1], g[-1, -2::-1], g[-2:0:-1, 0]])
    ext = np.empty((rows + 2, cols + 2, 2))
    ext[1:-1, 1:-1] = g
    ext[0, 1:-1] = 2 * g[0] - g[1]
    ext[-1, 1:-1] = 2 * g[-1] - g[-2]
    ext[:, 0] = 2 * ext[:, 1] - ext[:, 2]
    ext[:, -1] = 2 * ext[:, -2] - ext[:, -3]
    return np.concatenate([ext[0, :], ext[1:, -1], ext[-1, -2::-1], ext[-2:0:-1, 0]])


def covered_region(image_points: list[np.ndarray], cols: int, rows: int,
                   image_size: tuple[int, int], *, margin_px: float = 0.0,
                   squares: int = 0) -> np.ndarray:
    """Pixels the views' boards covered: the union of the areas their corners span
    (``squares`` 0), or of their checkered areas (1: one square beyond the outer
    corners, all the board's squares reached).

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
    squares : {0, 1}
        Through the outer corners, or around the outer squares.

    Returns
    -------
    (height, width) bool ndarray
    """
    width, height = int(image_size[0]), int(image_size[1])
    mask = np.zeros((height, width), np.uint8)
    shift = 4   # sub-pixel polygon vertices (fillPoly's fixed point)
    for pts in image_points:
        outline = _board_outline(pts, cols, rows, squares)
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


def _corner_spacing_px(image_points: list[np.ndarray], cols: int, rows: int) -> float:
    """Median distance between neighbouring corners over all views, pixels."""
    steps = []
    for pts in image_points:
        g = seen_block(pts, cols, rows)
        if g.shape[1] > 1:
            steps.append(np.hypot(*np.diff(g, axis=1).reshape(-1, 2).T))
        if g.shape[0] > 1:
            steps.append(np.hypot(*np.diff(g, axis=0).reshape(-1, 2).T))
    return float(np.median(np.concatenate(steps))) if steps else 0.0


def _near_corners(image_points, cols, rows, image_size) -> np.ndarray:
    """Where the views' corners were, plus half a corner spacing, on the support grid:
    the region a model must not fold in."""
    step = int(SUPPORT_STEP_PX)
    margin = 0.5 * _corner_spacing_px(image_points, cols, rows)
    return covered_region(image_points, cols, rows, image_size,
                          margin_px=margin)[::step, ::step]


def image_support(camera: CameraModel, image_points: list[np.ndarray], cols: int,
                  rows: int) -> ImageSupport:
    """Where ``camera`` stands on the views ``image_points`` (see :class:`ImageSupport`):
    covered (within a view's corners, or half a corner spacing from them), extrapolated
    (valid, never reached), folding (the model turns back or does not invert)."""
    near = _near_corners(image_points, cols, rows, camera.size)
    valid = camera.valid_mask(SUPPORT_STEP_PX)
    grid = np.full(valid.shape, ImageSupport.EXTRAPOLATED, np.uint8)
    grid[near] = ImageSupport.COVERED
    grid[~valid] = ImageSupport.FOLDING
    total = grid.size
    return ImageSupport(grid, SUPPORT_STEP_PX,
                        float(np.count_nonzero(grid == ImageSupport.COVERED)) / total,
                        float(np.count_nonzero(grid == ImageSupport.EXTRAPOLATED)) / total,
                        float(np.count_nonzero(grid == ImageSupport.FOLDING)) / total)


# Below this, the views leave the focal length and principal point free (see
# orientation_diversity): one pose repeated, or boards all parallel to the image, measure
# 0.000-0.002 with 0.1 px of noise; three views tilted 15 degrees apart measure 0.012.
MIN_ORIENTATION_DIVERSITY = 0.003
# Fewest corners of a view (a partial one) a board pose is found from.
MIN_VIEW_CORNERS = 4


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
        mask = seen(uv)
        H, _ = cv2.findHomography(plane[mask], uv[mask], 0)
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
    model: str,
    fix_k3: bool,
    outlier_mads: float,
    min_views: int = 4,
    max_dropped_fraction: float = 0.25,
    initial: CameraModel | None = None,
    selection: str = 'held_out',
    map_fits: Callable = map,
) -> CalibrationResult:
    """Calibrate intrinsics from views of a planar board.

    Parameters
    ----------
    image_points : list of (K, 2) ndarray
        Corners of each view, pixels, in the order of ``object_points``; a partial view's
        corners that were not seen are NaN (at least :data:`MIN_VIEW_CORNERS` seen).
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
    selection : {'held_out', 'valid'}
        How many distortion terms to keep (:func:`select_model`): by held-out error, or
        (cheaper, for the passes before the last refinement) the most terms that do not
        fold where the views were; 'valid' leaves ``std`` empty (nothing chooses by it).
    map_fits : callable
        ``map`` of :func:`select_model`'s independent fits (a process pool's, to use
        more cores; the results are the same).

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
    cols, rows = _board_shape(object_points)
    for k, pts in enumerate(image_points):
        if np.asarray(pts).reshape(-1, 2).shape[0] != n_points:
            raise CalibrationError(f'view {k} has {np.asarray(pts).size // 2} corners, '
                                   f'the board {n_points}')
        mask = seen(pts)
        # Unseen corners (NaN) only around one block of the board, as a partial view has
        # them: anything else is a broken view.
        if (np.any(np.isinf(pts)) or np.any(np.isfinite(np.asarray(pts).reshape(-1, 2)[~mask]))
                or not np.all(np.isfinite(seen_block(pts, cols, rows)))):
            raise CalibrationError(f'view {k} has non-finite corners (other than a partial '
                                   'view\'s unseen ones around its block of the board)')
        if np.count_nonzero(mask) < MIN_VIEW_CORNERS:
            raise CalibrationError(f'view {k} has {np.count_nonzero(mask)} corners seen; at '
                                   f'least {MIN_VIEW_CORNERS} are needed')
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
    with_std = selection != 'valid'
    while True:
        try:
            camera, rms, per_view, std, rvecs, tvecs, residuals = _calibrate_once(
                object_points, [image_points[k] for k in used], (width, height), model, fixed,
                initial, with_std=with_std)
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
    views = [image_points[k] for k in used]
    chosen, candidates = select_model(object_points, views, (width, height), model, fixed,
                                      (camera, rms, per_view, std, rvecs, tvecs, residuals),
                                      selection=selection, map_fits=map_fits)
    fit, fixed = chosen
    camera, rms, per_view, std, rvecs, tvecs, residuals = fit
    covariance = (intrinsics_covariance(camera, object_points, views, rvecs, tvecs, fixed)
                  if with_std else None)
    support = image_support(camera, views, cols, rows)
    return CalibrationResult(camera=camera, rms_px=rms, per_view_rms_px=per_view, std=std,
                             views_used=used, views_dropped=dropped, rvecs=rvecs, tvecs=tvecs,
                             residuals=residuals, valid_fraction=camera.valid_fraction(),
                             fixed_terms=fixed, support=support, candidates=candidates,
                             covariance=covariance,
                             expected_error=expected_ray_error(camera, covariance, support))


def _board_shape(object_points: np.ndarray) -> tuple[int, int]:
    """(cols, rows) of row-major board corners (K, 3): the x of row 0 repeat every row."""
    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    next_row = np.flatnonzero(np.abs(obj[:, 1] - obj[0, 1]) > 1e-12)
    cols = int(next_row[0]) if next_row.size else obj.shape[0]
    return cols, obj.shape[0] // max(cols, 1)


def _n_free(model: str, fixed: tuple[str, ...]) -> int:
    return DISTORTION_MODELS[model] - len(fixed)


def select_model(object_points: np.ndarray, image_points: list[np.ndarray],
                 image_size: tuple[int, int], model: str, fixed: tuple[str, ...], fit,
                 *, selection: str = 'held_out', folds: int = 5, map_fits: Callable = map):
    """Choose how many distortion terms the views support (see the module's notes).

    Parameters
    ----------
    object_points : (K, 3) ndarray
        Row-major board corners, metres.
    image_points : list of (K, 2) ndarray
        The views, pixels.
    image_size : (int, int)
        (width, height).
    model : str
        Distortion model.
    fixed : tuple of str
        Terms held at zero whatever the data (``fix_k3``).
    fit : tuple
        The fit with only ``fixed`` held (as :func:`_calibrate_once` returns it).
    selection : {'held_out', 'valid'}
        'held_out': among the candidates that do not fold on the covered region plus half
        a corner spacing, the one whose terms the data support (:func:`_supported_terms`:
        significant values, or a held-out error that holding them at zero makes worse).
        'valid': the one with the most terms that does not fold there (no held-out fits
        and no covariance: for the passes before the last refinement); the simpler ones
        are fitted only when the full model folds there.
    folds : int
        Folds of the held-out error.
    map_fits : callable
        ``map`` of the independent fits (the reduced models, the held-out folds): a
        process pool's gives the same results on more cores.

    Returns
    -------
    ((fit, fixed terms), tuple of ModelCandidate)
    """
    cols, rows = _board_shape(object_points)
    near = _near_corners(image_points, cols, rows, image_size)
    options = [(fit, fixed)]

    def folds_on_covered(option) -> float:
        invalid = ~option[0][0].valid_mask(SUPPORT_STEP_PX)
        return float(np.count_nonzero(invalid & near)) / max(np.count_nonzero(near), 1)

    if selection == 'valid' and folds_on_covered(options[0]) <= _MAX_FOLD_IN_COVERED:
        # Nothing to compare: 'valid' keeps the most terms that do not fold there.
        return options[0], (ModelCandidate(fixed, float(fit[1]), float('inf'), False, True),)
    reductions = []
    for extra in _REDUCTIONS[model]:
        terms = tuple(sorted(set(fixed) | set(extra)))
        if terms != fixed and terms not in reductions:
            reductions.append(terms)
    # 'valid' chooses without the terms' significance: no covariance for it to read.
    fits = map_fits(_reduced_fit, [(object_points, image_points, image_size, model, terms,
                                    selection != 'valid') for terms in reductions])
    for terms, reduced in zip(reductions, fits):
        if (reduced is not None and np.all(np.isfinite(reduced[0].K))
                and np.all(np.isfinite(reduced[0].D))):
            options.append((reduced, terms))

    folding = [folds_on_covered(o) for o in options]
    admissible = [k for k, f in enumerate(folding) if f <= _MAX_FOLD_IN_COVERED]
    held = [np.full(len(image_points), np.inf) for _ in options]
    if not admissible:
        # Nothing is valid where the views were: the least folding (a warning case).
        best = int(np.argmin(folding))
    elif selection == 'valid' or len(admissible) == 1:
        best = admissible[0]
    else:
        squares = _held_out_squares(object_points, image_points, image_size, model,
                                    [(options[k][1], options[k][0][0]) for k in admissible],
                                    folds, map_fits)
        for k, values in zip(admissible, squares):
            held[k] = values
        best = _supported_terms(options, held, admissible, model,
                                [1.0 - o[0][0].valid_fraction(SUPPORT_STEP_PX)
                                 for o in options])
    candidates = tuple(
        ModelCandidate(o[1], float(o[0][1]), float(np.sqrt(np.mean(held[k]))),
                       bool(folding[k] > _MAX_FOLD_IN_COVERED), k == best)
        for k, o in enumerate(options))
    return options[best], candidates


def _reduced_fit(task):
    """A reduced model's fit (:func:`_calibrate_once`, no start), or None if OpenCV fails."""
    object_points, image_points, image_size, model, terms, with_std = task
    try:
        return _calibrate_once(object_points, image_points, image_size, model, terms, None,
                               with_std=with_std)
    except cv2.error:
        return None


def _paired_excess(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of a - b (per-view held-out squared errors) and its standard error."""
    diff = a - b
    se = float(np.std(diff, ddof=1) / np.sqrt(diff.size)) if diff.size > 1 else 0.0
    return float(np.mean(diff)), se


def _supported_terms(options: list, held: list[np.ndarray], admissible: list[int],
                     model: str, folding: list[float]) -> int:
    """Index of the candidate to keep among ``admissible`` ones.

    From the most terms down, the candidate kept so far gives way to a simpler one (which
    holds more terms at zero) only where the data do not support the terms it drops:
    their fitted values are within two standard deviations of zero, and the simpler
    model's error on held-out views is not worse by more than one standard error of the
    per-view differences (the views are the same for every candidate, so the comparison
    is paired). Every simpler candidate is compared, not only until the first that does
    not pass: the held-out error need not grow as terms are held (k3 and k4 of a fisheye
    trade against each other on few views), and stopping at the first let a fisheye in a
    quarter of the image (13 views) keep all four terms, 0.235 px where the board went
    and 1.13 px over the image, against 0.174 and 0.38 px with k3 and k4 held, which
    predicts the views held out better. A term can matter for the intrinsics while it hardly
    changes the held-out error (a k3 of -0.04 costs 0.00006 px there and 0.2 % of focal
    length when it is held at zero), so both must agree. Then a model that folds on over
    1 % more of the image than a less folding candidate as good on held-out views is
    certainly wrong there, where the other may be right, and gives way to it.
    """
    finite = [k for k in admissible if np.all(np.isfinite(held[k]))]
    if not finite:
        return admissible[0]
    order = sorted(finite, key=lambda k: -_n_free(model, options[k][1]))
    chosen = order[0]
    for simpler in order[1:]:
        fit, fixed = options[chosen]
        dropped = set(options[simpler][1]) - set(fixed)
        std = fit[3]
        significant = any(name not in std or abs(fit[0].intrinsic(name)) > 2 * std[name]
                          for name in dropped)
        excess, se = _paired_excess(held[simpler], held[chosen])
        if not (significant or excess > se):
            chosen = simpler
    least = min(folding[k] for k in finite)
    if folding[chosen] > least + _FOLD_TOLERANCE:
        as_good = [k for k in finite if folding[k] <= least + _FOLD_TOLERANCE and
                   _paired_excess(held[k], held[chosen])[0] <= _paired_excess(
                       held[k], held[chosen])[1]]
        if as_good:
            chosen = max(as_good, key=lambda k: _n_free(model, options[k][1]))
    return chosen
