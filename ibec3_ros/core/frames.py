"""Board corners on intensity frames (a frame camera of a rig, a DAVIS's APS): OpenCV's
sector-based checkerboard detector to find the board, its corners refined by point
symmetry, numbered as the IWE's corners are; or OpenCV's marker detectors (ChArUco,
AprilGrid)."""

from __future__ import annotations

import cv2
import numpy as np

from .corners import BoardDetection, order_grid, refine_corners, spacing_stats
from .markers import AprilGridSpec, CharucoSpec, block_corners, read_aprilgrid, read_charuco

__all__ = ['find_frame_corners', 'frame_detection', 'frame_velocities']

# OpenCV's most accurate setting: the reference the benchmarks compare with.
_OPENCV_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
# Frames whose shorter side has at least this many pixels are searched at half size:
# the search only has to find the board; the corners are refined at full size.
HALF_SIZE_SEARCH_MIN_PX = 480
# Radius of the symmetry disk, in corner spacings (chosen on the bench rig's VGA frames,
# seed 1); and the least point symmetry every corner of a kept board must show: a grid
# that took the board's outer edge for a row of corners shows none there (below 0),
# good corners 0.97 and more on those frames, 0.73 and more at 15 % of noise.
SYMMETRY_RADIUS = 0.3
MIN_FRAME_SYMMETRY = 0.5


def find_frame_corners(image: np.ndarray, cols: int, rows: int,
                       markers: CharucoSpec | AprilGridSpec | None = None, *,
                       opencv_only: bool = False) -> np.ndarray | None:
    """Corners of a board on an 8-bit grey frame, or None.

    A checkerboard must be whole. ``findChessboardCornersSB`` finds it (at half size
    on frames of :data:`HALF_SIZE_SEARCH_MIN_PX` and more), and each corner is refined
    on the full frame by point symmetry (:func:`~ibec3_ros.core.corners.refine_corners`:
    opposite quadrants of a printed corner are alike, and stay so under a motion blur);
    a board with a corner of little symmetry is refused. ``opencv_only``: OpenCV's own
    corners instead (full size, its accuracy flag), as a conventional calibration gets
    them. A board with markers (ChArUco, AprilGrid) gives its largest complete block of
    corners read (:func:`~ibec3_ros.core.markers.block_corners`).

    Returns
    -------
    (rows * cols, 2) float64 ndarray or None
        Row-major corners, pixels: a checkerboard's numbered by
        :func:`~ibec3_ros.core.corners.order_grid`, a marker board's at their IDs (NaN
        outside the block).
    """
    if isinstance(markers, CharucoSpec):
        return block_corners(read_charuco(image, markers).corners, cols, rows)
    if isinstance(markers, AprilGridSpec):
        return block_corners(read_aprilgrid(image, markers).corners, cols, rows)
    if opencv_only:
        found, corners = cv2.findChessboardCornersSB(image, (cols, rows), flags=_OPENCV_FLAGS)
        return order_grid(corners.reshape(rows, cols, 2).astype(np.float64)).reshape(-1, 2) \
            if found else None
    corners = _symmetric_corners(image, _board_search(image, cols, rows), cols, rows)
    return None if corners is None else order_grid(corners.reshape(rows, cols, 2)).reshape(-1, 2)


def _board_search(image: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """OpenCV's corners of a whole checkerboard, (K, 2) full-size pixels, or None."""
    scale = 2 if min(image.shape[:2]) >= HALF_SIZE_SEARCH_MIN_PX else 1
    small = image if scale == 1 else cv2.resize(image, None, fx=1 / scale, fy=1 / scale,
                                                interpolation=cv2.INTER_AREA)
    found, corners = cv2.findChessboardCornersSB(small, (cols, rows), flags=0)
    if not found:
        return None
    # Pixel k of the reduced frame covers full-size pixels [2k - 0.5, 2k + 1.5).
    return (corners.reshape(-1, 2).astype(np.float64) + 0.5) * scale - 0.5


def _symmetric_corners(image: np.ndarray, corners: np.ndarray | None, cols: int, rows: int
                       ) -> np.ndarray | None:
    """``corners`` refined by point symmetry on the full frame, or None where one of
    them is no X-junction (or has moved by more than a quarter of the spacing)."""
    if corners is None:
        return None
    spacing = spacing_stats(corners.reshape(rows, cols, 2), detrend=False)[0]
    refined, symmetry = refine_corners(image.astype(np.float32), corners,
                                       SYMMETRY_RADIUS * spacing, symmetric=True)
    moved = np.hypot(*(refined - corners).T)
    if np.any(symmetry < MIN_FRAME_SYMMETRY) or np.any(moved > 0.25 * spacing):
        return None
    return refined


def frame_detection(corners: np.ndarray, cols: int, rows: int) -> BoardDetection:
    """A frame's corners (:func:`find_frame_corners`) as a view's detection (the sector
    detector checks its own grid: no spacing or sharpness figures of an IWE's)."""
    return BoardDetection(corners, cols, rows, 0.0, 0.0, 0.0, 0.0, 1.0, np.zeros(2),
                          np.zeros(2))


def frame_velocities(stamps_ns: np.ndarray, corners: list[np.ndarray], *,
                     max_gap_s: float = 0.1) -> list[np.ndarray | None]:
    """Each frame's corner velocities, px/s, from the frames before and after it
    (central differences; one side at the ends of a run), or None for a frame with no
    detected neighbour within ``max_gap_s``.

    ``corners``: per frame, (K, 2) corners in one numbering (a neighbour whose numbering
    is the board turned round is matched by reversing it).

    Returns
    -------
    list of (K, 2) ndarray or None
    """
    out: list[np.ndarray | None] = []
    t = np.asarray(stamps_ns, dtype=np.int64)

    def aligned(ref, other):
        # Over the corners both frames saw (a ChArUco view's others are NaN).
        same = np.linalg.norm(other - ref, axis=1)
        turned = np.linalg.norm(other[::-1] - ref, axis=1)
        same, turned = same[np.isfinite(same)], turned[np.isfinite(turned)]
        return other[::-1] if turned.size and (not same.size
                                               or turned.mean() < same.mean()) else other
    for k, here in enumerate(corners):
        a = k - 1 if k > 0 and (t[k] - t[k - 1]) * 1e-9 <= max_gap_s else k
        b = k + 1 if k + 1 < len(corners) and (t[k + 1] - t[k]) * 1e-9 <= max_gap_s else k
        if a == b:
            out.append(None)
            continue
        ca = here if a == k else aligned(here, corners[a])
        cb = here if b == k else aligned(here, corners[b])
        out.append((cb - ca) / ((t[b] - t[a]) * 1e-9))
    return out
