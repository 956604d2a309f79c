"""A flashing checkerboard on a screen: period, accumulated image, filled-board corners.

With the camera and the screen still, nothing moves: every square that the screen
toggles fires ON events when it lights up and OFF events when it goes dark, at once,
once per flash. The signed IWE of the paper is then no line drawing (ON and OFF land
on the same pixels and cancel); the *unsigned* event count over whole flash periods is
a filled checkerboard instead, bright where the screen toggles. The stages:

1. :func:`flash_period`: the period of the event rate (its autocorrelation), and how
   periodic the rate is. A screen's refresh sweeps down the image, so only whole
   periods show every row equally.
2. :func:`flash_image`: event counts per pixel over the whole periods of a window.
3. :func:`detect_flashing_board`: the filled board found by OpenCV's
   ``findChessboardCornersSB`` on the inverted counts (toggling squares dark, the still
   screen around them bright, as a printed board's margin), upsampled so that small
   sensors give it enough pixels; corners refined by point symmetry
   (:func:`~ibec3_ros.core.corners.refine_corners`), then the flash contrast checked:
   the toggling squares must fire much more than the others (this replaces the
   sharpness check of moving boards).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .quality import Verdict
from .corners import (BoardDetection, homography_residual, order_grid, refine_corners,
                      spacing_stats)

__all__ = ['FlashPeriod', 'flash_period', 'flash_image', 'FlashDetection',
           'detect_flashing_board', 'MIN_PERIODICITY']

MIN_PERIODICITY = 0.5       # autocorrelation at the period that counts as periodic
_BIN_S = 1e-4               # rate histogram bin, seconds
UPSAMPLE_TO = 256   # OpenCV's detector wants some ten pixels per square
SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY


@dataclass(frozen=True)
class FlashPeriod:
    """Periodicity of a window's event rate.

    Attributes
    ----------
    period_s : float or None
        Period of the rate, seconds (None: no period within the search range).
    periodicity : float
        Normalized autocorrelation of the rate at that period, in [-1, 1]; a screen
        flashing a board gives about 0.9, a moving board about 0.
    """

    period_s: float | None
    periodicity: float

    @property
    def periodic(self) -> bool:
        return self.period_s is not None and self.periodicity >= MIN_PERIODICITY


def event_rate(t_s: np.ndarray, start_s: float, bin_s: float, n_bins: int) -> np.ndarray:
    """Events per bin of ``bin_s`` seconds from ``start_s``, less their mean, (n_bins,)
    float64 (events outside the bins are left out)."""
    k = ((np.asarray(t_s) - start_s) / bin_s).astype(np.int64)
    rate = np.bincount(k[(k >= 0) & (k < n_bins)], minlength=n_bins).astype(np.float64)
    return rate - rate.mean()


def flash_period(t_s: np.ndarray, start_s: float, stop_s: float, *,
                 min_period_s: float = 4e-3, max_period_s: float = 0.25) -> FlashPeriod:
    """Period of the event rate in [start_s, stop_s), from its autocorrelation.

    The rate is binned at 0.1 ms; the first autocorrelation peak after the rate has
    decorrelated (its first zero crossing), at a lag of at most half the span (two
    periods seen) and at least 0.8 times as high as the highest, is the period. Where
    ON and OFF bursts look alike in the rate, that is half the screen's on/off cycle,
    which is as good for accumulating whole periods. It is refined on the highest
    multiple of it in the span, with a parabola through the peak, so that the error is
    a fraction of a bin divided by that multiple.

    Parameters
    ----------
    t_s : (N,) float ndarray
        Sorted event times, seconds.
    start_s, stop_s : float
        Span analysed, seconds.
    min_period_s, max_period_s : float
        Periods searched, seconds (a 250 Hz screen to 4 Hz).
    """
    n_bins = int((stop_s - start_s) / _BIN_S)
    if n_bins < 8 or len(t_s) < 16:
        return FlashPeriod(None, 0.0)
    rate = event_rate(t_s, start_s, _BIN_S, n_bins)
    size = 1 << int(np.ceil(np.log2(2 * n_bins)))
    spectrum = np.fft.rfft(rate, size)
    ac = np.fft.irfft(spectrum * np.conj(spectrum), size)[:n_bins]
    if ac[0] <= 0:
        return FlashPeriod(None, 0.0)
    # Unbiased and normalized: each lag's sum over its overlap, over the zero-lag one.
    ac = ac / (ac[0] * (n_bins - np.arange(n_bins)) / n_bins)
    lo = max(1, int(min_period_s / _BIN_S))
    hi = min(n_bins // 2, int(max_period_s / _BIN_S))
    below = np.flatnonzero(ac[:hi + 1] < 0)
    if hi <= lo or not below.size:
        return FlashPeriod(None, 0.0)
    lo = max(lo, int(below[0]))
    if hi <= lo:
        return FlashPeriod(None, 0.0)
    # The first peak nearly as high as the highest: the others are its multiples (and
    # the unbiased estimate does not favour shorter lags).
    part = ac[lo:hi + 1]
    peaks = np.flatnonzero((part[1:-1] >= part[:-2]) & (part[1:-1] >= part[2:])) + 1
    if not peaks.size:
        peaks = np.array([int(np.argmax(part))])
    best = float(part[peaks].max())
    lag = lo + int(peaks[np.argmax(part[peaks] >= 0.8 * best)])
    periodicity = float(ac[lag])
    # The highest multiple whose overlap still spans a period.
    multiple = max(1, (n_bins - lag) // lag)
    centre = multiple * lag
    window = max(2, lag // 4)
    a, b = max(1, centre - window), min(n_bins - 2, centre + window)
    peak = a + int(np.argmax(ac[a:b + 1]))
    y0, y1, y2 = ac[peak - 1], ac[peak], ac[peak + 1]
    curvature = y0 - 2 * y1 + y2
    shift = 0.5 * (y0 - y2) / curvature if curvature < 0 else 0.0
    period_s = (peak + float(np.clip(shift, -0.5, 0.5))) * _BIN_S / multiple
    return FlashPeriod(period_s, periodicity)


def flash_image(x: np.ndarray, y: np.ndarray, t_s: np.ndarray, start_s: float,
                period_s: float, n_periods: int, shape: tuple[int, int]) -> np.ndarray:
    """Events per pixel over ``n_periods`` whole periods from ``start_s``.

    Returns
    -------
    (H, W) float32 ndarray
    """
    h, w = shape
    lo, hi = np.searchsorted(t_s, [start_s, start_s + n_periods * period_s])
    idx = y[lo:hi].astype(np.int64) * w + x[lo:hi]
    return np.bincount(idx, minlength=h * w).reshape(h, w).astype(np.float32)


@dataclass(frozen=True)
class FlashDetection:
    """A filled board found on a flash image.

    Attributes
    ----------
    detection : BoardDetection or None
    reason : str or None
        Why there is none (a key of :data:`~ibec3_ros.core.quality.REJECTION_REASONS`).
    contrast : float
        (toggling - still) / toggling of the squares' median counts, in [0, 1] (nan
        without a board).
    image : (H, W) uint8 ndarray
        The counts shown as a printed board: toggling squares dark.
    """

    detection: BoardDetection | None
    reason: str | None
    contrast: float
    image: np.ndarray


def _as_print(counts: np.ndarray) -> np.ndarray:
    """Counts as an 8-bit picture of a printed board: many events dark, none white."""
    hi = float(np.percentile(counts, 99))
    if hi <= 0:
        return np.full(counts.shape, 255, np.uint8)
    return (255.0 * (1.0 - np.clip(counts / hi, 0.0, 1.0))).astype(np.uint8)


def _square_contrast(counts: np.ndarray, grid: np.ndarray) -> float:
    """Flash contrast from the centres of the inner squares (between four corners)."""
    centres = 0.25 * (grid[:-1, :-1] + grid[1:, :-1] + grid[:-1, 1:] + grid[1:, 1:])
    h, w = counts.shape
    xi = np.clip(np.rint(centres[..., 0]).astype(int), 0, w - 1)
    yi = np.clip(np.rint(centres[..., 1]).astype(int), 0, h - 1)
    smooth = cv2.blur(counts, (3, 3))
    values = smooth[yi, xi]
    parity = np.add.outer(np.arange(values.shape[0]), np.arange(values.shape[1])) % 2 == 0
    a, b = float(np.median(values[parity])), float(np.median(values[~parity]))
    bright, dark = max(a, b), min(a, b)
    return (bright - dark) / bright if bright > 0 else 0.0


def detect_flashing_board(counts: np.ndarray, cols: int, rows: int, *,
                          min_contrast: float, refine: bool) -> FlashDetection:
    """Find a filled checkerboard of ``cols`` x ``rows`` inner corners in a flash image.

    Parameters
    ----------
    counts : (H, W) float ndarray
        Events per pixel over whole flash periods (:func:`flash_image`).
    cols, rows : int
        Inner corners per row and per column.
    min_contrast : float
        Smallest flash contrast accepted (``flash_min_contrast``).
    refine : bool
        Refine OpenCV's corners by point symmetry of the smoothed counts.
    """
    counts = np.asarray(counts, np.float32)
    picture = _as_print(counts)
    h, w = counts.shape
    up = max(1, int(np.ceil(UPSAMPLE_TO / max(h, w))))
    big = cv2.resize(picture, None, fx=up, fy=up, interpolation=cv2.INTER_CUBIC) \
        if up > 1 else picture
    found, corners = cv2.findChessboardCornersSB(
        big, (cols, rows), flags=SB_FLAGS)
    if not found or corners is None:
        return FlashDetection(None, Verdict.board_not_found, float('nan'), picture)
    # Pixel centres: pixel k of the original covers [k - 0.5, k + 0.5).
    pts = (corners.reshape(-1, 2).astype(np.float64) + 0.5) / up - 0.5
    grid = pts.reshape(rows, cols, 2)
    spacing = spacing_stats(grid, detrend=False)[0]
    if refine and spacing >= 4.0:
        smooth = cv2.GaussianBlur(counts, (0, 0), 0.7)
        refined, symmetry = refine_corners(smooth, pts, 0.4 * spacing, symmetric=True)
        moved = np.hypot(*(refined - pts).T)
        # Keep OpenCV's corner where the symmetry fit wandered (occlusion, screen edge).
        keep = (symmetry > 0.5) & (moved < 0.25 * spacing)
        pts = np.where(keep[:, None], refined, pts)
        grid = pts.reshape(rows, cols, 2)
    contrast = _square_contrast(counts, grid)
    if contrast < min_contrast:
        return FlashDetection(None, Verdict.low_flash_contrast, contrast, picture)
    ordered = order_grid(grid)
    col_dir = np.mean(ordered[:, 1:] - ordered[:, :-1], axis=(0, 1))
    row_dir = np.mean(ordered[1:] - ordered[:-1], axis=(0, 1))
    spacing, spacing_cv, mean_cos = spacing_stats(ordered, detrend=False)
    detection = BoardDetection(
        corners=ordered.reshape(-1, 2), cols=cols, rows=rows, spacing_px=spacing,
        spacing_cv=spacing_cv, mean_abs_cos=mean_cos,
        homography_residual_px=homography_residual(ordered), snapped_fraction=1.0,
        col_direction=col_dir / np.hypot(*col_dir), row_direction=row_dir / np.hypot(*row_dir))
    return FlashDetection(detection, None, contrast, picture)
