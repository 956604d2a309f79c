"""Boards with markers from events, ChArUco boards and AprilGrids: the markers read on
an intensity image integrated from the IWE, the corners refined on the IWE itself
(issue #22).

At the true motion, the signed IWE of a window is the board's log-intensity gradient
along the motion, ``iwe(x) ~ -(T / C) grad L(x) . v`` (T the window's span, C the
contrast threshold). Integrating it along the motion direction gives the board's
intensity image up to a constant per line; a small coupling across lines and a weak
pull to zero (one least-squares problem, solved by FFT) remove those constants and the
drift of noise. OpenCV's ChArUco detector reads the markers on that image (once more,
with a shorter reach of the integral, where it reads none: :data:`_DECAYS_PX`); its corners
are then refined on the smoothed IWE by the checkerboard detector's own point-symmetry
refinement and grown to the neighbours OpenCV did not interpolate, and the view keeps
the largest complete block of corners at the IDs the markers give (so partial views
place themselves on the board), checked against the markers read.

The board follows OpenCV's ChArUco layout (``cv2.aruco.CharucoBoard`` since OpenCV
4.6: a black square at the top left, markers in the white squares numbered row by
row). Its inner corners (cols x rows) are this package's board corners, numbered the
same way: ChArUco corner ``id`` is corner ``(id % cols, id // cols)``.

An AprilGrid follows Kalibr's target (:class:`AprilGridSpec`): 36h11 tags with a black
border two bits wide, a black square at every tag corner; its corners are the tags'
corners, numbered and placed as Kalibr's (so its target YAML describes it). They are
X-junctions too, refined like a ChArUco board's (a disk inside the tag's border and the
corner square), grown to the tags not read, and checked at their board coordinates (an
irregular lattice: gaps between tags are narrower than tags).
"""

from __future__ import annotations

from dataclasses import dataclass
import functools

import cv2
import numpy as np

from .corners import (BoardDetection, CornerParams, DetectionResult, _grid_directions,
                      _largest_block, curved_grid_residual, fit_curved_grid, grid_lattice,
                      refine_corners, seen, spacing_stats)
from .quality import Verdict

__all__ = ['CharucoSpec', 'aruco_dictionary', 'charuco_board', 'marker_cells', 'marker_squares',
           'intensity_from_iwe', 'read_charuco', 'MarkerReading', 'detect_charuco',
           'charuco_radius_fraction', 'read_block', 'block_corners', 'black_squares',
           'AprilGridSpec',
           'aprilgrid_lattice', 'aprilgrid_points', 'aprilgrid_radius_fraction', 'tag_images',
           'read_tags', 'place_tags', 'tag_fit_px', 'read_aprilgrid', 'detect_aprilgrid',
           'detect_marker_board', 'marker_radius_fraction']


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """An OpenCV predefined ArUco dictionary by name: camera_calibration's form
    (``4x4_50``, ``5x5_100``, ``apriltag_36h11``) or OpenCV's (``DICT_4X4_50``)."""
    key = name.strip().upper()
    if not key.startswith('DICT_'):
        key = 'DICT_' + key
    value = getattr(cv2.aruco, key, None)
    if not isinstance(value, int):
        known = sorted({k[5:].lower() for k in dir(cv2.aruco) if k.startswith('DICT_')})
        raise ValueError(f'unknown ArUco dictionary {name!r}; choose one of {known}')
    return cv2.aruco.getPredefinedDictionary(value)


@dataclass(frozen=True)
class CharucoSpec:
    """A ChArUco board in this package's terms.

    Attributes
    ----------
    cols, rows : int
        Inner (chessboard) corners per row and per column: the board has
        (cols + 1) x (rows + 1) squares (camera_calibration's ``--size`` for ChArUco).
    square_size_m, marker_size_m : float
        Side of a square and of a marker, metres.
    dictionary : str
        ArUco dictionary name (:func:`aruco_dictionary`).
    legacy : bool
        OpenCV's layout before 4.6 (calib.io's boards): with an even number of rows of
        squares, the top-left square is white (``CharucoBoard.setLegacyPattern``).
    """

    cols: int
    rows: int
    square_size_m: float
    marker_size_m: float
    dictionary: str = '4x4_50'
    legacy: bool = False

    def __post_init__(self):
        if not 0 < self.marker_size_m < self.square_size_m:
            raise ValueError(f'a ChArUco marker ({self.marker_size_m} m) must be smaller '
                             f'than its square ({self.square_size_m} m)')
        n_markers = ((self.cols + 1) * (self.rows + 1)) // 2
        size = aruco_dictionary(self.dictionary).bytesList.shape[0]
        if n_markers > size:
            raise ValueError(f'a {self.cols + 1}x{self.rows + 1}-square ChArUco board needs '
                             f'{n_markers} markers; dictionary {self.dictionary} has {size}')


@functools.lru_cache(maxsize=8)
def charuco_board(spec: CharucoSpec) -> cv2.aruco.CharucoBoard:
    """OpenCV's board for ``spec`` (its objects in metres, origin at the outer top-left
    corner of the squares)."""
    board = cv2.aruco.CharucoBoard((spec.cols + 1, spec.rows + 1), spec.square_size_m,
                                   spec.marker_size_m, aruco_dictionary(spec.dictionary))
    board.setLegacyPattern(spec.legacy)
    return board


