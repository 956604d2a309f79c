"""Board corners on intensity frames (a frame camera of a rig, a DAVIS's APS): OpenCV's
sector-based checkerboard detector, numbered as the IWE's corners are, or its marker
detectors (ChArUco, AprilGrid)."""

from __future__ import annotations

import cv2
import numpy as np

from .corners import BoardDetection, order_grid
from .markers import AprilGridSpec, CharucoSpec, block_corners, read_aprilgrid, read_charuco

__all__ = ['find_frame_corners', 'frame_detection', 'frame_velocities']

_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY


def find_frame_corners(image: np.ndarray, cols: int, rows: int,
                       markers: CharucoSpec | AprilGridSpec | None = None
                       ) -> np.ndarray | None:
    """Corners of a board on an 8-bit grey frame, or None.

    A checkerboard must be whole; a board with markers (ChArUco, AprilGrid) gives its
    largest complete block of corners read (:func:`~ibec3_ros.core.markers.block_corners`).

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
    found, corners = cv2.findChessboardCornersSB(image, (cols, rows), flags=_FLAGS)
    if not found:
        return None
    grid = order_grid(corners.reshape(rows, cols, 2).astype(np.float64))
    return grid.reshape(-1, 2)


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
