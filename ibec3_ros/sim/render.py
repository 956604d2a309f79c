"""Rendering the scene through the camera: every pixel's exact ray onto the board plane,
the pattern box-filtered over the pixel's footprint (so edges move continuously at
sub-pixel steps), the people passing behind it."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from ..core.camera import CameraModel
from ..core.markers import black_squares, marker_cells, tag_images
from .scene import _SKIN, BoardSpec, _hand_boxes

if TYPE_CHECKING:
    from .simulate import SimulationSpec

__all__ = ['render_intensity', 'scene_rays']


def _scene_behind(spec: SimulationSpec, t: float, roi: tuple[int, int, int, int]
                  ) -> np.ndarray | float:
    """Reflectance behind the board in a pixel rectangle at time ``t``: the background,
    and the people passing (box-filtered over one pixel); a float if there are none."""
    background = spec.sensor.background
    if not spec.passers_by:
        return background
    x0, y0, x1, y1 = roi
    xs = np.arange(x0, x1, dtype=np.float32)[None, :] + np.float32(0.5)
    ys = np.arange(y0, y1, dtype=np.float32)[:, None] + np.float32(0.5)
    one = np.float32(1.0)
    scene = np.full((y1 - y0, x1 - x0), background, np.float32)
    for person in spec.passers_by:
        cover = np.zeros_like(scene)
        for a, b, c, d in person.boxes(t, spec.camera.width, spec.camera.height):
            cover = np.maximum(cover, _box_filtered_interval(xs, one, a, b)
                               * _box_filtered_interval(ys, one, c, d))
        scene = cover * np.float32(person.reflectance) + (1 - cover) * scene
    return scene


def _passer_rois(spec: SimulationSpec, t_prev: float, t_now: float
                 ) -> list[tuple[int, int, int, int]]:
    """Pixel rectangles (x0, y0, x1, y1) the people passing cover at either time."""
    W, H = spec.camera.width, spec.camera.height
    out = []
    for person in spec.passers_by:
        corners = np.array([(x, y) for a, b, c, d in person.boxes(t_prev, W, H)
                            + person.boxes(t_now, W, H) for x, y in ((a, c), (b, d))])
        roi = _event_roi(corners, np.empty((0, 2)), W, H, pad=2)
        if roi is not None:
            out.append(roi)
    return out


def _box_filtered_square_wave(u: np.ndarray, width: np.ndarray, period: float) -> np.ndarray:
    """Box filter of the +-1 square wave sign(sin(pi u / half_period)) over ``width``.

    Uses the wave's integral, a triangle wave, so the filter is exact and cheap.
    """
    inv = np.float32(1.0 / period)
    period = np.float32(period)

    def tri(x):  # distance to the nearest multiple of the period
        return np.abs(x - period * np.rint(x * inv))

    w = np.maximum(width, np.float32(1e-9))
    return (tri(u + w / 2) - tri(u - w / 2)) / w


def _box_filtered_interval(u: np.ndarray, width: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Fraction of [u - width/2, u + width/2] inside [lo, hi]."""
    w = np.maximum(width, np.float32(1e-9))
    half = w / 2
    overlap = np.minimum(u + half, np.float32(hi)) - np.maximum(u - half, np.float32(lo))
    return np.clip(overlap / w, 0.0, 1.0)


