"""Checkerboard corners on an IWE (IBEC3 Sec. 3.3, and what it leaves out).

At the true motion, the signed IWE is a line drawing of the board: every edge that
moves across its own direction appears as a thin line whose polarity flips where it
crosses a corner. Inner corners are the crossings of two lines (X-junctions); the
outer ring of square corners are ends of lines (L- and T-junctions).

Pipeline:

1. **Candidates**: the Shi-Tomasi response (what ``cv2.goodFeaturesToTrack`` ranks by)
   of the lightly smoothed signed IWE, itself smoothed so that each crossing gives one
   maximum, with a relaxed quality threshold (the paper's).
2. **Lattice**: the two dominant neighbour vectors of the candidates, then a
   breadth-first walk from the candidate nearest their centroid that assigns integer
   lattice coordinates, following the local lattice vectors so that perspective and
   distortion are tolerated. (The paper starts from an axis-aligned uniform grid,
   which cannot follow a rotated board.)
3. **Board window**: the cols x rows block of the lattice with the most X-junction
   evidence, in either orientation; the point-antisymmetry score of step 7 tells the
   inner corners from the outer ring of line ends.
4. **Grid model** (paper): all grid points as free variables, minimizing a proximity
   term to the nearest candidates, a spacing-uniformity term and an orthogonality term
   (L-BFGS with analytic gradients).
5. **Snapping** (paper): one-to-one to the nearest unused candidates through a KD-tree,
   within a maximum distance.
6. **Validation** (paper): spacing std/mean per row and column below ``tau_spacing``,
   mean |cos| between row and column directions below ``tau_orthogonality``.
7. **Sub-pixel refinement** of every corner on the smoothed signed IWE, by point
   antisymmetry about the crossing (the paper's corners are whole pixels).
8. **Consistency**: the whole grid must be one projective image of the board bent by
   at most one radial term (:func:`curved_grid_residual`).
9. **Ordering**: row-major from a well-defined corner with fixed handedness, so every
   view maps to the same object points whatever the board's in-plane rotation.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import warnings

import cv2
import numpy as np
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from .kernels import kernels
from .quality import Verdict

__all__ = [
    'CornerParams', 'BoardDetection', 'DetectionResult', 'detect_board', 'object_points',
    'outer_corners', 'place_by_track', 'seen', 'seen_block', 'seen_slices', 'warn_if_square',
    'refine_corners',
    'homography_residual', 'order_grid', 'CurvedGrid', 'fit_curved_grid',
    'curved_grid_residual', 'grid_lattice', 'spacing_stats',
]


@dataclass(frozen=True)
class CornerParams:
    """Options of :func:`detect_board`.

    The first six come from the configuration and have no defaults here
    (``config/ibec3.yaml`` is their one source; :func:`ibec3_ros.core.pipeline.corner_params`
    builds them); the others are this detector's own constants.

    Attributes
    ----------
    quality_level : float
        Shi-Tomasi quality threshold relative to the strongest response (relaxed).
    candidates_factor : float
        Candidates kept, as a multiple of the number of inner corners (paper: 2).
    min_distance_px : float
        Minimum distance between two candidates, pixels.
    response_smoothing_px : float
        Gaussian sigma applied to the Shi-Tomasi response before picking maxima, pixels.
    smoothing_px : float
        Gaussian sigma of the signed IWE used for detection and refinement, pixels.
    max_snap_fraction : float
        Largest snap distance, as a fraction of the grid spacing.
    min_snapped_fraction : float
        Fraction of grid points that must snap to a candidate.
    tau_spacing : float
        Largest std/mean of the spacings along any row or column (paper: 0.1).
    tau_orthogonality : float
        Largest mean |cos| of the angle between row and column directions (paper: 0.2).
    detrend_spacing : bool
        Measure spacing regularity after removing each row's (column's) linear trend,
        which perspective and lens distortion cause; False is the paper's raw std/mean.
    max_homography_residual : float
        Largest distance of a corner from the grid's best homography bent by one radial
        term (a strong lens), as a fraction of the spacing.
    partial : bool
        Where the whole board is not found, accept its largest block of X-junctions as a
        partial view (``partial_boards``).
    symmetry_radius_fraction : float
        Radius of the antisymmetry disk of the sub-pixel refinement, as a fraction of
        the spacing.
    min_symmetry : float
        Smallest point-antisymmetry score of an inner corner (1 is perfect).
    min_spacing_px : float
        Smallest grid spacing accepted, pixels.
    """

    quality_level: float
    max_snap_fraction: float
    tau_spacing: float
    tau_orthogonality: float
    max_homography_residual: float
    partial: bool
    candidates_factor: float = 3.0
    min_distance_px: float = 4.0
    response_smoothing_px: float = 2.0
    smoothing_px: float = 1.0
    min_snapped_fraction: float = 0.6
    detrend_spacing: bool = True
    symmetry_radius_fraction: float = 0.4
    min_symmetry: float = 0.5
    min_spacing_px: float = 6.0


@dataclass(frozen=True)
class BoardDetection:
    """Corners of one view of the board.

    Attributes
    ----------
    corners : (rows * cols, 2) float64 ndarray
        Sub-pixel corner positions, row-major, matching :func:`object_points`.
    cols, rows : int
        Inner corners per row and per column.
    spacing_px : float
        Mean distance between neighbouring corners, pixels.
    spacing_cv : float
        Largest std/mean of the spacings along a row or a column.
    mean_abs_cos : float
        Mean |cos| between row and column directions.
    homography_residual_px : float
        Largest distance of a corner from the grid's best homography, pixels.
    snapped_fraction : float
        Fraction of grid points snapped to a Shi-Tomasi candidate.
    col_direction, row_direction : (2,) ndarray
        Unit image directions of increasing column and increasing row.
    placed : bool
        Whether a corner's index is its ID on the board: a whole board's, or a partial
        view's block placed by :func:`place_by_track`; False for a block numbered from
        the board's first corner (:func:`_placed`).
    """

    corners: np.ndarray
    cols: int
    rows: int
    spacing_px: float
    spacing_cv: float
    mean_abs_cos: float
    homography_residual_px: float
    snapped_fraction: float
    col_direction: np.ndarray
    row_direction: np.ndarray
    placed: bool = True

    @property
    def grid(self) -> np.ndarray:
        """Corners as a (rows, cols, 2) array."""
        return self.corners.reshape(self.rows, self.cols, 2)

    @property
    def partial(self) -> bool:
        """Whether only a block of the board was seen (:func:`seen_block`)."""
        return not bool(seen(self.corners).all())


@dataclass(frozen=True)
class DetectionResult:
    """Outcome of :func:`detect_board`: a detection, or the named reason there is none.

    ``reason`` is one of ``too_few_candidates``, ``no_lattice``, ``board_not_found``,
    ``grid_incomplete``, ``spacing_irregular``, ``not_orthogonal``,
    ``homography_inconsistent``, ``board_too_small``.
    """

    detection: BoardDetection | None
    reason: str | None
    candidates: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))

    @property
    def ok(self) -> bool:
        return self.detection is not None


def object_points(cols: int, rows: int, square_size_m: float) -> np.ndarray:
    """Board corners in the board frame, row-major: (i * square, j * square, 0), metres.

    Returns
    -------
    (rows * cols, 3) float32 ndarray
    """
    j, i = np.mgrid[0:rows, 0:cols]
    pts = np.zeros((rows * cols, 3), np.float32)
    pts[:, 0] = i.ravel() * square_size_m
    pts[:, 1] = j.ravel() * square_size_m
    return pts


def seen(corners: np.ndarray) -> np.ndarray:
    """(K,) bool: the corners of a view that were seen (a partial view's others are NaN,
    :func:`seen_block`)."""
    return np.isfinite(np.asarray(corners, np.float64).reshape(-1, 2)).all(axis=1)


def seen_slices(corners: np.ndarray, cols: int, rows: int) -> tuple[slice, slice]:
    """(row slice, column slice) of the block of a view's corners that was seen
    (:func:`seen_block`)."""
    mask = seen(corners).reshape(rows, cols)
    r, c = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not r.size:
        return slice(0, 0), slice(0, 0)
    return slice(r[0], r[-1] + 1), slice(c[0], c[-1] + 1)


def seen_block(corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """The block of a view's corners that was seen, (r, c, 2): the whole (rows, cols, 2)
    grid, or a partial view's rectangle of corners (NaN elsewhere: a corner's index in
    the board is its ID, as in :func:`object_points`)."""
    g = np.asarray(corners, np.float64).reshape(rows, cols, 2)
    return g[seen_slices(corners, cols, rows)]


def outer_corners(corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """The four outer corners (up-left, up-right, down-right, down-left) of the block
    seen (:func:`seen_block`), (4, 2)."""
    g = seen_block(corners, cols, rows)
    return np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]])


def warn_if_square(cols: int, rows: int) -> bool:
    """Warn that a board with as many rows as columns has no defined orientation."""
    if cols == rows:
        warnings.warn(
            f'a {cols}x{rows} board is square: its orientation is ambiguous, so views may be '
            'numbered from different corners (harmless for intrinsics, wrong for extrinsics). '
            'Prefer a board with different numbers of inner corners per row and column.',
            stacklevel=2)
        return True
    return False


# ----------------------------------------------------------------------------- stages


def _candidates(signed: np.ndarray, count: int, quality: float, min_distance: float,
                response_smoothing: float) -> np.ndarray:
    """Shi-Tomasi candidates on the smoothed signed IWE.

    The Shi-Tomasi response (smallest eigenvalue of the structure tensor, what
    ``cv2.goodFeaturesToTrack`` ranks by) is taken on the signed image: there a crossing
    is a 2-D feature even when one of its two lines is faint, because the strong line
    changes polarity at the crossing; on the magnitude it is not. The response has two
    lobes, one on each side of the crossing along the motion, so it is smoothed before
    picking local maxima, which gives one candidate per corner.
    """
    response = cv2.cornerMinEigenVal(signed.astype(np.float32), 5, 3)
    if response_smoothing > 0:
        response = cv2.GaussianBlur(response, (0, 0), response_smoothing)
    top = float(response.max())
    if top <= 0:
        return np.empty((0, 2))
    r = max(1, int(round(min_distance / 2)))
    dilated = cv2.dilate(response, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
    peak = (response >= dilated) & (response > quality * top)
    ys, xs = np.nonzero(peak)
    order = np.argsort(-response[ys, xs], kind='stable')[:int(count)]
    return np.stack([xs[order], ys[order]], 1).astype(np.float64)


def _lattice_vectors(cands: np.ndarray, tree: cKDTree) -> tuple[np.ndarray, np.ndarray] | None:
    """The two dominant neighbour displacement vectors of a lattice of points."""
    k = min(7, cands.shape[0])
    dist, idx = tree.query(cands, k=k)
    vec = cands[idx[:, 1:]] - cands[:, None, :]
    vec = vec.reshape(-1, 2)
    length = np.hypot(vec[:, 0], vec[:, 1])
    keep = length > 1e-6
    vec, length = vec[keep], length[keep]
    if vec.shape[0] < 8:
        return None
    # Nearest-neighbour distance sets the scale; only vectors up to 1.6x it are lattice
    # edges (diagonals are 1.41x for a square lattice, but are weaker in the histogram).
    nearest = np.median(dist[:, 1])
    short = length < 1.6 * nearest
    angle = np.mod(np.arctan2(vec[short, 1], vec[short, 0]), np.pi)
    hist, edges = np.histogram(angle, bins=36, range=(0, np.pi))
    smooth = hist + 0.5 * (np.roll(hist, 1) + np.roll(hist, -1))
    first = int(np.argmax(smooth))
    sep = np.minimum(np.abs(np.arange(36) - first), 36 - np.abs(np.arange(36) - first))
    masked = np.where(sep >= 6, smooth, -1)  # at least 30 degrees apart
    second = int(np.argmax(masked))
    if masked[second] <= 0:
        return None
    out = []
    for b in (first, second):
        centre = 0.5 * (edges[b] + edges[b + 1])
        d = np.abs(np.angle(np.exp(2j * (angle - centre)))) / 2
        sel = d < np.radians(10)
        if sel.sum() < 3:
            return None
        vs = vec[short][sel]
        # Fold onto one half-plane, then average.
        direction = np.array([np.cos(centre), np.sin(centre)])
        vs = vs * np.sign(vs @ direction)[:, None]
        out.append(np.median(vs, axis=0))
    return out[0], out[1]


def _lattice(cands: np.ndarray, tree: cKDTree, enough: int
             ) -> tuple[tuple[np.ndarray, np.ndarray] | None, dict[tuple[int, int], int]]:
    """The lattice vectors of the candidates (None if none) and the lattice grown with
    them (:func:`_grow_lattice`; empty without vectors)."""
    vectors = _lattice_vectors(cands, tree)
    if vectors is None:
        return None, {}
    return vectors, _grow_lattice(cands, tree, *vectors, enough=enough)


def _junction_candidates(smooth: np.ndarray, cands: np.ndarray, tree: cKDTree,
                         params: CornerParams) -> np.ndarray:
    """The candidates (K, 2) that are X-junctions (point-antisymmetric, above
    ``min_symmetry``) on a disk sized by their median nearest-neighbour distance, px."""
    if cands.shape[0] < 2:
        return cands
    nearest = float(np.median(tree.query(cands, k=2)[0][:, 1]))
    _, symmetry = refine_corners(smooth, cands, params.symmetry_radius_fraction * nearest,
                                 iterations=2)
    return cands[symmetry > params.min_symmetry]


def _grow_lattice(cands: np.ndarray, tree: cKDTree, a: np.ndarray, b: np.ndarray,
                  enough: int, tol_fraction: float = 0.3) -> dict[tuple[int, int], int]:
    """Assign integer lattice coordinates to candidates by a breadth-first walk.

    Up to three seeds near the centroid are tried; a walk that reaches ``enough``
    candidates is kept at once.
    """
    centroid = cands.mean(axis=0)
    spacing = min(np.hypot(*a), np.hypot(*b))
    tol = tol_fraction * spacing
    order = np.argsort(np.hypot(*(cands - centroid).T))
    best: dict[tuple[int, int], int] = {}
    # Python floats: the walk does a few float additions per node, which cost less so
    # than as numpy calls on 2-vectors (the same float64 arithmetic, the same walk).
    points = cands.tolist()
    for seed in order[:3]:
        assigned: dict[tuple[int, int], int] = {(0, 0): int(seed)}
        used = {int(seed)}
        local = {(0, 0): ((float(a[0]), float(a[1])), (float(b[0]), float(b[1])))}
        level = [(0, 0)]
        while level:
            # One KD-tree query for the four predicted neighbours of every node at this
            # depth (where a neighbour is predicted does not depend on what is taken);
            # then the nodes take them in breadth-first order, as one at a time would.
            steps = []
            for ij in level:
                (ax, ay), (bx, by) = local[ij]
                px, py = points[assigned[ij]]
                steps += [(px + ax, py + ay), (px - ax, py - ay), (px + bx, py + by),
                          (px - bx, py - by)]
            dist, nearest = tree.query(np.array(steps), k=1)
            dist, nearest = dist.tolist(), nearest.tolist()
            following = []
            for n_k, ij in enumerate(level):
                px, py = points[assigned[ij]]
                la, lb = local[ij]
                for m, (di, dj) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1))):
                    nb = (ij[0] + di, ij[1] + dj)
                    k = nearest[4 * n_k + m]
                    if nb in assigned or dist[4 * n_k + m] > tol or k in used:
                        continue
                    assigned[nb] = k
                    used.add(k)
                    qx, qy = points[k]
                    actual = (qx - px, qy - py)
                    local[nb] = (((actual[0] * di, actual[1] * di), lb) if di else
                                 (la, (actual[0] * dj, actual[1] * dj)))
                    following.append(nb)
            level = following
        if len(assigned) > len(best):
            best = assigned
        if len(best) >= enough:
            break
    return best


def _score_table(scores: dict[tuple[int, int], float]) -> tuple[np.ndarray, int, int]:
    """The lattice's X scores as a table, and the lattice coordinates of its first cell:
    (table (n_i, n_j), i_min, j_min)."""
    keys = np.array(list(scores.keys()))
    i_min, j_min = keys.min(axis=0)
    ni, nj = keys.max(axis=0) - keys.min(axis=0) + 1
    table = np.zeros((ni, nj))
    for (i, j), s in scores.items():
        table[i - i_min, j - j_min] = s
    return table, int(i_min), int(j_min)


def _integral(table: np.ndarray) -> np.ndarray:
    """Summed-area table of ``table``, one row and column of zeros before it."""
    out = np.zeros((table.shape[0] + 1, table.shape[1] + 1))
    out[1:, 1:] = table.cumsum(0).cumsum(1)
    return out


def _block_sums(integral: np.ndarray, si: int, sj: int) -> np.ndarray:
    """Sums over every si x sj block of a table, from its :func:`_integral`, by the
    block's first cell."""
    return (integral[si:, sj:] - integral[:-si, sj:] - integral[si:, :-sj]
            + integral[:-si, :-sj])


