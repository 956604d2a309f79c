"""Window quality: is an IWE sharp enough to look for corners in (IBEC3 eqs. 7-8)?

The paper's gradient energy GE = sum |grad(G_sigma * I)| (eq. 8) grows with the number
of events and with the image size, so its absolute threshold (1e6 upstream) means
nothing on another sensor or another scene. Dividing by the L1 norm of the same
smoothed IWE makes it a property of the image's shape alone:

    GE_norm = sum |grad G| / sum |G|      (1/px)

For an IWE made of lines of width w, GE_norm is about 2 / w, so its reciprocal

    edge_width_px = 2 / GE_norm

is the mean width of the IWE's lines in pixels: independent of event count, of
contrast threshold and of sensor size, and directly interpretable (at sigma = 1 the
accepted windows of the simulated DAVIS346 sequences measure 2.8-3.3 px).

Every way a window can fail is named in :data:`REJECTION_REASONS`; the pipeline counts
them.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import cv2
import numpy as np

__all__ = ['Verdict', 'WindowQuality', 'measure_quality', 'gradient_energy', 'REJECTION_REASONS',
           'REJECTION_HINTS', 'rejection_hints', 'motion_axis_angle_deg']


class Verdict(StrEnum):
    """Why a window was rejected, in the order of the checks. A ``str``: counters, JSON
    and comparisons take a verdict for its name, and a misspelt one fails at once."""

    too_few_events = 'too_few_events'
    slow_motion = 'slow_motion'
    no_motion_gain = 'no_motion_gain'
    blurry = 'blurry'
    markers_not_found = 'markers_not_found'
    too_few_candidates = 'too_few_candidates'
    no_lattice = 'no_lattice'
    board_not_found = 'board_not_found'
    board_too_small = 'board_too_small'
    grid_incomplete = 'grid_incomplete'
    spacing_irregular = 'spacing_irregular'
    not_orthogonal = 'not_orthogonal'
    homography_inconsistent = 'homography_inconsistent'
    marker_ids_inconsistent = 'marker_ids_inconsistent'
    accelerating = 'accelerating'
    motion_along_board_axis = 'motion_along_board_axis'
    not_flashing = 'not_flashing'
    low_flash_contrast = 'low_flash_contrast'


V = Verdict
# What each verdict means; the order is the order of the checks.
REJECTION_REASONS: dict[Verdict, str] = {
    V.too_few_events: 'fewer events in the window than min_events',
    V.slow_motion: 'fitted speed below min_speed_px_s (paper: 50 px/s)',
    V.no_motion_gain: 'the fitted motion is no sharper than zero motion',
    V.blurry: 'IWE lines wider than max_edge_width_px (motion not one velocity)',
    V.markers_not_found: 'ChArUco: no marker of the board read on the image integrated from '
                         'the IWE, or too few corners between the markers read',
    V.too_few_candidates: 'too few Shi-Tomasi corner candidates',
    V.no_lattice: 'candidates do not form a lattice',
    V.board_not_found: 'no cols x rows block of X-junctions in the lattice',
    V.board_too_small: 'corner spacing below min_spacing_px',
    V.grid_incomplete: 'grid points without candidates, outside the image, or not X-junctions',
    V.spacing_irregular: 'corner spacing irregular (paper: std/mean > 0.1)',
    V.not_orthogonal: 'rows and columns not orthogonal enough (mean |cos| > tau_orthogonality)',
    V.homography_inconsistent: 'corners are not one projective view of a plane',
    V.marker_ids_inconsistent: 'ChArUco: a marker read over the view is not where its '
                               'corners put its square (a misread marker, or corners a '
                               'step off)',
    V.accelerating: 'the motion changes so fast within the window that the corners are lost '
                    'on a corner span short enough for max_acceleration_shift_px',
    V.motion_along_board_axis: 'motion within max_axis_angle_deg of a board axis: one set of '
                               'edges fires no events',
    V.not_flashing: 'flashing target: the event rate is not periodic (no flash period)',
    V.low_flash_contrast: 'flashing target: toggling squares fire hardly more events than '
                          'the others (below flash_min_contrast)',
}

# What each verdict looks like ("N windows ..."), and what the person holding the board
# can do about it. Parameters by their names (node and configuration file), the command
# line's option in parentheses where it has its own.
_BOARD_SIZE = ('check the board size: board_cols x board_rows inner corners (--board '
               'COLSxROWS)')
REJECTION_HINTS: dict[Verdict, str] = {
    V.too_few_events: 'with too few events: more light or contrast on the board, or a longer '
                      'window_s',
    V.slow_motion: 'too slow: move the board faster, or set target_motion to flashing for a '
                   'static screen (--target-motion flashing)',
    V.no_motion_gain: 'no sharper with motion than without: move the board steadily, not '
                      'shaking it',
    V.blurry: 'blurred: move in one direction without turning the board, or a shorter '
              'window_s',
    V.markers_not_found: 'without the ChArUco markers read: bring the board closer, move it '
                         'steadily; check marker_size_m and aruco_dictionary (--marker, '
                         '--aruco-dict)',
    V.too_few_candidates: 'without a board in view: bring it into view, closer',
    V.no_lattice: f'without a board found: bring it closer; {_BOARD_SIZE}',
    V.board_not_found: f'without a board found: keep all of it in view; {_BOARD_SIZE}',
    V.board_too_small: 'with the board too small: bring it closer',
    V.grid_incomplete: 'with the board incomplete: keep all of it in view, fingers off the '
                       f'squares; {_BOARD_SIZE}',
    V.spacing_irregular: 'with irregular corner spacing: tilt the board less, keep it flat',
    V.not_orthogonal: 'seen too obliquely: tilt the board less',
    V.homography_inconsistent: 'with corners not of one flat board: keep it flat and its '
                               'motion steady',
    V.marker_ids_inconsistent: 'with markers not where the corners put them: check the '
                               'board\'s size and dictionary (a board of another layout?)',
    V.accelerating: 'with the board speeding up or slowing down sharply: wave it in smoother, '
                    'wider sweeps',
    V.motion_along_board_axis: 'moving along a board edge: move diagonally to its squares',
    V.not_flashing: 'without a periodic flash: make the screen flash the board (ibec3 '
                    'pattern), or set target_motion to moving for a waved board '
                    '(--target-motion moving)',
    V.low_flash_contrast: 'with a weak flash: turn the screen brightness up and the room '
                          'light down, keep the whole board on the screen',
}
del V


def rejection_hints(rejections: dict[str, int], top: int = 2, *,
                    median_events: float | None = None, window_s: float | None = None,
                    min_events: int | None = None) -> list[str]:
    """The ``top`` most frequent rejection reasons, each as its count and a hint, e.g.
    ``'218 windows too slow: move the board faster'``.

    With the windows' median event count, their duration and the event floor, a hint
    about too few events says which ``window_s`` would hold enough of them at this
    stream's rate.
    """
    ranked = sorted(((n, reason) for reason, n in rejections.items() if n > 0),
                    key=lambda item: (-item[0], item[1]))
    hints = []
    for n, reason in ranked[:top]:
        text = f'{n} window{"s" if n != 1 else ""} ' \
            f'{REJECTION_HINTS.get(reason, reason.replace("_", " "))}'
        if (reason == 'too_few_events' and median_events and window_s and min_events
                and median_events < min_events):
            longer = window_s * 1.5 * min_events / median_events
            text += (f' (the windows hold a median of {median_events:.0f} events against '
                     f'min_events {min_events}: window_s {longer:.2g} would hold enough at '
                     'this event rate; or lower min_events)')
        hints.append(text)
    return hints


@dataclass(frozen=True)
class WindowQuality:
    """Sharpness of one IWE.

    Attributes
    ----------
    gradient_energy : float
        The paper's GE (eq. 8) on the smoothed IWE, in IWE units per pixel.
    normalized_gradient_energy : float
        GE divided by the L1 norm of the smoothed IWE, 1/px.
    edge_width_px : float
        2 / normalized_gradient_energy: mean width of the IWE's lines, pixels.
    """

    gradient_energy: float
    normalized_gradient_energy: float
    edge_width_px: float


def gradient_energy(iwe: np.ndarray, *, sigma_px: float = 1.0) -> tuple[float, float]:
    """Gradient energy of eq. 8 and the L1 norm of the smoothed IWE.

    Parameters
    ----------
    iwe : (H, W) ndarray
        Image of warped events (signed or counts).
    sigma_px : float
        Standard deviation of the Gaussian of eq. 7, pixels.

    Returns
    -------
    ge : float
        sum over pixels of |grad (G_sigma * I)|.
    l1 : float
        sum over pixels of |G_sigma * I|.
    """
    g = cv2.GaussianBlur(iwe.astype(np.float32), (0, 0), sigma_px)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
    ge = float(np.sqrt(gx * gx + gy * gy).sum(dtype=np.float64))
    return ge, float(np.abs(g).sum(dtype=np.float64))


def measure_quality(iwe: np.ndarray, *, sigma_px: float = 1.0) -> WindowQuality:
    """Sharpness of an IWE, independent of event count and sensor size."""
    ge, l1 = gradient_energy(iwe, sigma_px=sigma_px)
    norm = ge / l1 if l1 > 0 else 0.0
    width = 2.0 / norm if norm > 0 else float('inf')
    return WindowQuality(ge, norm, width)


def motion_axis_angle_deg(velocity_px_s: np.ndarray, col_direction: np.ndarray,
                          row_direction: np.ndarray) -> float:
    """Smallest angle between the motion and the board's two axes in the image, degrees.

    The paper rejects motions within 10 degrees of the image axes, which assumes an
    axis-aligned board; what matters is the board's own axes: edges parallel to the
    motion fire no events, so their corners are line ends, not crossings.
    """
    v = np.asarray(velocity_px_s, dtype=float)
    speed = float(np.hypot(*v))
    if speed == 0:
        return 0.0
    angles = []
    for axis in (col_direction, row_direction):
        u = np.asarray(axis, dtype=float)
        cos = abs(float(v @ u)) / (speed * float(np.hypot(*u)))
        angles.append(np.degrees(np.arccos(min(1.0, cos))))
    return float(min(angles))