def _board_reflectance(u: np.ndarray, v: np.ndarray, wu: np.ndarray, wv: np.ndarray,
                       board: BoardSpec, background: np.ndarray | float) -> np.ndarray:
    """Box-filtered reflectance at board coordinates (u, v) with footprint (wu, wv), metres;
    ``background`` (a float or an array shaped like u) where the card is not."""
    s = board.square_size_m
    m = board.margin_m
    u0, u1, v0, v1 = board.pattern_box_m
    inside_card = (_box_filtered_interval(u, wu, u0 - m, u1 + m)
                   * _box_filtered_interval(v, wv, v0 - m, v1 + m))
    if board.aprilgrid is not None:
        paper = board.white - (board.white - board.black) * _tag_darkness(u, v, wu, wv, board)
    else:
        # Squares span [-s, cols*s] x [-s, rows*s]; corner (0, 0) is the first inner corner.
        checker = (_box_filtered_square_wave(u, wu, 2 * s)
                   * _box_filtered_square_wave(v, wv, 2 * s))
        inside_pattern = (_box_filtered_interval(u, wu, u0, u1)
                          * _box_filtered_interval(v, wv, v0, v1))
        mid = 0.5 * (board.white + board.black)
        amp = 0.5 * (board.white - board.black)
        # The (0, 0) corner has a black square at its top left: sign flips with the wave
        # (a white one on a legacy ChArUco board with an even number of rows).
        if board.charuco is not None and not black_squares(board.charuco)[0, 0]:
            amp = -amp
        paper = inside_pattern * (mid - amp * checker) + (1 - inside_pattern) * board.white
    if board.charuco is not None:
        paper = paper - (board.white - board.black) * _marker_darkness(u, v, wu, wv, board)
    scene = inside_card * paper + (1 - inside_card) * background
    if board.hand:
        hand = np.zeros_like(scene)
        for a, b, c, d in _hand_boxes(board):
            hand = np.maximum(hand, _box_filtered_interval(u, wu, a, b)
                              * _box_filtered_interval(v, wv, c, d))
        scene = hand * _SKIN + (1 - hand) * scene
    return scene