def _select_window(scores: dict[tuple[int, int], float], cols: int, rows: int
                   ) -> tuple[int, int, bool] | None:
    """Lattice block of cols x rows (or rows x cols) with the largest total X score.

    Returns (i0, j0, transposed): lattice axis i runs along the board's columns unless
    transposed.
    """
    table, i_min, j_min = _score_table(scores)
    ni, nj = table.shape
    integral = _integral(table)
    best = None
    for transposed, (si, sj) in ((False, (cols, rows)), (True, (rows, cols))):
        if si > ni or sj > nj:
            continue
        total = _block_sums(integral, si, sj)
        k = np.unravel_index(np.argmax(total), total.shape)
        value = float(total[k])
        if best is None or value > best[0]:
            best = (value, int(k[0]) + i_min, int(k[1]) + j_min, transposed)
        if cols == rows:
            break
    if best is None:
        return None
    return best[1], best[2], best[3]


def _grid_loss(flat: np.ndarray, shape: tuple[int, int], targets: np.ndarray,
               target_weight: np.ndarray, spacing: float, w_spacing: float, w_ortho: float
               ) -> tuple[float, np.ndarray]:
    """Paper's grid model loss (proximity + spacing uniformity + orthogonality) and gradient."""
    rows, cols = shape
    g = flat.reshape(rows, cols, 2)
    grad = np.zeros_like(g)
    s2 = spacing * spacing
    # Proximity to the nearest candidate (truncated beyond the snap radius via weights).
    diff = g - targets
    loss = float(np.sum(target_weight[..., None] * diff * diff)) / s2
    grad += 2 * target_weight[..., None] * diff / s2
    # Spacing uniformity: neighbouring spacings along a row (column) should be equal.
    for axis in (0, 1):
        d = np.diff(g, axis=axis)
        length = np.sqrt(np.sum(d * d, axis=-1)) + 1e-9
        dl = np.diff(length, axis=axis)
        loss += w_spacing * float(np.sum(dl * dl)) / s2
        # d loss / d length
        gl = np.zeros_like(length)
        if axis == 0:
            gl[1:] += 2 * dl
            gl[:-1] -= 2 * dl
        else:
            gl[:, 1:] += 2 * dl
            gl[:, :-1] -= 2 * dl
        gl *= w_spacing / s2
        gd = gl[..., None] * d / length[..., None]
        if axis == 0:
            grad[1:] += gd
            grad[:-1] -= gd
        else:
            grad[:, 1:] += gd
            grad[:, :-1] -= gd
    # Orthogonality: cos^2 between the row and column steps at each cell.
    dr = g[1:, :-1] - g[:-1, :-1]   # down
    dc = g[:-1, 1:] - g[:-1, :-1]   # right
    nr = np.sqrt(np.sum(dr * dr, -1)) + 1e-9
    nc = np.sqrt(np.sum(dc * dc, -1)) + 1e-9
    dot = np.sum(dr * dc, -1)
    cos = dot / (nr * nc)
    loss += w_ortho * float(np.sum(cos * cos))
    # d cos / d dr = dc/(nr nc) - cos dr / nr^2 ; similarly for dc.
    gcos = 2 * w_ortho * cos
    inv_rc = (1.0 / (nr * nc))[..., None]
    g_dr = gcos[..., None] * (dc * inv_rc - cos[..., None] * dr / (nr * nr)[..., None])
    g_dc = gcos[..., None] * (dr * inv_rc - cos[..., None] * dc / (nc * nc)[..., None])
    grad[1:, :-1] += g_dr
    grad[:-1, :-1] -= g_dr + g_dc
    grad[:-1, 1:] += g_dc
    return loss, grad.ravel()


