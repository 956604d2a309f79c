"""Pictures for the person waving the board: one processed window, and the coverage bars."""

from __future__ import annotations

import cv2
import numpy as np

from .core.corners import seen_block
from .core.iwe import normalize_to_uint8
from .core.views import Coverage

__all__ = ['draw_window', 'draw_corners', 'draw_coverage', 'display_scale']

_GREEN = (60, 200, 60)
_RED = (60, 60, 230)
_YELLOW = (0, 210, 230)
_WHITE = (255, 255, 255)


def draw_coverage(image: np.ndarray, coverage: Coverage, origin: tuple[int, int]) -> None:
    """Draw the X / Y / Size / Skew bars (as camera_calibration shows them), in place."""
    x0, y0 = origin
    for k, (name, value) in enumerate(coverage.as_dict().items()):
        y = y0 + 14 * k
        cv2.putText(image, name, (x0, y + 9), cv2.FONT_HERSHEY_PLAIN, 0.8, _WHITE, 1,
                    cv2.LINE_AA)
        cv2.rectangle(image, (x0 + 34, y), (x0 + 134, y + 9), (90, 90, 90), -1)
        colour = _GREEN if value >= 1.0 else _YELLOW
        cv2.rectangle(image, (x0 + 34, y), (x0 + 34 + int(round(100 * value)), y + 9), colour, -1)


def display_scale(width: int) -> float:
    """Scale of the drawn window for a sensor width: about 700 px wide, whatever the sensor
    (a small one enlarged twice, a 1280-wide one halved: an HD frame in bgr8 at twice its
    size would be 11 MB a message)."""
    return 2.0 if width <= 400 else (1.0 if width <= 800 else 0.5)


def draw_window(iwe: np.ndarray | None, *, shape: tuple[int, int],
                corners: np.ndarray | None, cols: int, rows: int,
                velocity_px_s: np.ndarray | None, window_s: float, reason: str | None,
                coverage: Coverage | None = None, scale: float | None = None) -> np.ndarray:
    """A window's IWE, scaled for display, with its corners, motion arrow and verdict.

    Parameters
    ----------
    iwe : (H, W) ndarray or None
        The window's IWE (None: a window rejected before one was made).
    shape : (int, int)
        (height, width) of the sensor: every drawing of a stream has the same size.
    scale : float, optional
        Display scale (default: :func:`display_scale` of the width).

    Returns
    -------
    (round(H * scale), round(W * scale), 3) uint8 ndarray
        BGR image.
    """
    height, width = shape
    scale = display_scale(width) if scale is None else scale
    if iwe is None:
        iwe = np.zeros((height, width), np.float32)
    base = cv2.cvtColor(normalize_to_uint8(iwe), cv2.COLOR_GRAY2BGR)
    size = (max(1, int(round(width * scale))), max(1, int(round(height * scale))))
    img = cv2.resize(base, size, interpolation=cv2.INTER_NEAREST if scale >= 1 else
                     cv2.INTER_AREA)
    accepted = reason is None
    if corners is not None:
        pts = draw_corners(img, corners, cols, rows, scale=scale, found=accepted)
        if not accepted:
            for p in pts:
                cv2.circle(img, (int(round(p[0])), int(round(p[1]))), 3, _YELLOW, 1,
                           cv2.LINE_AA)
    if velocity_px_s is not None:
        h, w = img.shape[:2]
        centre = np.array([w / 2, h / 2])
        tip = centre + np.asarray(velocity_px_s) * window_s * scale
        cv2.arrowedLine(img, tuple(int(v) for v in centre), tuple(int(v) for v in tip),
                        (255, 160, 0), 2, cv2.LINE_AA, tipLength=0.2)
    text = 'accepted' if accepted else reason.replace('_', ' ')
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                _GREEN if accepted else _RED, 2, cv2.LINE_AA)
    if coverage is not None:
        draw_coverage(img, coverage, (6, img.shape[0] - 62))
        cv2.putText(img, f'views {coverage.views}' + ('  READY' if coverage.ready else ''),
                    (150, img.shape[0] - 10), cv2.FONT_HERSHEY_PLAIN, 1.0, _WHITE, 1, cv2.LINE_AA)
    return img


def draw_corners(img: np.ndarray, corners: np.ndarray, cols: int, rows: int, *,
                 scale: float = 1.0, found: bool = True) -> np.ndarray:
    """Draw a view's corners on a BGR image as camera_calibration does
    (``cv2.drawChessboardCorners``), a partial view's block (:func:`seen_block`) as a
    board of its own; the image is ``scale`` times the corners' pixels. Returns the
    points drawn, (K, 2) in the image's pixels."""
    block = seen_block(corners, cols, rows)
    pts = block.reshape(-1, 2) * scale + (scale - 1) / 2.0
    cv2.drawChessboardCorners(img, (block.shape[1], block.shape[0]),
                              pts.reshape(-1, 1, 2).astype(np.float32), found)
    return pts