def _cell_shares(a: np.ndarray, width: np.float32, cell: np.float32, size: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Along one axis of a table of cells padded by one white cell: for footprints of
    ``width`` centred ``a`` cells from the first (unpadded) cell, the padded indices of
    the first cell each overlaps and of the next, and its shares in them."""
    half = np.minimum(np.float32(0.5) * width / cell, np.float32(0.5))
    first = np.floor(a - half)
    share0 = np.clip(first + 1 - (a - half), 0, 2 * half) / (2 * half)
    first = first.astype(np.intp) + 1
    return (np.clip(first, 0, size - 1), np.clip(first + 1, 0, size - 1), share0, 1 - share0)


@functools.lru_cache(maxsize=8)
def _marker_table(board: BoardSpec) -> np.ndarray:
    """:func:`~ibec3_ros.core.markers.marker_cells` of the board as float32, each
    marker's cells with a border of white cells around them: (rows + 1, cols + 1, n + 2,
    n + 2), so that an index clipped to it reads white beyond the marker."""
    cells = marker_cells(board.charuco).astype(np.float32)
    return np.pad(cells, ((0, 0), (0, 0), (1, 1), (1, 1)))


def _marker_darkness(u: np.ndarray, v: np.ndarray, wu: np.ndarray, wv: np.ndarray,
                     board: BoardSpec) -> np.ndarray:
    """Box-filtered share of black marker cells in each footprint, in [0, 1].

    A footprint (pixel) is taken to overlap at most two cells along each axis of the
    square it is centred in: exact while a pixel is smaller than a cell, and a blur
    already beyond what any detector reads where it is larger. Markers never reach
    their square's edge, so the neighbouring square's marker is never needed.
    """
    s = np.float32(board.square_size_m)
    table = _marker_table(board)
    n_rows, n_cols, padded = table.shape[:3]
    flat = table.ravel()
    cell = np.float32(board.marker_size_m / (padded - 2))
    offset = np.float32(0.5 * (board.square_size_m - board.marker_size_m))
    darkness = np.zeros(np.shape(u), np.float32)
    # Squares are numbered from the outer top-left one, at (-s, -s) in board coordinates;
    # only pixels whose footprint can reach a marker are worked on (about a third of the
    # board's). NaN (no ray, beyond a lens model's fold) compares False: no marker.
    su = np.floor((u + s) / s)
    sv = np.floor((v + s) / s)
    lu = u + s - su * s
    lv = v + s - sv * s
    reach = offset - 0.5 * max(float(wu), float(wv)) - cell
    near = ((su >= 0) & (su < n_cols) & (sv >= 0) & (sv < n_rows)
            & (lu > reach) & (lu < s - reach) & (lv > reach) & (lv < s - reach))
    if not near.any():
        return darkness
    su, sv, lu, lv = su[near], sv[near], lu[near], lv[near]
    base = ((sv * n_cols + su) * (padded * padded)).astype(np.intp)

    i0, i1, fu0, fu1 = _cell_shares((lu - offset) / cell, wu, cell, padded)
    j0, j1, fv0, fv1 = _cell_shares((lv - offset) / cell, wv, cell, padded)
    j0 = base + j0 * padded
    j1 = base + j1 * padded
    darkness[near] = ((flat[j0 + i0] * fu0 + flat[j0 + i1] * fu1) * fv0
                      + (flat[j1 + i0] * fu0 + flat[j1 + i1] * fu1) * fv1)
    return darkness


@functools.lru_cache(maxsize=8)
def _tag_table(board: BoardSpec) -> np.ndarray:
    """An AprilGrid's bits over its whole pattern box (:attr:`BoardSpec.pattern_box_m`,
    top row at its smallest v), black 1, as float32, with one white cell around it.

    Returns
    -------
    (n_v + 2, n_u + 2) float32 ndarray
    """
    grid = board.aprilgrid
    bits, gap = grid.bits, int(round(grid.tag_spacing * grid.bits))
    pitch = bits + gap
    table = np.zeros((grid.rows * pitch + gap, grid.cols * pitch + gap), np.float32)
    for row, line in enumerate(tag_images(grid)):
        # Tag row 0 is the bottom one (y up); the table's rows run down (v).
        top = gap + (grid.rows - 1 - row) * pitch
        for col, tag in enumerate(line):
            left = gap + col * pitch
            table[top:top + bits, left:left + bits] = tag
            for a in (top - gap, top + bits):          # the four corner squares
                for b in (left - gap, left + bits):
                    table[a:a + gap, b:b + gap] = 1.0
    return np.pad(table, 1)


def _tag_darkness(u: np.ndarray, v: np.ndarray, wu: np.ndarray, wv: np.ndarray,
                  board: BoardSpec) -> np.ndarray:
    """Box-filtered share of an AprilGrid's black bits in each footprint, in [0, 1]
    (a footprint overlapping at most two bits along each axis, as in
    :func:`_marker_darkness`)."""
    table = _tag_table(board)
    n_v, n_u = table.shape
    flat = table.ravel()
    cell = np.float32(board.square_size_m / board.aprilgrid.bits)
    u0, _, v0, _ = board.pattern_box_m
    darkness = np.zeros(np.shape(u), np.float32)
    a_u = (u - np.float32(u0)) / cell
    a_v = (v - np.float32(v0)) / cell
    near = (a_u > -1) & (a_u < n_u - 1) & (a_v > -1) & (a_v < n_v - 1)   # NaN: False
    if not near.any():
        return darkness
    i0, i1, fu0, fu1 = _cell_shares(a_u[near], wu, cell, n_u)
    j0, j1, fv0, fv1 = _cell_shares(a_v[near], wv, cell, n_v)
    j0 = j0 * n_u
    j1 = j1 * n_u
    darkness[near] = ((flat[j0 + i0] * fu0 + flat[j0 + i1] * fu1) * fv0
                      + (flat[j1 + i0] * fu0 + flat[j1 + i1] * fu1) * fv1)
    return darkness


def render_intensity(spec: SimulationSpec, R: np.ndarray, T: np.ndarray,
                     rays: np.ndarray | None = None,
                     roi: tuple[int, int, int, int] | None = None,
                     t: float = 0.0) -> np.ndarray:
    """Render the scene's reflectance for one board pose.

    Parameters
    ----------
    spec : SimulationSpec
    R, T : ndarray
        Board pose (board to camera), see :meth:`Trajectory.pose`.
    rays : (H, W, 3) ndarray, optional
        Pixel rays of ``spec.camera`` (computed if not given).
    roi : (x0, y0, x1, y1), optional
        Render only this pixel rectangle (exclusive ends).
    t : float
        Time, seconds: where the people passing behind the board are.

    Returns
    -------
    (y1 - y0, x1 - x0) float32 ndarray
        Reflectance in (0, 1].
    """
    cam = spec.camera
    if rays is None:
        rays = scene_rays(cam)
    x0, y0, x1, y1 = roi if roi is not None else (0, 0, cam.width, cam.height)
    r = rays[y0:y1, x0:x1].astype(np.float32, copy=False)
    # Ray-plane intersection in board coordinates: q = R^T r, c = R^T T.
    q = r @ R.astype(np.float32)
    c = (R.T @ T).astype(np.float32)
    qz = q[..., 2]
    valid = qz * c[2] > 1e-9
    if not valid.all():
        qz = np.where(valid, qz, np.float32(1.0))
    lam = c[2] / qz
    u = lam * q[..., 0] - c[0]
    v = lam * q[..., 1] - c[1]
    wu, wv = _footprint(u, v)
    behind = _scene_behind(spec, t, (x0, y0, x1, y1))
    refl = _board_reflectance(u, v, wu, wv, spec.board, behind)
    if not valid.all():
        refl = np.where(valid, refl, np.float32(behind) if np.isscalar(behind) else behind)
    return refl.astype(np.float32, copy=False)


def scene_rays(camera: CameraModel) -> np.ndarray:
    """The viewing ray of every pixel, (H, W, 3) float64 unit vectors, NaN where the
    model has none.

    A fitted lens polynomial may turn back in the image's outermost corners (as OpenCV
    fits of real lenses often do where their board never was); taken as the truth, no
    ray reaches the pixels beyond the fold, so they see nothing and never fire (like the
    dark corners outside a lens's image circle).
    """
    rays = camera.pixel_rays()
    valid = camera.valid_mask(step_px=1)
    if valid.all():
        return rays
    rays = rays.copy()
    rays[~valid] = np.nan
    return rays


def _footprint(u: np.ndarray, v: np.ndarray) -> tuple[np.float32, np.float32]:
    """Typical extent of one pixel in board coordinates u and v (|d/dx| + |d/dy|).

    One value per image (the median over a sparse grid) is enough: the footprint only
    sets how soft the rendered edges are, not where they are.
    """
    if u.shape[0] < 3 or u.shape[1] < 3:
        return np.float32(1e-3), np.float32(1e-3)
    su = u[::4, ::4]
    sv = v[::4, ::4]
    h = 1.0 / 4.0
    du = np.abs(np.diff(su, axis=1))[:-1, :] + np.abs(np.diff(su, axis=0))[:, :-1]
    dv = np.abs(np.diff(sv, axis=1))[:-1, :] + np.abs(np.diff(sv, axis=0))[:, :-1]
    # Pixels without a ray (beyond a lens model's fold) have no footprint.
    du, dv = du[np.isfinite(du)], dv[np.isfinite(dv)]
    if du.size == 0 or dv.size == 0:
        return np.float32(1e-3), np.float32(1e-3)
    return np.float32(np.median(du) * h), np.float32(np.median(dv) * h)


def _event_roi(a: np.ndarray, b: np.ndarray, width: int, height: int, pad: int = 3):
    pts = np.concatenate([a, b]) if a.size and b.size else (a if a.size else b)
    if pts.size == 0:
        return None
    x0 = int(np.clip(np.floor(pts[:, 0].min()) - pad, 0, width))
    x1 = int(np.clip(np.ceil(pts[:, 0].max()) + pad + 1, 0, width))
    y0 = int(np.clip(np.floor(pts[:, 1].min()) - pad, 0, height))
    y1 = int(np.clip(np.ceil(pts[:, 1].max()) + pad + 1, 0, height))
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1