def _compiled_grid_loss(flat: np.ndarray, shape: tuple[int, int], targets: np.ndarray,
                        target_weight: np.ndarray, spacing: float, w_spacing: float,
                        w_ortho: float) -> tuple[float, np.ndarray]:
    """:func:`_grid_loss` by the compiled kernel (the same terms; sums in index order)."""
    return kernels().grid_loss(np.ascontiguousarray(flat, np.float64), shape[0], shape[1],
                               targets, target_weight, spacing, w_spacing, w_ortho)


def _fit_grid_model(grid: np.ndarray, cands: np.ndarray, tree: cKDTree, spacing: float,
                    max_snap: float, iterations: int = 2) -> np.ndarray:
    """Optimize all grid points (paper): proximity, spacing and orthogonality terms."""
    rows, cols = grid.shape[:2]
    g = grid.copy()
    # The loss is a few dozen small numpy operations: compiled, a window's corner stage
    # takes about 4 ms less (docs/benchmarks.md).
    loss = _grid_loss if kernels() is None else _compiled_grid_loss
    for _ in range(iterations):
        d, k = tree.query(g.reshape(-1, 2), k=1)
        targets = np.ascontiguousarray(cands[k].reshape(rows, cols, 2), np.float64)
        weight = (d < max_snap).astype(float).reshape(rows, cols)
        res = minimize(loss, g.ravel(), jac=True, method='L-BFGS-B',
                       args=((rows, cols), targets, weight, spacing, 0.05, 0.02),
                       options={'maxiter': 60})
        g = res.x.reshape(rows, cols, 2)
    return g