def marker_cells(spec: CharucoSpec) -> np.ndarray:
    """Which cells of each square's marker are black, for rendering the board.

    Returns
    -------
    (rows + 1, cols + 1, n, n) bool ndarray
        Per square (row, column), the n x n cells (the marker's bits and its one-cell
        black border) of its marker, top row first; all False in squares without one.
    """
    dictionary = charuco_board(spec).getDictionary()
    n = dictionary.markerSize + 2
    cells = np.zeros((spec.rows + 1, spec.cols + 1, n, n), bool)
    for marker_id, (col, row) in marker_squares(spec).items():
        image = cv2.aruco.generateImageMarker(dictionary, marker_id, n)
        cells[row, col] = image < 128
    return cells


def black_squares(spec: CharucoSpec) -> np.ndarray:
    """Which squares are black (those without a marker), (rows + 1, cols + 1) bool, top
    row first."""
    black = np.ones((spec.rows + 1, spec.cols + 1), bool)
    for col, row in marker_squares(spec).values():
        black[row, col] = False
    return black


@functools.lru_cache(maxsize=8)
def marker_squares(spec: CharucoSpec) -> dict[int, tuple[int, int]]:
    """The square (column, row, from the outer top-left one) of every marker, by ID."""
    board = charuco_board(spec)
    squares = np.floor(np.asarray(board.getObjPoints())[:, 0, :2] / spec.square_size_m)
    return {int(i): (int(c), int(r)) for i, (c, r) in zip(board.getIds().ravel(), squares)}


def intensity_from_iwe(iwe: np.ndarray, velocity_px_s: np.ndarray, *,
                       cross_weight: float = 0.01, decay_px: float = 10.0) -> np.ndarray:
    """The intensity image whose gradient along the motion a signed IWE is.

    Minimises ``|d_v L + iwe|^2 + cross_weight |d_perp L|^2 + |L / decay_px|^2`` over the
    image (d_v, d_perp: derivatives along and across the unit motion direction), in
    closed form by FFT. The minus sign makes a brightness increase (positive events)
    ahead of the motion a bright region behind its edge.

    Parameters
    ----------
    iwe : (H, W) ndarray
        Signed IWE at the window's velocity.
    velocity_px_s : (2,) ndarray
        The window's image velocity (only its direction is used).
    cross_weight : float
        Smoothness across the motion, relative: removes each line's own constant.
    decay_px : float
        Scale beyond which the integral is pulled to zero (drift of noise), pixels.

    Returns
    -------
    (H, W) float32 ndarray
        The intensity up to scale and offset (bright where the board is white).
    """
    h, w = iwe.shape
    speed = float(np.hypot(*velocity_px_s))
    if speed <= 0:
        raise ValueError('the motion direction of a zero velocity is undefined')
    ux, uy = float(velocity_px_s[0]) / speed, float(velocity_px_s[1]) / speed
    # Padded so the FFT's wrap-around does not join opposite edges: beyond a few
    # decay lengths the integral has forgotten them.
    pad = int(np.ceil(4 * decay_px))
    ph, pw = cv2.getOptimalDFTSize(h + pad), cv2.getOptimalDFTSize(w + pad)
    padded = np.zeros((ph, pw), np.float64)
    padded[:h, :w] = iwe
    ky = 2 * np.pi * np.fft.fftfreq(ph)[:, None]
    kx = 2 * np.pi * np.fft.rfftfreq(pw)[None, :]
    along = kx * ux + ky * uy
    across = -kx * uy + ky * ux
    spectrum = np.fft.rfft2(padded)
    denominator = along ** 2 + cross_weight * across ** 2 + decay_px ** -2
    # d_v has the symbol i * along: the normal equations give L = conj(i along) (-g) / den.
    image = np.fft.irfft2(1j * along * spectrum / denominator, s=(ph, pw))
    return image[:h, :w].astype(np.float32)


@dataclass(frozen=True)
class MarkerReading:
    """What the ChArUco detector read on one image.

    Attributes
    ----------
    corners : (rows * cols, 2) float64 ndarray
        Corner positions at their IDs, pixels (NaN where not found).
    marker_ids : (M,) int ndarray
        IDs of the markers read.
    marker_corners : (M, 4, 2) float64 ndarray
        Their four corners, pixels.
    """

    corners: np.ndarray
    marker_ids: np.ndarray
    marker_corners: np.ndarray


def _detector_parameters() -> cv2.aruco.DetectorParameters:
    """OpenCV's marker detector set for small markers on an image integrated from
    events (a DAVIS346 sees a 3 cm marker 10-25 pixels wide, read at twice that,
    :data:`_READ_SCALE`): the smallest adaptive threshold windows, markers from 2 % of
    the image's larger side, 8 samples a cell."""
    params = cv2.aruco.DetectorParameters()
    params.adaptiveThreshWinSizeMin = 3
    params.adaptiveThreshWinSizeStep = 4
    params.minMarkerPerimeterRate = 0.02
    params.perspectiveRemovePixelPerCell = 8
    return params


# Markers are read on the image enlarged this much (cubic): a cell of 2-4 pixels is
# then thresholded and sampled reliably (simulated DAVIS346 windows with markers read:
# ideal sensor 36 -> 43 of 49, indoor 17 -> 32 of 53; x3 adds no more).
_READ_SCALE = 2


