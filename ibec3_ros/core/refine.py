"""Refinement of kept views in undistorted coordinates, once a first calibration exists.

The paper's single velocity per window cannot follow a hand-held board exactly: the
board turns and approaches, and the lens compresses the motion towards the image
border, so far corners are blurred and shifted. With a first calibration, the events of
each kept view are moved into the undistorted image (:class:`~.camera.Rectifier`),
where a plane's motion is exactly the eight-parameter :class:`~.motion.PlanarFlow`
(plus the hand's acceleration). The flow is fitted by the same contrast maximization,
the IWE is rebuilt, and every corner is re-located where it was, by the same
point-antisymmetry refinement; the grid must then be one homography to within a
fraction of a pixel (an exact test in undistorted coordinates). The corners are mapped
back to sensor pixels with the same model, so errors of the first calibration do not
enter them, only its help in sharpening the image.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from .camera import Rectifier
from .corners import CornerParams, homography_residual, refine_corners, seen, seen_slices
from .events import EventBatch
from .iwe import accumulate, balanced_polarity
from .motion import MotionParams, refine_planar_flow

__all__ = ['RefinedView', 'refine_view', 'REFINE_MAX_EVENTS']

# Events of a view the planar-flow fit uses: more than a window's velocity fit, because
# ten coefficients are fitted once per view, not two per window.
REFINE_MAX_EVENTS = 20000


@dataclass(frozen=True)
class RefinedView:
    """Result of :func:`refine_view`: corners in sensor pixels, or why not."""

    corners: np.ndarray | None
    reason: str | None
    homography_residual_px: float = float('nan')
    moved_px: float = float('nan')


def _jacobian(rectifier: Rectifier, point: np.ndarray) -> np.ndarray:
    """d(canvas) / d(sensor) at a sensor point, by central differences, (2, 2)."""
    h = 0.5
    p = np.asarray(point, dtype=float)
    cols = []
    for e in np.eye(2):
        a, b = rectifier.to_canvas(np.stack([p + h * e, p - h * e]))
        cols.append((a - b) / (2 * h))
    return np.stack(cols, axis=1)


def refine_view(events: EventBatch, t_ref: float, corners: np.ndarray, cols: int, rows: int,
                velocity_px_s: np.ndarray, rectifier: Rectifier, *, motion: MotionParams,
                corner: CornerParams, max_events: int = REFINE_MAX_EVENTS,
                max_homography_residual_px: float = 0.5, max_move_fraction: float = 0.25,
                lattice: np.ndarray | None = None) -> RefinedView:
    """Re-locate a view's corners on an IWE compensated by planar flow in undistorted space.

    Parameters
    ----------
    events : EventBatch
        The events the view's IWE was made of.
    t_ref : float
        Reference time of the view, seconds (same base as ``events.t``).
    corners : (rows * cols, 2) ndarray
        Current corners, sensor pixels, row-major; a partial view's block of corners
        seen (NaN elsewhere) is refined as a board of its own.
    cols, rows : int
    velocity_px_s : (2,) ndarray
        Fitted velocity of the window in sensor pixels per second (starting point).
    rectifier : Rectifier
        Undistortion by the current calibration.
    motion : MotionParams
        Objective of the flow fit (as for the windows' velocities).
    corner : CornerParams
        Smoothing and X-junction test of the corners (as for detection).
    max_events : int
        Events the flow fit uses (evenly subsampled above it).
    lattice : (rows, cols, 2) ndarray, optional
        The corners' board coordinates, for the homography check (a regular grid's if not
        given; an AprilGrid's are not).

    Returns
    -------
    RefinedView
    """
    rows_seen, cols_seen = seen_slices(corners, cols, rows)
    block = np.asarray(corners, np.float64).reshape(rows, cols, 2)[rows_seen, cols_seen]
    if block.shape[:2] != (rows, cols):
        if not np.all(np.isfinite(block)):
            return RefinedView(None, 'grid_incomplete')
        part = refine_view(events, t_ref, block.reshape(-1, 2), block.shape[1], block.shape[0],
                           velocity_px_s, rectifier, motion=motion, corner=corner,
                           max_events=max_events,
                           max_homography_residual_px=max_homography_residual_px,
                           max_move_fraction=max_move_fraction,
                           lattice=None if lattice is None else lattice[rows_seen, cols_seen])
        if part.corners is None:
            return part
        out = np.full((rows * cols, 2), np.nan)
        out[seen(corners)] = part.corners
        return replace(part, corners=out)
    if len(events) < 100:
        return RefinedView(None, 'too_few_events')
    ux, uy = rectifier.events(events.x, events.y)
    start = rectifier.to_canvas(corners)
    if not np.all(np.isfinite(start)):
        return RefinedView(None, 'outside_model')
    # Work in a crop around the board (its events, without the scattered noise): the
    # canvas of a strong lens is much larger than the board.
    margin = 12.0
    lo = np.minimum(np.percentile(ux, 0.5), start[:, 0].min()) - margin, \
        np.minimum(np.percentile(uy, 0.5), start[:, 1].min()) - margin
    hi = np.maximum(np.percentile(ux, 99.5), start[:, 0].max()) + margin, \
        np.maximum(np.percentile(uy, 99.5), start[:, 1].max()) + margin
    x0, y0 = max(0, int(np.floor(lo[0]))), max(0, int(np.floor(lo[1])))
    x1 = min(rectifier.width, int(np.ceil(hi[0])) + 1)
    y1 = min(rectifier.height, int(np.ceil(hi[1])) + 1)
    shape = (y1 - y0, x1 - x0)
    offset = np.array([x0, y0], dtype=float)
    ux = ux - np.float32(x0)
    uy = uy - np.float32(y0)
    start = start - offset
    centre = start.mean(axis=0)
    radius = float(np.mean(np.hypot(*(start - centre).T)))
    sensor_centre = np.asarray(corners).reshape(-1, 2).mean(axis=0)
    v0 = _jacobian(rectifier, sensor_centre) @ np.asarray(velocity_px_s, dtype=float)
    weights = balanced_polarity(events.p)
    flow = refine_planar_flow(ux, uy, events.t, weights, t_ref=t_ref, shape=shape,
                              velocity_px_s=v0, centre_px=centre, radius_px=radius,
                              params=motion, max_events=max_events)
    xw, yw = flow.warp(ux, uy, t_ref - events.t)
    iwe = accumulate(xw, yw, weights, shape).astype(np.float32)
    smooth = cv2.GaussianBlur(iwe, (0, 0), corner.smoothing_px)
    grid = start.reshape(rows, cols, 2)
    spacing = 0.5 * (np.mean(np.hypot(*np.moveaxis(np.diff(grid, axis=0), -1, 0)))
                     + np.mean(np.hypot(*np.moveaxis(np.diff(grid, axis=1), -1, 0))))
    refined, symmetry = refine_corners(smooth, start, corner.symmetry_radius_fraction * spacing)
    moved = float(np.max(np.hypot(*(refined - start).T)))
    if np.any(symmetry < corner.min_symmetry):
        return RefinedView(None, 'grid_incomplete', moved_px=moved)
    if moved > max_move_fraction * spacing:
        return RefinedView(None, 'corners_moved', moved_px=moved)
    residual = homography_residual(refined.reshape(rows, cols, 2), lattice)
    if residual > max_homography_residual_px:
        return RefinedView(None, 'homography_inconsistent', residual, moved)
    return RefinedView(rectifier.to_sensor(refined + offset), None, residual, moved)