def _snap(grid: np.ndarray, cands: np.ndarray, tree: cKDTree, max_dist: float
          ) -> tuple[np.ndarray, np.ndarray]:
    """Snap grid points one-to-one to the nearest unused candidates (greedy by distance)."""
    pts = grid.reshape(-1, 2)
    k = min(4, cands.shape[0])
    dist, idx = tree.query(pts, k=k)
    dist = dist.reshape(pts.shape[0], k)
    idx = idx.reshape(pts.shape[0], k)
    out = pts.copy()
    snapped = np.zeros(pts.shape[0], bool)
    used: set[int] = set()
    pairs = sorted((float(dist[p, r]), p, int(idx[p, r])) for p in range(pts.shape[0])
                   for r in range(k) if dist[p, r] <= max_dist)
    for _, p, c in pairs:
        if snapped[p] or c in used:
            continue
        out[p] = cands[c]
        snapped[p] = True
        used.add(c)
    return out.reshape(grid.shape), snapped.reshape(grid.shape[:2])


def _detrended_cv(lengths: np.ndarray) -> np.ndarray:
    """std/mean of spacings along the last axis after removing a linear trend.

    Perspective makes spacings shrink steadily along a row and lens distortion bends
    them smoothly; what a bad grid adds is irregular. The trend is fitted per row.
    """
    n = lengths.shape[-1]
    if n < 3:
        return lengths.std(axis=-1) / lengths.mean(axis=-1)
    k = np.arange(n) - (n - 1) / 2
    slope = (lengths * k).sum(-1) / (k * k).sum()
    resid = lengths - lengths.mean(-1, keepdims=True) - slope[..., None] * k
    return np.sqrt((resid * resid).sum(-1) / (n - 2)) / lengths.mean(-1)


def spacing_stats(grid: np.ndarray, detrend: bool = True) -> tuple[float, float, float]:
    """(mean spacing, largest std/mean over rows and columns, mean |cos|) of a grid."""
    d_row = np.hypot(*np.moveaxis(np.diff(grid, axis=1), -1, 0))   # (rows, cols-1)
    d_col = np.hypot(*np.moveaxis(np.diff(grid, axis=0), -1, 0))   # (rows-1, cols)
    if detrend:
        cv_rows = _detrended_cv(d_row)
        cv_cols = _detrended_cv(d_col.T)
    else:
        cv_rows = d_row.std(axis=1) / d_row.mean(axis=1)
        cv_cols = d_col.std(axis=0) / d_col.mean(axis=0)
    dr = grid[1:, :-1] - grid[:-1, :-1]
    dc = grid[:-1, 1:] - grid[:-1, :-1]
    norms = np.hypot(*np.moveaxis(dr, -1, 0)) * np.hypot(*np.moveaxis(dc, -1, 0))
    cos = np.sum(dr * dc, -1) / norms
    spacing = 0.5 * (d_row.mean() + d_col.mean())
    return float(spacing), float(max(cv_rows.max(), cv_cols.max())), float(np.mean(np.abs(cos)))


# Samples across a symmetry disk's radius at most: on a large sensor's board (spacing of
# 60 px and more) a pixel grid would give thousands of samples per corner, and the
# antisymmetry measure does not get better for them.
_DISK_SAMPLES = 12