def _as_image8(intensity: np.ndarray) -> np.ndarray:
    """An 8-bit image of ``intensity``, robustly stretched (1st to 99th percentile)."""
    lo, hi = np.percentile(intensity, [1.0, 99.0])
    if hi <= lo:
        return np.zeros(intensity.shape, np.uint8)
    return np.clip((intensity - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)


def read_charuco(image: np.ndarray, spec: CharucoSpec, *,
                 scale: int = _READ_SCALE) -> MarkerReading:
    """The markers and the ChArUco corners OpenCV finds on an intensity image.

    Parameters
    ----------
    image : (H, W) ndarray
        Intensity (any scale: stretched to 8 bits here).
    spec : CharucoSpec
    scale : int
        Read on the image enlarged this much (positions are given in ``image``'s
        pixels whatever it is).

    Returns
    -------
    MarkerReading
    """
    gray = image if image.dtype == np.uint8 else _as_image8(image)
    if scale != 1:
        gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    detector = cv2.aruco.CharucoDetector(charuco_board(spec), cv2.aruco.CharucoParameters(),
                                         _detector_parameters())
    corners, ids, marker_corners, marker_ids = detector.detectBoard(gray)

    def unscaled(points):   # pixel centres: (x + 0.5) / scale - 0.5
        return (np.asarray(points, np.float64) + 0.5) / scale - 0.5
    out = np.full((spec.rows * spec.cols, 2), np.nan)
    if ids is not None and len(ids):
        out[ids.ravel()] = unscaled(corners.reshape(-1, 2))
    if marker_ids is None or not len(marker_ids):
        return MarkerReading(out, np.empty(0, int), np.empty((0, 4, 2)))
    return MarkerReading(out, marker_ids.ravel().astype(int),
                         unscaled(np.asarray(marker_corners).reshape(-1, 4, 2)))


def read_block(corners: np.ndarray, cols: int, rows: int
               ) -> tuple[int, int, int, int] | None:
    """The largest complete block of the corners read (at their IDs, NaN where not),
    as (first column, first row, columns, rows), or None when there is none of
    :data:`~ibec3_ros.core.corners.PARTIAL_MIN_SIDE` corners a side and a quarter of
    the board (:func:`~ibec3_ros.core.corners._largest_block`'s rule)."""
    found = seen(corners)
    if not found.any():
        return None
    j, i = np.divmod(np.flatnonzero(found), cols)
    return _largest_block({(int(a), int(b)): 1.0 for a, b in zip(i, j)}, cols, rows)


def block_corners(corners: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """The corners read with only their :func:`read_block` kept (NaN elsewhere),
    (rows * cols, 2), or None without a block."""
    block = read_block(corners, cols, rows)
    if block is None:
        return None
    i0, j0, n_cols, n_rows = block
    out = np.full((rows, cols, 2), np.nan)
    out[j0:j0 + n_rows, i0:i0 + n_cols] = np.asarray(corners).reshape(rows, cols, 2)[
        j0:j0 + n_rows, i0:i0 + n_cols]
    return out.reshape(-1, 2)


def _grid_spacing(grid: np.ndarray) -> float:
    """Median distance between neighbouring corners of a (rows, cols, 2) grid with NaN
    where unseen, pixels (NaN without two neighbours seen)."""
    steps = np.concatenate([np.hypot(*(grid[:, 1:] - grid[:, :-1]).reshape(-1, 2).T),
                            np.hypot(*(grid[1:] - grid[:-1]).reshape(-1, 2).T)])
    steps = steps[np.isfinite(steps)]
    return float(np.median(steps)) if steps.size else float('nan')


# A corner grown from its neighbours must be an X-junction within this many spacings
# of where their local homography puts it (one lattice step of a real lens's
# distortion moves a corner far less; a wrong junction is a marker's, half a margin on).
_MAX_GROWTH_MOVE = 0.25


def _grown_corners(smooth: np.ndarray, read: np.ndarray, lattice: np.ndarray,
                   spacing: float, params: CornerParams, symmetric: bool = False) -> np.ndarray:
    """The corners read, refined on the IWE, and grown to their neighbours.

    OpenCV interpolates a ChArUco corner only between markers it read, and an AprilGrid's
    corners are those of the tags it read; on an image integrated from events many are
    missed. Every corner next to the ones kept is predicted by the homography of the kept
    corners within two lattice steps (from their board coordinates ``lattice``,
    (rows, cols, 2)), refined, and kept if it is an X-junction (``params.min_symmetry``)
    near its prediction, until none is added. ``symmetric``: ``smooth`` is an intensity
    image (a flashing board's counts), not a signed IWE
    (:func:`~ibec3_ros.core.corners.refine_corners`).

    Returns
    -------
    (rows * cols, 2) float64 ndarray
        Refined corners at their IDs, NaN where none was kept.
    """
    height, width = smooth.shape
    radius = params.symmetry_radius_fraction * spacing
    margin = np.array([1 + radius, 1 + radius])
    limit = np.array([width, height]) - 1 - radius

    def accepted(points, symmetry):
        return ((symmetry >= params.min_symmetry)
                & (points >= margin).all(axis=1) & (points < limit).all(axis=1))

    rows, cols = lattice.shape[:2]
    grid = np.full((rows, cols, 2), np.nan)
    start = seen(read)
    refined, symmetry = refine_corners(smooth, read[start], radius, symmetric=symmetric)
    grid.reshape(-1, 2)[np.flatnonzero(start)[accepted(refined, symmetry)]] = \
        refined[accepted(refined, symmetry)]
    # A blank disk (no events there, the screen's still surround) is as symmetric as an
    # X-junction: a grown corner must show a quarter of the read corners' contrast.
    size = 2 * int(np.ceil(radius)) + 1
    kernel = np.ones((size, size), np.uint8)
    contrast = cv2.dilate(smooth, kernel) - cv2.erode(smooth, kernel)
    kept = np.isfinite(grid).all(axis=-1)
    if kept.any():
        xy = np.rint(grid[kept]).astype(int)
        min_contrast = 0.25 * float(np.median(contrast[xy[:, 1], xy[:, 0]]))
    else:
        min_contrast = np.inf
    jj, ii = np.mgrid[0:rows, 0:cols]
    for _ in range(cols + rows):
        known = np.isfinite(grid).all(axis=-1)
        near = np.zeros_like(known)
        near[1:] |= known[:-1]
        near[:-1] |= known[1:]
        near[:, 1:] |= known[:, :-1]
        near[:, :-1] |= known[:, 1:]
        targets, predictions = [], []
        for j, i in zip(*np.nonzero(near & ~known)):
            local = known & (np.abs(jj - j) <= 2) & (np.abs(ii - i) <= 2)
            if local.sum() < 4 or len(set(ii[local])) < 2 or len(set(jj[local])) < 2:
                continue
            homography, _ = cv2.findHomography(lattice[local], grid[local], 0)
            if homography is None:
                continue
            targets.append((j, i))
            predictions.append(cv2.perspectiveTransform(
                lattice[j, i].reshape(1, 1, 2), homography)[0, 0])
        if not targets:
            break
        predictions = np.array(predictions)
        refined, symmetry = refine_corners(smooth, predictions, radius, symmetric=symmetric)
        keep = accepted(refined, symmetry) & (
            np.hypot(*(refined - predictions).T) < _MAX_GROWTH_MOVE * spacing)
        xy = np.rint(np.where(keep[:, None], refined, 0)).astype(int)
        keep &= contrast[xy[:, 1], xy[:, 0]] >= min_contrast
        if not keep.any():
            break
        for (j, i), point in zip(np.array(targets)[keep], refined[keep]):
            grid[j, i] = point
    # Each step of the growth extrapolates; the corners grown must also lie where the
    # corners read put them all (one curved homography): a junction of the board's cut
    # edge, or of the image border, is not one.
    grown = np.isfinite(grid).all(axis=-1) & ~kept
    if grown.any() and kept.sum() >= 8:
        fit = fit_curved_grid(lattice[kept], grid[kept], (width, height))
        if fit is not None:
            far = np.zeros_like(grown)
            far[grown] = np.hypot(*(fit.predict(lattice[grown]) - grid[grown]).T) \
                > _MAX_GROWTH_MOVE * spacing
            grid[far] = np.nan
    return grid.reshape(-1, 2)


def _markers_agree(reading: MarkerReading, block: np.ndarray, i0: int, j0: int,
                   spec: CharucoSpec, spacing: float) -> bool:
    """Whether every marker read over the block lies where the block's corners put its
    square: the check that the corners' IDs are right (a marker read with a wrong ID, or
    corners one lattice step off, puts some marker a whole spacing away).

    ``block``: (n_rows, n_cols, 2) corners whose first is corner (i0, j0).
    """
    n_rows, n_cols = block.shape[:2]
    jj, ii = np.mgrid[0:n_rows, 0:n_cols]
    board_points = np.stack([ii.ravel() + i0, jj.ravel() + j0], 1).astype(np.float64)
    homography, _ = cv2.findHomography(board_points, block.reshape(-1, 2), 0)
    if homography is None:
        return False
    square_of = marker_squares(spec)
    for marker_id, corners in zip(reading.marker_ids, reading.marker_corners):
        col, row = square_of.get(int(marker_id), (-10, -10))
        # Square (col, row) is centred half a step before inner corner (col, row).
        centre = np.array([col - 0.5, row - 0.5])
        if not (i0 - 1 <= centre[0] <= i0 + n_cols and j0 - 1 <= centre[1] <= j0 + n_rows):
            continue       # not over the block: predicted too far out to judge
        predicted = cv2.perspectiveTransform(centre[None, None], homography)[0, 0]
        if np.hypot(*(corners.mean(axis=0) - predicted)) > 0.3 * spacing:
            return False
    return True


def charuco_radius_fraction(spec: CharucoSpec, fraction: float) -> float:
    """The corner refinement's disk radius (a fraction of the spacing) on a ChArUco
    board: ``fraction``, or less where the disk would reach a marker (whose corner
    nearest a board corner lies the white margin away along both axes)."""
    margin = 0.5 * (spec.square_size_m - spec.marker_size_m) / spec.square_size_m
    return min(fraction, 0.9 * np.sqrt(2.0) * margin)


def detect_charuco(iwe: np.ndarray, velocity_px_s: np.ndarray, spec: CharucoSpec,
                   params: CornerParams) -> DetectionResult:
    """A view of a ChArUco board on a signed IWE: markers read on the integrated image
    (:func:`intensity_from_iwe`, :func:`read_charuco`), corners refined on the IWE.

    The view is the largest complete block of corners (:func:`read_block`) that the
    markers read give, each at its ID: a whole board, or a partial
    view placed on the board by its markers. Every corner must still be an X-junction
    of the IWE after the refinement (whose disk stays inside the white margin around the
    markers), and the block one projective view of a plane (:func:`curved_grid_residual`).

    Parameters
    ----------
    iwe : (H, W) ndarray
        Signed IWE at ``velocity_px_s``.
    velocity_px_s : (2,) ndarray
        The window's image velocity, pixels per second.
    spec : CharucoSpec
    params : CornerParams
        The checkerboard detector's options (smoothing, symmetry, spacing and residual
        limits; the disk radius as :func:`charuco_radius_fraction` gives it).

    Returns
    -------
    DetectionResult
        ``markers_not_found`` where no block of corners is read; otherwise the checks'
        verdicts as for a checkerboard.
    """
    return _read_moving(_detect_charuco, iwe, velocity_px_s, spec, params)


# How far intensity_from_iwe's integral reaches before it is pulled to zero, pixels, on
# the first reading of a moving board's markers and on the second, tried when the first
# reads none. A tag's large cells need the first; the 2-4 pixel cells of a small ChArUco
# marker read better on the second, which keeps each cell's own contrast. Chosen on two
# simulated recordings (the 6x4 board's ChArUco `ideal`, AprilGrid `indoor`: sharp windows
# read 79 -> 91 % and 58 -> 63 %, with 3, 4, 6, 7 px each lower in total); on four others
# (AprilGrid `ideal`, ChArUco `indoor`, the long lens's ChArUco and AprilGrid `indoor`)
# 87 -> 87, 53 -> 65, 49 -> 62 and 62 -> 68 %. The corners are refined on the IWE
# whichever reading placed them.
_DECAYS_PX = (10.0, 5.0)


def _read_moving(detect, iwe: np.ndarray, velocity_px_s: np.ndarray,
                 spec: CharucoSpec | AprilGridSpec, params: CornerParams) -> DetectionResult:
    """``detect`` (:func:`_detect_charuco`, :func:`_detect_aprilgrid`) on the intensity
    integrated from a signed IWE, once per :data:`_DECAYS_PX` until markers are read."""
    for decay_px in _DECAYS_PX:
        result = detect(intensity_from_iwe(iwe, velocity_px_s, decay_px=decay_px), iwe, spec,
                        params, False)
        if result.reason != Verdict.markers_not_found:
            break
    return result


def _detect_charuco(intensity: np.ndarray, refine_on: np.ndarray, spec: CharucoSpec,
                    params: CornerParams, symmetric: bool) -> DetectionResult:
    """:func:`detect_charuco`'s stages: markers read on ``intensity``, corners refined on
    ``refine_on`` (a signed IWE, or with ``symmetric`` an intensity image)."""
    cols, rows = spec.cols, spec.rows
    height, width = refine_on.shape
    reading = read_charuco(intensity, spec)
    found = seen(reading.corners)

    def fail(reason: str) -> DetectionResult:
        return DetectionResult(None, reason, reading.corners[found])

    spacing = _grid_spacing(reading.corners.reshape(rows, cols, 2))
    if found.sum() < 4 or not np.isfinite(spacing):
        return fail(Verdict.markers_not_found)
    if spacing < params.min_spacing_px:
        return fail(Verdict.board_too_small)
    smooth = cv2.GaussianBlur(np.ascontiguousarray(refine_on, np.float32), (0, 0),
                              params.smoothing_px)
    grown = _grown_corners(smooth, reading.corners, grid_lattice(rows, cols), spacing, params,
                           symmetric)
    block = read_block(grown, cols, rows)
    if block is None:
        return fail(Verdict.markers_not_found)
    i0, j0, n_cols, n_rows = block
    refined = grown.reshape(rows, cols, 2)[j0:j0 + n_rows, i0:i0 + n_cols]
    spacing, spacing_cv, mean_cos = spacing_stats(refined, params.detrend_spacing)
    if not spacing_cv <= params.tau_spacing:      # NaN: coincident corners
        return fail(Verdict.spacing_irregular)
    if not mean_cos <= params.tau_orthogonality:
        return fail(Verdict.not_orthogonal)
    residual = curved_grid_residual(refined, (width, height))
    if residual > params.max_homography_residual * spacing:
        return fail(Verdict.homography_inconsistent)
    if not _markers_agree(reading, refined, i0, j0, spec, spacing):
        return fail(Verdict.marker_ids_inconsistent)
    detection = _block_detection(refined, i0, j0, cols, rows, spacing, spacing_cv, mean_cos,
                                 residual)
    return DetectionResult(detection, None, reading.corners[found])


def _block_detection(block: np.ndarray, i0: int, j0: int, cols: int, rows: int,
                     spacing: float, spacing_cv: float, mean_cos: float, residual: float
                     ) -> BoardDetection:
    """A view of the (n_rows, n_cols, 2) ``block`` of corners whose first is corner
    (i0, j0) of the board's cols x rows, with its checks' figures."""
    n_rows, n_cols = block.shape[:2]
    corners = np.full((rows, cols, 2), np.nan)
    corners[j0:j0 + n_rows, i0:i0 + n_cols] = block
    col_dir, row_dir = _grid_directions(block)
    return BoardDetection(
        corners=corners.reshape(-1, 2), cols=cols, rows=rows, spacing_px=spacing,
        spacing_cv=spacing_cv, mean_abs_cos=mean_cos, homography_residual_px=residual,
        snapped_fraction=1.0, col_direction=col_dir / np.hypot(*col_dir),
        row_direction=row_dir / np.hypot(*row_dir))


# --- AprilGrid (Kalibr's target) -------------------------------------------------------

# Kalibr's AprilGrid: tags of the 36h11 family whose black border is two bits wide (the
# border its detector expects), so a tag is 10 bits a side, ``tag_size_m`` from edge to
# edge; a black square of the spacing's side at each of a tag's corners makes every
# corner an X-junction.
APRILGRID_DICTIONARY = 'apriltag_36h11'
APRILGRID_BORDER_BITS = 2


@dataclass(frozen=True)
class AprilGridSpec:
    """An AprilGrid in Kalibr's terms (its target YAML's ``tagCols``, ``tagRows``,
    ``tagSize``, ``tagSpacing``).

    Its corners are the tags' corners, (2 cols) x (2 rows) of them, numbered as Kalibr
    does: corner (c, r) (column c, row r, from the bottom-left corner of tag 0, the
    board's y axis up its rows of tags) has ID ``r * 2 cols + c`` and board coordinates
    ``((c // 2) (1 + spacing) + c % 2, (r // 2) (1 + spacing) + r % 2) * tag_size_m``.

    Attributes
    ----------
    cols, rows : int
        Tags per row and per column; tag ``row * cols + col``.
    tag_size_m : float
        Side of a tag's black square, metres.
    tag_spacing : float
        Gap between neighbouring tags (and side of the corner squares), in tag sizes.
    """

    cols: int
    rows: int
    tag_size_m: float
    tag_spacing: float = 0.3

    def __post_init__(self):
        if not 0 < self.tag_spacing <= 1:
            raise ValueError(f'tag_spacing {self.tag_spacing}: a share of the tag size '
                             'in (0, 1] (Kalibr\'s tagSpacing)')
        size = aruco_dictionary(APRILGRID_DICTIONARY).bytesList.shape[0]
        if self.cols * self.rows > size:
            raise ValueError(f'a {self.cols}x{self.rows} AprilGrid needs '
                             f'{self.cols * self.rows} tags; the 36h11 family has {size}')

    @property
    def corner_cols(self) -> int:
        return 2 * self.cols

    @property
    def corner_rows(self) -> int:
        return 2 * self.rows

    @property
    def bits(self) -> int:
        """Bits across a tag, its border's included."""
        return aruco_dictionary(APRILGRID_DICTIONARY).markerSize + 2 * APRILGRID_BORDER_BITS


@functools.lru_cache(maxsize=8)
def aprilgrid_lattice(spec: AprilGridSpec) -> np.ndarray:
    """Board coordinates of the grid's corners in tag sizes, (2 rows, 2 cols, 2),
    read-only (cached: the renderer asks for it every frame, detection every window)."""
    def along(n):
        k = np.arange(2 * n)
        return (k // 2) * (1.0 + spec.tag_spacing) + k % 2
    x, y = np.meshgrid(along(spec.cols), along(spec.rows))
    lattice = np.stack([x, y], -1)
    lattice.flags.writeable = False
    return lattice


def aprilgrid_points(spec: AprilGridSpec) -> np.ndarray:
    """The grid's corners in its own frame (Kalibr's), row-major by ID, metres.

    Returns
    -------
    (4 rows cols, 3) float32 ndarray
    """
    lattice = aprilgrid_lattice(spec).reshape(-1, 2) * spec.tag_size_m
    return np.column_stack([lattice, np.zeros(len(lattice))]).astype(np.float32)


def aprilgrid_radius_fraction(spec: AprilGridSpec, fraction: float) -> float:
    """The corner refinement's disk radius on an AprilGrid, as a fraction of the mean
    distance between neighbouring corners: ``fraction``, or less where the disk would
    leave the tag's black border or the corner square (an X-junction only within the
    narrower of the two)."""
    lattice = aprilgrid_lattice(spec)
    mean_step = 0.5 * (np.mean(np.diff(lattice[..., 0], axis=1))
                       + np.mean(np.diff(lattice[..., 1], axis=0)))
    narrowest = min(APRILGRID_BORDER_BITS / spec.bits, spec.tag_spacing)
    return min(fraction, 0.9 * narrowest / mean_step)


def tag_images(spec: AprilGridSpec) -> np.ndarray:
    """Every tag's bits as printed, for rendering the grid.

    Returns
    -------
    (rows, cols, n, n) bool ndarray
        Per tag (row, column as numbered), its n x n bits (border included), black True,
        top row first as the tag is seen upright on the board (y up): OpenCV's marker
        image turned half a turn, as Kalibr prints it.
    """
    dictionary = aruco_dictionary(APRILGRID_DICTIONARY)
    n = spec.bits
    out = np.zeros((spec.rows, spec.cols, n, n), bool)
    for tag in range(spec.rows * spec.cols):
        image = cv2.aruco.generateImageMarker(dictionary, tag, n,
                                              borderBits=APRILGRID_BORDER_BITS)
        out[tag // spec.cols, tag % spec.cols] = image[::-1, ::-1] < 128
    return out


def read_tags(image: np.ndarray, spec: AprilGridSpec, *, scale: int = _READ_SCALE,
              error_correction: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """The grid's tags OpenCV reads on an intensity image; ``error_correction`` is
    OpenCV's ``errorCorrectionRate`` (its default 0.6 corrects 3 wrong bits of a 36h11
    code, 1.0 corrects 5: the codes differ in at least 11, so that still maps a code to
    one tag only).

    Returns
    -------
    ids : (M,) int ndarray
        IDs read once each and on the grid (a repeated ID is dropped: a second copy
        of the board, or a misread).
    corners : (M, 4, 2) float64 ndarray
        Their corners in OpenCV's order (clockwise on the image from the marker's own
        top-left), pixels of ``image``.
    """
    return _read_scaled_tags(_scaled_image8(image, scale), spec, scale, error_correction)


def _scaled_image8(image: np.ndarray, scale: int) -> np.ndarray:
    """``image`` as 8 bits, enlarged ``scale`` times (cubic) for OpenCV's tag reading."""
    gray = image if image.dtype == np.uint8 else _as_image8(image)
    if scale != 1:
        gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    return gray


def _read_scaled_tags(gray: np.ndarray, spec: AprilGridSpec, scale: int,
                      error_correction: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`read_tags` on an image :func:`_scaled_image8` prepared."""
    params = _detector_parameters()
    params.markerBorderBits = APRILGRID_BORDER_BITS
    # A tag's outline touches its corner squares, so OpenCV often takes the inside of its
    # thick border for it, a bit inside (2-3 px at 20 px tags). Its corners are
    # X-junctions within the narrower of border and corner square: a sub-pixel search
    # over 3/4 of that finds them (corners 0.02-0.16 px off on renders, up to 3 px
    # before).
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.relativeCornerRefinmentWinSize = 0.75 * min(APRILGRID_BORDER_BITS,
                                                       spec.tag_spacing * spec.bits)
    params.cornerRefinementWinSize = 1000      # the relative size decides
    params.errorCorrectionRate = error_correction
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(APRILGRID_DICTIONARY), params)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None or not len(ids):
        return np.empty(0, int), np.empty((0, 4, 2))
    ids = ids.ravel().astype(int)
    points = (np.asarray(corners, np.float64).reshape(-1, 4, 2) + 0.5) / scale - 0.5
    unique, counts = np.unique(ids, return_counts=True)
    keep = np.isin(ids, unique[counts == 1]) & (ids < spec.cols * spec.rows)
    return ids[keep], points[keep]


def _tag_corner_ids(spec: AprilGridSpec, tag: np.ndarray) -> np.ndarray:
    """Corner IDs of tags, (M, 4), in Kalibr's order (bottom-left, bottom-right,
    top-right, top-left on the board)."""
    row, col = np.divmod(np.asarray(tag), spec.cols)
    base = 2 * row * spec.corner_cols + 2 * col
    return base[:, None] + np.array([0, 1, spec.corner_cols + 1, spec.corner_cols])


def place_tags(ids: np.ndarray, tag_corners: np.ndarray, spec: AprilGridSpec
               ) -> tuple[np.ndarray, float]:
    """The tags' corners at their IDs, and how far the worst tag lies from where the
    other tags put it, pixels.

    OpenCV gives a tag's corners clockwise on the image; a board seen from its printed
    side has Kalibr's order counter-clockwise, so the order is reversed, and the corner
    OpenCV starts from (which depends on how the tags were printed: Kalibr prints them
    turned half a turn from OpenCV's images) is the one of the four that fits all tags
    best. Each tag is then predicted by the homography of the others alone: one fitted to
    every tag, a misread one included, can absorb the misread as a shear of the grid
    (a row of four tags and one three rows up read as its neighbour fit within a
    quarter of a tag's side), while the others put a misread tag where its wrong ID
    is, a tag and a gap from where it was seen.

    Returns
    -------
    corners : (4 rows cols, 2) float64 ndarray
        NaN where no tag was read.
    residual_px : float
        The largest distance of a tag's corner from the homography of the other tags
        (with two tags, of both); inf with fewer than two tags.
    """
    n_corners = spec.corner_cols * spec.corner_rows
    out = np.full((n_corners, 2), np.nan)
    if len(ids) < 2:
        return out, float('inf')
    corner_ids = _tag_corner_ids(spec, ids).ravel()
    board = aprilgrid_lattice(spec).reshape(-1, 2)[corner_ids]
    best = (float('inf'), None)
    for start in range(4):
        order = [(start - k) % 4 for k in range(4)]
        pixels = tag_corners[:, order].reshape(-1, 2)
        residual = _largest_miss(board, pixels, board, pixels)
        if residual < best[0]:
            best = (residual, pixels)
    residual, pixels = best
    if pixels is None:
        return out, residual
    out[corner_ids] = pixels
    if len(ids) > 2:
        tag = np.repeat(np.arange(len(ids)), 4)
        residual = max(_largest_miss(board[tag != k], pixels[tag != k], board[tag == k],
                                     pixels[tag == k]) for k in range(len(ids)))
    return out, residual


def _largest_miss(board_from: np.ndarray, pixels_from: np.ndarray, board_to: np.ndarray,
                  pixels_to: np.ndarray) -> float:
    """The largest distance, pixels, of ``pixels_to`` (N, 2) from where the homography
    fitted to ``board_from`` -> ``pixels_from`` puts ``board_to``; inf if none fits."""
    homography, _ = cv2.findHomography(board_from, pixels_from, 0)
    if homography is None:
        return float('inf')
    predicted = cv2.perspectiveTransform(board_to.reshape(-1, 1, 2), homography)
    return float(np.max(np.hypot(*(predicted.reshape(-1, 2) - pixels_to).T)))


def read_aprilgrid(image: np.ndarray, spec: AprilGridSpec, *,
                   scale: int = _READ_SCALE) -> MarkerReading:
    """The tags and their corners OpenCV reads on an intensity image, placed on the
    grid (:func:`place_tags`; none if a tag lies farther from where the others put it
    than half the way to its nearest neighbour's place, :func:`tag_fit_px`). Read with
    each of :data:`_TAG_CORRECTIONS` in turn until the tags are placed."""
    gray = _scaled_image8(image, scale)     # once for every reading
    for error_correction in _TAG_CORRECTIONS:
        ids, tag_corners = _read_scaled_tags(gray, spec, scale, error_correction)
        corners, residual = place_tags(ids, tag_corners, spec)
        side = np.median(np.hypot(*np.diff(tag_corners, axis=1).reshape(-1, 2).T)) \
            if len(ids) else 0.0
        if residual <= tag_fit_px(spec, side):
            break
    else:
        corners[:] = np.nan
    return MarkerReading(corners, ids, tag_corners)


# OpenCV's errorCorrectionRate for the tags, tried in turn. Correcting 5 bits reads the
# tags of windows the default's 3 leave unread (integrated from `indoor` events: 62 ->
# 77 % and 68 -> 82 % of windows reaching the markers), but where the default reads
# enough, the tags it adds are the degraded ones (cut, blurred), whose corners are the
# least sure: a flashing grid cut by the image border lost its view to one of them.
_TAG_CORRECTIONS = (0.6, 1.0)


def tag_fit_px(spec: AprilGridSpec, side_px: float) -> float:
    """How far, pixels, a tag of ``side_px`` may lie from where the other tags put it:
    half a tag and its gap, the least a tag read with a wrong ID is displaced by (the
    nearest other tag's place); a lens bends a tag's corners from the others' homography
    far less."""
    return 0.5 * (1.0 + spec.tag_spacing) * side_px


def detect_aprilgrid(iwe: np.ndarray, velocity_px_s: np.ndarray, spec: AprilGridSpec,
                     params: CornerParams) -> DetectionResult:
    """A view of an AprilGrid on a signed IWE: tags read on the integrated image
    (:func:`intensity_from_iwe`, :func:`read_aprilgrid`), their corners refined on the
    IWE and grown to the tags not read, the largest complete block kept (as
    :func:`detect_charuco`).

    The spacing and orthogonality checks are made on every other corner (the tags'
    bottom-left corners: a regular lattice), the curved-homography check on all of them
    at their board coordinates.

    Returns
    -------
    DetectionResult
        ``markers_not_found`` with fewer than two tags read or no block,
        ``marker_ids_inconsistent`` where the tags read do not fit one view of the grid;
        otherwise the checks' verdicts as for a checkerboard.
    """
    return _read_moving(_detect_aprilgrid, iwe, velocity_px_s, spec, params)


def _detect_aprilgrid(intensity: np.ndarray, refine_on: np.ndarray, spec: AprilGridSpec,
                      params: CornerParams, symmetric: bool) -> DetectionResult:
    """:func:`detect_aprilgrid`'s stages (``intensity``, ``refine_on`` and
    ``symmetric`` as for :func:`_detect_charuco`)."""
    cols, rows = spec.corner_cols, spec.corner_rows
    height, width = refine_on.shape
    reading = read_aprilgrid(intensity, spec)
    found = seen(reading.corners)

    def fail(reason: str) -> DetectionResult:
        return DetectionResult(None, reason, reading.marker_corners.reshape(-1, 2))

    if len(reading.marker_ids) < 2:
        return fail(Verdict.markers_not_found)
    if not found.any():
        return fail(Verdict.marker_ids_inconsistent)
    lattice = aprilgrid_lattice(spec)
    spacing = _mean_spacing(reading.corners.reshape(rows, cols, 2))
    if spacing < params.min_spacing_px:
        return fail(Verdict.board_too_small)
    smooth = cv2.GaussianBlur(np.ascontiguousarray(refine_on, np.float32), (0, 0),
                              params.smoothing_px)
    grown = _grown_corners(smooth, reading.corners, lattice, spacing, params, symmetric)
    block = read_block(grown, cols, rows)
    if block is None:
        return fail(Verdict.markers_not_found)
    i0, j0, n_cols, n_rows = block
    refined = grown.reshape(rows, cols, 2)[j0:j0 + n_rows, i0:i0 + n_cols]
    lattice = lattice[j0:j0 + n_rows, i0:i0 + n_cols]
    _, spacing_cv, mean_cos = spacing_stats(refined[::2, ::2], params.detrend_spacing)
    if not spacing_cv <= params.tau_spacing:      # NaN: coincident corners
        return fail(Verdict.spacing_irregular)
    if not mean_cos <= params.tau_orthogonality:
        return fail(Verdict.not_orthogonal)
    spacing = _mean_spacing(refined)
    residual = curved_grid_residual(refined, (width, height), lattice)
    if residual > params.max_homography_residual * spacing:
        return fail(Verdict.homography_inconsistent)
    detection = _block_detection(refined, i0, j0, cols, rows, spacing, spacing_cv, mean_cos,
                                 residual)
    return DetectionResult(detection, None, reading.marker_corners.reshape(-1, 2))


def _mean_spacing(grid: np.ndarray) -> float:
    """Mean distance between neighbouring corners of a (rows, cols, 2) grid with NaN
    where unseen, along rows and along columns averaged (the refinement's scale,
    :func:`~ibec3_ros.core.refine.refine_view`), pixels."""
    along = [np.nanmean(np.hypot(*np.moveaxis(np.diff(grid, axis=a), -1, 0)))
             if np.isfinite(np.diff(grid, axis=a)).any() else np.nan for a in (1, 0)]
    return float(np.nanmean(along)) if np.isfinite(along).any() else float('nan')


def detect_marker_board(image: np.ndarray, spec: CharucoSpec | AprilGridSpec,
                        params: CornerParams, velocity_px_s: np.ndarray | None = None
                        ) -> DetectionResult:
    """A view of a ChArUco board or an AprilGrid: on a signed IWE at ``velocity_px_s``
    (:func:`detect_charuco`, :func:`detect_aprilgrid`), or without a velocity on an
    intensity image (a flashing board's event counts: markers read on it, corners refined
    on it by point symmetry and grown, checked alike)."""
    detect = _detect_aprilgrid if isinstance(spec, AprilGridSpec) else _detect_charuco
    if velocity_px_s is None:
        return detect(image, image, spec, params, True)
    return _read_moving(detect, image, velocity_px_s, spec, params)


def marker_radius_fraction(spec: CharucoSpec | AprilGridSpec, fraction: float) -> float:
    """The corner refinement's disk on a marker board (:func:`charuco_radius_fraction`,
    :func:`aprilgrid_radius_fraction`)."""
    if isinstance(spec, AprilGridSpec):
        return aprilgrid_radius_fraction(spec, fraction)
    return charuco_radius_fraction(spec, fraction)