def _disk_offsets(radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Offsets d of one half-disk (d and -d counted once) and their Gaussian weights.

    A pixel grid, or for radii above :data:`_DISK_SAMPLES` px a grid of that many steps
    across the radius.
    """
    step = max(1.0, radius / _DISK_SAMPLES)
    r = int(np.ceil(radius / step))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1].astype(np.float64) * step
    rr = dx * dx + dy * dy
    half = (dy > 0) | ((dy == 0) & (dx > 0))
    keep = half & (rr <= radius * radius) & (rr >= step * step)
    d = np.stack([dx[keep], dy[keep]], 1)
    weight = np.exp(-rr[keep] / (2 * (0.6 * radius) ** 2))
    return d, weight


def refine_corners(image: np.ndarray, corners: np.ndarray, radius: float, *,
                   iterations: int = 10, symmetric: bool = False
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel X-junctions of a signed IWE by point antisymmetry (or of a filled
    checkerboard image by point symmetry).

    At the true motion the signed IWE approximates the derivative of the board's
    brightness along the motion. Around an X-junction c that derivative is odd:
    I(c + d) = -I(c - d), because each of the two edge lines changes polarity where it
    crosses the other. The corner is found by Gauss-Newton on
    sum_d w(d) (I(c + d) + I(c - d))^2 over a disk of the given radius. The same holds
    when ON events lag or lead OFF events (the log response of the pixels), so that
    systematic shift cancels; an outer-ring corner, the end of a line, has no such
    symmetry.

    Parameters
    ----------
    image : (H, W) float ndarray
        Smoothed signed IWE.
    corners : (K, 2) ndarray
        Initial positions, pixels.
    radius : float
        Radius of the symmetry disk, pixels (about 0.4 x the corner spacing).
    iterations : int
        Gauss-Newton iterations.
    symmetric : bool
        The image is a filled checkerboard (a flashing board's event counts): opposite
        quadrants are alike, I(c + d) = I(c - d), and the residual is I(c + d) - I(c - d)
        (a constant level cancels; the symmetry is measured around the disk's mean).

    Returns
    -------
    corners : (K, 2) float64 ndarray
        Refined positions.
    symmetry : (K,) float64 ndarray
        1 - sum w (I(c+d) + I(c-d))^2 / sum w (I(c+d)^2 + I(c-d)^2) (with ``-`` for
        ``symmetric``): near 1 for an X-junction, near 0 for a line end or noise.
    """
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2).copy()
    if not np.isfinite(radius) or radius < 1.5 or not np.all(np.isfinite(c)):
        return c, np.zeros(c.shape[0])  # nothing to refine on: report no symmetry
    # Only the part of the image the samples can reach: corners move at most a radius,
    # samples lie a radius around them, and interpolation and gradient need a pixel each.
    # (On a large sensor the board is a small part of the image.)
    margin = int(np.ceil(2 * radius)) + 3
    h, wd = image.shape
    x0 = max(0, int(np.floor(c[:, 0].min())) - margin)
    y0 = max(0, int(np.floor(c[:, 1].min())) - margin)
    x1 = min(wd, int(np.ceil(c[:, 0].max())) + margin + 1)
    y1 = min(h, int(np.ceil(c[:, 1].max())) + margin + 1)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return c, np.zeros(c.shape[0])  # all outside the image: nothing to refine on
    img = np.ascontiguousarray(image[y0:y1, x0:x1], np.float32)
    offset = np.array([x0, y0], np.float64)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
    # Image and gradient as one 3-channel image: one remap samples all three.
    stack = cv2.merge([img, gx, gy])
    d, w = _disk_offsets(radius)
    start = c.copy()

    # Both ends of every offset, d and -d, in one remap: (K, 2D) points, then split.
    both_ends = np.concatenate([d, -d]).astype(np.float32)
    n_d = d.shape[0]
    origin = offset.astype(np.float32)
    sign = -1.0 if symmetric else 1.0

    def sample(centres):
        """Bilinear samples (K, 2D, 3) at centres + d and centres - d: value, d/dx,
        d/dy. Outside the image reads 0."""
        pts = centres.astype(np.float32)[:, None, :] + (both_ends - origin)[None]
        return cv2.remap(stack, np.ascontiguousarray(pts[..., 0]),
                         np.ascontiguousarray(pts[..., 1]), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT).astype(np.float64)

    for _ in range(iterations):
        s = sample(c)
        both = s[:, :n_d] + sign * s[:, n_d:]
        res, jx, jy = both[..., 0], both[..., 1], both[..., 2]
        wjx, wjy = jx * w, jy * w
        a11 = np.einsum('kd,kd->k', wjx, jx)
        a12 = np.einsum('kd,kd->k', wjx, jy)
        a22 = np.einsum('kd,kd->k', wjy, jy)
        b1 = np.einsum('kd,kd->k', wjx, res)
        b2 = np.einsum('kd,kd->k', wjy, res)
        det = a11 * a22 - a12 * a12
        ok = det > 1e-12 * (a11 + a22) ** 2 + 1e-30
        det = np.where(ok, det, 1.0)
        step = -np.stack([(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det], 1)
        step[~ok] = 0
        norm = np.hypot(step[:, 0], step[:, 1])
        step *= np.minimum(1.0, 1.0 / np.maximum(norm, 1e-12))[:, None]
        c += step
        # Keep within the disk's reach of the start.
        off = c - start
        dist = np.hypot(off[:, 0], off[:, 1])
        far = dist > radius
        c[far] = start[far] + off[far] * (radius / dist[far])[:, None]
        if np.max(norm) < 1e-3:
            break
    s = sample(c)[..., 0]
    if symmetric:   # the level of a filled board is no symmetry: measure around it
        s = s - np.sum(w * s[:, :n_d] + w * s[:, n_d:], 1, keepdims=True) / (2 * w.sum())
    vp, vm = s[:, :n_d], s[:, n_d:]
    energy = np.sum(w * (vp * vp + vm * vm), 1)
    symmetry = 1.0 - np.sum(w * (vp + sign * vm) ** 2, 1) / np.maximum(energy, 1e-30)
    return c, symmetry


@dataclass(frozen=True)
class CurvedGrid:
    """A board's lattice seen through an unknown lens: a homography followed by one term
    of radial distortion (the division model) about the image centre.

    Without a calibration, a plain homography cannot follow a board that a strong lens
    bends (a fisheye's periphery bends a small board's rows by more than a pixel); the
    radial term can, while a corner out of place stays out of place. Lattice
    coordinates (i, j) map to pixels as p = c + s d(H (i, j)), with d the inverse of
    the division undistortion u = q / (1 + lambda |q|^2), q = (p - c) / s.

    Attributes
    ----------
    H : (3, 3) ndarray
        Lattice coordinates to undistorted pixels.
    lam : float
        Division-model coefficient (in units of the half image diagonal ``scale``).
    centre : (2,) ndarray
        Image centre, pixels.
    scale : float
        Half the image diagonal, pixels.
    """

    H: np.ndarray
    lam: float
    centre: np.ndarray
    scale: float

    def undistort(self, points: np.ndarray) -> np.ndarray:
        q = (np.asarray(points, np.float64).reshape(-1, 2) - self.centre) / self.scale
        return self.centre + self.scale * q / (1.0 + self.lam * np.sum(q * q, 1))[:, None]

    def distort(self, points: np.ndarray) -> np.ndarray:
        u = (np.asarray(points, np.float64).reshape(-1, 2) - self.centre) / self.scale
        # |q| solves lam |u| |q|^2 - |q| + |u| = 0; the root that is |u| at lam = 0.
        disc = np.maximum(1.0 - 4.0 * self.lam * np.sum(u * u, 1), 0.0)
        return self.centre + self.scale * u * (2.0 / (1.0 + np.sqrt(disc)))[:, None]

    def predict(self, lattice: np.ndarray) -> np.ndarray:
        """Pixels of lattice points (..., 2) as (i, j), shape (..., 2)."""
        shape = np.shape(lattice)
        flat = np.asarray(lattice, np.float64).reshape(-1, 1, 2)
        return self.distort(cv2.perspectiveTransform(flat, self.H).reshape(-1, 2)).reshape(shape)


def fit_curved_grid(lattice: np.ndarray, points: np.ndarray, image_size: tuple[int, int]
                    ) -> CurvedGrid | None:
    """The :class:`CurvedGrid` through lattice points (N, 2) and their pixels (N, 2), by a
    bounded search over the radial term (a homography at each); None if no homography
    fits. ``image_size`` is (width, height)."""
    src = np.asarray(lattice, np.float64).reshape(-1, 2)
    dst = np.asarray(points, np.float64).reshape(-1, 2)
    width, height = image_size
    centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    scale = 0.5 * float(np.hypot(width, height))

    fitted: dict[float, CurvedGrid | None] = {}

    def model(lam: float) -> CurvedGrid | None:
        # Each radial term's homography once: the search's answer and lambda = 0 are
        # asked for again.
        if lam not in fitted:
            grid = CurvedGrid(np.eye(3), lam, centre, scale)
            H, _ = cv2.findHomography(src, grid.undistort(dst), 0)
            fitted[lam] = None if H is None else CurvedGrid(H, lam, centre, scale)
        return fitted[lam]

    def cost(lam: float) -> float:
        grid = model(lam)
        if grid is None:
            return float('inf')
        return float(np.sum((grid.predict(src) - dst) ** 2))

    plain = model(0.0)
    if plain is None:
        return None
    plain_cost = cost(0.0)
    # Where a homography fits to a hundredth of a pixel, no lens bends the board.
    if plain_cost <= 1e-4 * len(src):
        return plain
    from scipy.optimize import minimize_scalar
    # A fisheye's edge at the half diagonal: lambda up to about 0.5 either way.
    best = minimize_scalar(cost, bounds=(-0.6, 0.6), method='bounded',
                           options={'xatol': 1e-3})
    return model(float(best.x)) if np.isfinite(best.fun) and best.fun < plain_cost else plain


def grid_lattice(rows: int, cols: int) -> np.ndarray:
    """Board coordinates of a regular (rows, cols) grid of corners, (rows, cols, 2): (i, j)
    of corner (column i, row j), in squares."""
    j, i = np.mgrid[0:rows, 0:cols]
    return np.stack([i, j], -1).astype(np.float64)


def curved_grid_residual(grid: np.ndarray, image_size: tuple[int, int],
                         lattice: np.ndarray | None = None) -> float:
    """Largest distance of a corner from the grid's best :class:`CurvedGrid`, pixels.
    ``lattice``: the corners' board coordinates, (rows, cols, 2) (a regular grid's,
    :func:`grid_lattice`, if not given)."""
    rows, cols = grid.shape[:2]
    src = (grid_lattice(rows, cols) if lattice is None else lattice).reshape(-1, 2)
    fitted = fit_curved_grid(src, grid.reshape(-1, 2), image_size)
    if fitted is None:
        return float('inf')
    return float(np.max(np.hypot(*(fitted.predict(src) - grid.reshape(-1, 2)).T)))


def homography_residual(grid: np.ndarray, lattice: np.ndarray | None = None) -> float:
    """Largest distance of a corner of a (rows, cols, 2) grid from the grid's
    least-squares homography, pixels (``lattice`` as in :func:`curved_grid_residual`)."""
    rows, cols = grid.shape[:2]
    pts = grid.reshape(-1, 2)
    src = np.ascontiguousarray(
        (grid_lattice(rows, cols) if lattice is None else lattice).reshape(-1, 2), np.float64)
    H, _ = cv2.findHomography(src, pts, 0)
    if H is None:
        return float('inf')
    proj = cv2.perspectiveTransform(src.reshape(-1, 1, 2), H).reshape(-1, 2)
    return float(np.max(np.hypot(*(proj - pts).T)))


def _grid_directions(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean step along the columns and along the rows of a (rows, cols, 2) grid, px."""
    return (np.mean(grid[:, 1:] - grid[:, :-1], axis=(0, 1)),
            np.mean(grid[1:] - grid[:-1], axis=(0, 1)))


def _initial_grid(keys: list, points: np.ndarray, symmetry: np.ndarray, window: tuple,
                  cols: int, rows: int, offset: np.ndarray, image_size: tuple[int, int],
                  min_symmetry: float) -> np.ndarray | None:
    """Every corner of the board window predicted from its X-junctions (step 4).

    ``keys`` are the lattice coordinates of the candidates, ``points`` their refined
    positions (crop coordinates) and ``symmetry`` their X-junction scores; ``window`` is
    :func:`_select_window`'s (i0, j0, transposed). The curved grid (homography and one
    radial term about the image centre, hence fitted in full-image coordinates) from the
    window's X-junctions is evaluated at every grid point. Returns the (rows, cols, 2)
    grid in crop coordinates, or None with too few X-junctions.
    """
    i0, j0, transposed = window
    ni, nj = (rows, cols) if transposed else (cols, rows)
    src, dst = [], []
    for key, p, s in zip(keys, points, symmetry):
        if i0 <= key[0] < i0 + ni and j0 <= key[1] < j0 + nj and s > min_symmetry:
            src.append(key)
            dst.append(p)
    if len(src) < max(4, 0.5 * cols * rows):
        return None
    model = fit_curved_grid(np.array(src, float), np.array(dst, float) + offset, image_size)
    if model is None:
        return None
    r_idx, c_idx = np.mgrid[0:rows, 0:cols]
    lattice = (np.stack([i0 + r_idx, j0 + c_idx], -1) if transposed else
               np.stack([i0 + c_idx, j0 + r_idx], -1))
    grid = model.predict(lattice.reshape(-1, 2).astype(np.float64)).reshape(rows, cols, 2)
    return grid - offset


def _snapped_grid(grid: np.ndarray, junctions: np.ndarray, spacing: float,
                  max_snap_fraction: float) -> tuple[np.ndarray, float] | None:
    """The paper's grid model and snapping against the X-junctions (step 5): the grid
    and the fraction of its points that snapped, or None with fewer than 4 junctions."""
    if len(junctions) < 4:
        return None
    tree = cKDTree(junctions)
    max_snap = max_snap_fraction * spacing
    grid = _fit_grid_model(grid, junctions, tree, spacing, max_snap)
    grid, snapped = _snap(grid, junctions, tree, max_snap)
    return grid, float(snapped.mean())


def _inside(points: np.ndarray, image_size: tuple[int, int], margin: float) -> bool:
    """Every point at least ``margin`` px inside a (width, height) image."""
    w, h = image_size
    return bool(np.all((points[..., 0] >= margin) & (points[..., 0] <= w - 1 - margin)
                       & (points[..., 1] >= margin) & (points[..., 1] <= h - 1 - margin)))


def order_grid(grid: np.ndarray) -> np.ndarray:
    """Re-index a (rows, cols, 2) grid: fixed handedness, first corner well defined.

    Handedness: det[col direction, row direction] > 0 in image coordinates (x right,
    y down), which is how the board's own axes appear from its front. That leaves a
    180-degree turn, resolved by pointing the column direction into x >= 0 (ties:
    y > 0), so the first corner is the board's top-left in any in-plane rotation of less
    than 90 degrees and a fixed corner otherwise.
    """
    col_dir, row_dir = _grid_directions(grid)
    if col_dir[0] * row_dir[1] - col_dir[1] * row_dir[0] < 0:
        grid = grid[:, ::-1]
        col_dir = -col_dir
    if col_dir[0] < 0 or (abs(col_dir[0]) < 1e-9 and col_dir[1] < 0):
        grid = grid[::-1, ::-1]
    return np.ascontiguousarray(grid)


def _busy_region(iwe: np.ndarray, smoothing_px: float, *, block: int = 16,
                 min_pixels: int = 200_000) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1): the part of a large IWE with mass, plus a margin; the whole IWE
    when it is small or the mass is everywhere.

    Blocks of ``block`` pixels whose |IWE| sum reaches 5 % of the 99th percentile block
    are busy; their box grows by two blocks (and a blur's reach) on every side.
    """
    h, w = iwe.shape
    if h * w < min_pixels:
        return 0, 0, w, h
    blocks = cv2.resize(np.abs(iwe.astype(np.float32)), (max(1, w // block), max(1, h // block)),
                        interpolation=cv2.INTER_AREA)
    top = float(np.percentile(blocks, 99))
    if top <= 0:
        return 0, 0, w, h
    ys, xs = np.nonzero(blocks >= 0.05 * top)
    pad = 2 * block + int(np.ceil(4 * smoothing_px))
    sx, sy = w / blocks.shape[1], h / blocks.shape[0]
    return (max(0, int(xs.min() * sx) - pad), max(0, int(ys.min() * sy) - pad),
            min(w, int((xs.max() + 1) * sx) + pad), min(h, int((ys.max() + 1) * sy) + pad))


# A partial view's block: at least this many corners along each side, and this share of
# the board's corners (fewer fix a pose poorly, and a small block of a background's
# regular texture could pass for one).
PARTIAL_MIN_SIDE = 3
PARTIAL_MIN_FRACTION = 0.25


def _largest_block(scores: dict[tuple[int, int], float], cols: int, rows: int
                   ) -> tuple[int, int, int, int] | None:
    """The largest rectangle of X-junctions (score > 0) in the lattice that fits the
    board in either orientation, (i0, j0, n_i, n_j) (ties: the highest total score), or
    None when none has :data:`PARTIAL_MIN_SIDE` corners a side and
    :data:`PARTIAL_MIN_FRACTION` of the board's."""
    table, i_min, j_min = _score_table(scores)
    ni, nj = table.shape
    junction, total = _integral(table > 0), _integral(table)
    best = None
    need = PARTIAL_MIN_FRACTION * cols * rows
    for si in range(PARTIAL_MIN_SIDE, ni + 1):
        for sj in range(PARTIAL_MIN_SIDE, nj + 1):
            fits = (si <= cols and sj <= rows) or (si <= rows and sj <= cols)
            if not fits or si * sj < need or (best is not None and si * sj < best[0]):
                continue
            full = _block_sums(junction, si, sj) >= si * sj - 0.5
            if not full.any():
                continue
            score = np.where(full, _block_sums(total, si, sj), -np.inf)
            k = np.unravel_index(np.argmax(score), score.shape)
            key = (si * sj, float(score[k]))
            if best is None or key > best[:2]:
                best = (*key, int(k[0]) + i_min, int(k[1]) + j_min, si, sj)
    return None if best is None else best[2:]


def _placed(block: BoardDetection, cols: int, rows: int) -> BoardDetection:
    """A block's detection as a partial view of the cols x rows board: its corners put
    in the board's first rows and columns (turned a quarter if it fits only so; a turn
    keeps the grid's handedness), NaN elsewhere. Where on the board the block lies is
    unknown and, for one camera's intrinsics, does not matter: each view has its own
    pose, and a block is the same plane whichever corner it is numbered from."""
    grid = block.grid
    if not (grid.shape[0] <= rows and grid.shape[1] <= cols):
        grid = np.rot90(grid)
    corners = np.full((rows, cols, 2), np.nan)
    corners[:grid.shape[0], :grid.shape[1]] = grid
    col_dir, row_dir = _grid_directions(grid)
    return replace(block, corners=corners.reshape(-1, 2), cols=cols, rows=rows,
                   col_direction=col_dir / np.hypot(*col_dir),
                   row_direction=row_dir / np.hypot(*row_dir), placed=False)


# A block is placed by the previous window's view where one place on the board (a
# quarter turn and a shift of its lattice) puts its corners within TRACK_MAX_ERROR
# spacings of the corners that view predicts, on average, and every other place is at
# least TRACK_MIN_OTHER away: a wrong place is a whole lattice step off, and a board
# turning or approaching moves its corners unequally (up to 0.8 spacings between two
# windows, simulated), which the mean over the block averages.
TRACK_MAX_ERROR = 0.35
TRACK_MIN_OTHER = 0.65


def place_by_track(corners: np.ndarray, cols: int, rows: int, previous: np.ndarray,
                   shift_px: np.ndarray) -> np.ndarray | None:
    """A partial view's block numbered by its place on the board, from the view of an
    adjacent window whose corners are placed (a whole board, or a block placed so).

    The previous view's board corners, all of them (the unseen ones by the homography
    of its seen ones), are moved by ``shift_px`` (the board's image motion between the
    two windows). Of every place of the block on the board (its lattice turned a
    quarter at a time, which keeps its handedness, and shifted), the one whose
    predicted corners are nearest on average places it, if that mean is below
    :data:`TRACK_MAX_ERROR` spacings and every other place's above
    :data:`TRACK_MIN_OTHER`.

    Parameters
    ----------
    corners : (rows * cols, 2) ndarray
        The block as :func:`detect_board` gives it (NaN where unseen), pixels.
    cols, rows : int
        The board's inner corners per row and per column.
    previous : (rows * cols, 2) ndarray
        The adjacent window's placed corners (NaN where unseen), pixels.
    shift_px : (2,) ndarray
        Image motion from the previous window's reference time to this one's, pixels.

    Returns
    -------
    (rows * cols, 2) float64 ndarray or None
        The block's corners at their IDs (NaN elsewhere), or None where it cannot be
        placed so.
    """
    previous = np.asarray(previous, np.float64).reshape(-1, 2)
    known = seen(previous)
    if known.sum() < 4:
        return None
    j, i = np.mgrid[0:rows, 0:cols]
    board = np.stack([i.ravel(), j.ravel()], axis=1).astype(np.float64)
    homography, _ = cv2.findHomography(board[known], previous[known], 0)
    if homography is None:
        return None
    predicted = cv2.perspectiveTransform(board[None], homography)[0]
    predicted[known] = previous[known]
    predicted = (predicted + np.asarray(shift_px, np.float64)).reshape(rows, cols, 2)
    block = seen_block(corners, cols, rows)
    if min(block.shape[:2]) < 2:
        return None
    spacing, _, _ = spacing_stats(block)
    errors = []                 # (mean distance, turned block, row, column)
    for turns in range(4):
        turned = np.rot90(block, turns)
        n_rows, n_cols = turned.shape[:2]
        for r in range(rows - n_rows + 1):
            for c in range(cols - n_cols + 1):
                there = predicted[r:r + n_rows, c:c + n_cols]
                errors.append((float(np.hypot(*(turned - there).transpose(2, 0, 1)).mean()),
                               turned, r, c))
    errors.sort(key=lambda e: e[0])
    if not errors or not np.isfinite(spacing):
        return None
    best, turned, r, c = errors[0]
    other = errors[1][0] if len(errors) > 1 else np.inf
    if best > TRACK_MAX_ERROR * spacing or other < TRACK_MIN_OTHER * spacing:
        return None
    out = np.full((rows, cols, 2), np.nan)
    out[r:r + turned.shape[0], c:c + turned.shape[1]] = turned
    return out.reshape(-1, 2)


def detect_board(
    iwe: np.ndarray,
    *,
    cols: int,
    rows: int,
    params: CornerParams,
) -> DetectionResult:
    """Find the inner corners of a cols x rows checkerboard on a signed IWE.

    Parameters
    ----------
    iwe : (H, W) ndarray
        Signed (polarity-weighted) IWE of one window.
    cols, rows : int
        Inner corners per row and per column.
    params : CornerParams

    Returns
    -------
    DetectionResult
        The detection, or the named reason for failing.
    """
    n_corners = cols * rows
    full_h, full_w = iwe.shape
    # On a large sensor, look only where the IWE has mass (the board; noise is sparse):
    # the crop's coordinates are shifted back at the end.
    x0, y0, x1, y1 = _busy_region(iwe, params.smoothing_px)
    offset = np.array([x0, y0], np.float64)
    image = np.ascontiguousarray(iwe[y0:y1, x0:x1], np.float32)
    smooth = cv2.GaussianBlur(image, (0, 0), params.smoothing_px)
    cands = _candidates(smooth, params.candidates_factor * n_corners, params.quality_level,
                        params.min_distance_px, params.response_smoothing_px)
    # Corners the smallest view accepted has: the board's, or a partial view's block's.
    least = (max(PARTIAL_MIN_SIDE ** 2, PARTIAL_MIN_FRACTION * n_corners) if params.partial
             else n_corners)
    if cands.shape[0] < 0.8 * least:
        return DetectionResult(None, Verdict.too_few_candidates, cands + offset)
    tree = cKDTree(cands)

    def fail(reason: str) -> DetectionResult:
        return DetectionResult(None, reason, cands + offset)
    vectors, assigned = _lattice(cands, tree, n_corners)
    if len(assigned) < 0.7 * least:
        # Line ends and points along the edges can outnumber the X-junctions (a large
        # board's squares are long enough to hold several) and then set the neighbour
        # scale at a fraction of the spacing. Once more on the candidates that are
        # X-junctions at that scale, which keeps the lattice's own points.
        junctions = _junction_candidates(smooth, cands, tree, params)
        if junctions.shape[0] >= 0.8 * least:
            cands, tree = junctions, cKDTree(junctions)
            vectors, assigned = _lattice(cands, tree, n_corners)
    if len(assigned) < 0.7 * least:
        return fail(Verdict.no_lattice)
    a, b = vectors
    lattice_spacing = float(min(np.hypot(*a), np.hypot(*b)))
    if lattice_spacing < params.min_spacing_px:
        return fail(Verdict.board_too_small)
    radius = params.symmetry_radius_fraction * lattice_spacing
    keys = list(assigned.keys())
    refined_cands, symmetry = refine_corners(smooth, cands[[assigned[k] for k in keys]], radius,
                                             iterations=4)
    # Outer-ring line ends get no credit: only X-junctions make the board window.
    scores = {k: float(s) if s > params.min_symmetry else 0.0 for k, s in zip(keys, symmetry)}

    def grid_at(window: tuple, n_cols: int, n_rows: int) -> DetectionResult:
        """Steps 4-6 on an n_cols x n_rows block of the lattice (:func:`_select_window`'s
        window): the grid predicted, snapped, checked and refined."""
        grid = _initial_grid(keys, refined_cands, symmetry, window, n_cols, n_rows, offset,
                             (full_w, full_h), params.min_symmetry)
        if grid is None:
            return fail(Verdict.board_not_found)
        spacing, _, _ = spacing_stats(grid)
        if not np.isfinite(spacing) or spacing < params.min_spacing_px:
            return fail(Verdict.board_too_small)
        snapped = _snapped_grid(grid, refined_cands[symmetry > params.min_symmetry], spacing,
                                params.max_snap_fraction)
        if snapped is None:
            return fail(Verdict.board_not_found)
        grid, snapped_fraction = snapped
        if (snapped_fraction < params.min_snapped_fraction
                or not _inside(grid + offset, (full_w, full_h), 1 + radius)):
            return fail(Verdict.grid_incomplete)
        spacing, spacing_cv, mean_cos = spacing_stats(grid, params.detrend_spacing)
        if spacing_cv > params.tau_spacing:
            return fail(Verdict.spacing_irregular)
        if mean_cos > params.tau_orthogonality:
            return fail(Verdict.not_orthogonal)
        refined, corner_symmetry = refine_corners(
            smooth, grid.reshape(-1, 2), params.symmetry_radius_fraction * spacing)
        refined = refined.reshape(n_rows, n_cols, 2)
        if np.any(corner_symmetry < params.min_symmetry):
            return fail(Verdict.grid_incomplete)
        refined = refined + offset
        residual = curved_grid_residual(refined, (full_w, full_h))
        if residual > params.max_homography_residual * spacing:
            return fail(Verdict.homography_inconsistent)
        ordered = order_grid(refined)
        col_dir, row_dir = _grid_directions(ordered)
        detection = BoardDetection(
            corners=ordered.reshape(-1, 2), cols=n_cols, rows=n_rows, spacing_px=spacing,
            spacing_cv=spacing_cv, mean_abs_cos=mean_cos, homography_residual_px=residual,
            snapped_fraction=snapped_fraction, col_direction=col_dir / np.hypot(*col_dir),
            row_direction=row_dir / np.hypot(*row_dir))
        return DetectionResult(detection, None, cands + offset)

    window = _select_window(scores, cols, rows)
    found = fail(Verdict.board_not_found) if window is None else grid_at(window, cols, rows)
    if found.ok or not params.partial or found.reason not in (Verdict.board_not_found,
                                                              Verdict.grid_incomplete):
        return found
    # The whole board is not in view (or not all of it is clear): its largest block of
    # X-junctions, checked as a board of its own, is a partial view.
    # Of the X-junctions, those the refinement's disk around them keeps inside the image.
    clear = [_inside(p + offset, (full_w, full_h), 1 + radius) for p in refined_cands]
    block = _largest_block({k: v if ok else 0.0 for (k, v), ok in zip(scores.items(), clear)},
                           cols, rows)
    if block is None:
        return found
    i0, j0, n_cols, n_rows = block
    part = grid_at((i0, j0, False), n_cols, n_rows)
    if not part.ok:
        return found
    return DetectionResult(_placed(part.detection, cols, rows), None, cands + offset)
