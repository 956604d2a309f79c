"""Which views to keep: coverage of the image, scored as ROS's camera_calibration does.

Each detected view gets four numbers from its outer corners (image W x H):

- X = clip((mean x - sqrt(area)/2) / (W - sqrt(area))), Y likewise: where the board is;
- Size = sqrt(area / (W * H)): how much of the image it fills;
- Skew = min(1, 2 |pi/2 - angle(up_left, up_right, down_right)|): how tilted it is.

A view is kept when its (X, Y, Size, Skew) differs from every kept view by more than
``min_distance`` in L1 (camera_calibration: 0.2; ``coverage_min_distance`` here, 0.1 by
default: the focal length rests on the tilted views, and with 0.2 a moving board's sharp
windows left too few of them; docs/benchmarks.md, December 22). Unlike camera_calibration, a
view that is near a kept one but sharper replaces it, so the database ends up with the
best view of each region rather than the first. The paper's main failure is views
clustered in the image centre; these bars show the person what is missing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from .corners import BoardDetection, outer_corners, seen, seen_block
from .events import EventBatch

__all__ = ['View', 'ViewOutcome', 'ViewDatabase', 'coverage_params', 'Coverage', 'COVERAGE_RANGES',
           'HELD_POSE_TOLERANCE_PX']

# Range of each parameter that counts as full coverage (camera_calibration's values).
COVERAGE_RANGES = {'x': 0.7, 'y': 0.7, 'size': 0.4, 'skew': 0.5}


def _quad_area(quad: np.ndarray) -> float:
    a = quad[1] - quad[0]
    b = quad[2] - quad[1]
    c = quad[3] - quad[2]
    p = b + c
    q = a + b
    return abs(float(p[0] * q[1] - p[1] * q[0])) / 2.0


def _angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Angle at b of the triangle a, b, c, radians."""
    ab = a - b
    cb = c - b
    cos = float(ab @ cb) / (np.linalg.norm(ab) * np.linalg.norm(cb))
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def coverage_params(corners: np.ndarray, cols: int, rows: int, width: int, height: int
                    ) -> np.ndarray:
    """(X, Y, Size, Skew) of one view, each in [0, 1].

    Parameters
    ----------
    corners : (rows * cols, 2) ndarray
        Row-major corners, pixels (a partial view's block, NaN elsewhere: its (X, Y,
        Size, Skew) are the block's).
    cols, rows : int
        Board inner corners per row and per column.
    width, height : int
        Image size, pixels.
    """
    quad = outer_corners(corners, cols, rows)
    area = _quad_area(quad)
    border = np.sqrt(area)
    mean = seen_block(corners, cols, rows).reshape(-1, 2).mean(axis=0)
    px = min(1.0, max(0.0, (mean[0] - border / 2) / max(width - border, 1e-9)))
    py = min(1.0, max(0.0, (mean[1] - border / 2) / max(height - border, 1e-9)))
    size = np.sqrt(area / (width * height))
    skew = min(1.0, 2.0 * abs(np.pi / 2 - _angle(quad[0], quad[1], quad[2])))
    return np.array([px, py, size, skew])


class ViewOutcome(StrEnum):
    """What became of a view offered to the database."""

    added = 'added'
    replaced = 'replaced'
    merged = 'merged'
    redundant = 'redundant'


@dataclass(frozen=True)
class View:
    """One kept view of the board.

    Attributes
    ----------
    corners : (rows * cols, 2) ndarray
        Row-major corners, pixels.
    params : (4,) ndarray
        (X, Y, Size, Skew).
    sharpness_px : float
        Edge width of the view's IWE (smaller is sharper).
    t_ref_ns : int
        Reference time of the window, nanoseconds.
    window_index : int
        Index of the window it came from.
    image : (H, W) uint8 ndarray or None
        The IWE the corners were found on, for display and reports.
    events : EventBatch or None
        The events of that IWE (a compact copy), for refinement.
    velocity_px_s : (2,) ndarray or None
        The window's fitted velocity.
    t_ref : float
        Reference time in seconds, relative to ``events.t0_ns``.
    windows : int
        Windows averaged into this view (a still, flashing board's held pose).
    """

    corners: np.ndarray
    params: np.ndarray
    sharpness_px: float
    t_ref_ns: int
    window_index: int
    image: np.ndarray | None = None
    events: EventBatch | None = None
    velocity_px_s: np.ndarray | None = None
    t_ref: float = 0.0
    windows: int = 1

    @property
    def partial(self) -> bool:
        """Whether only a block of the board was seen."""
        return not bool(seen(self.corners).all())


# Mean corner displacement (px) below which a still board's window shows the same pose.
HELD_POSE_TOLERANCE_PX = 1.0


@dataclass(frozen=True)
class Coverage:
    """Progress of each coverage bar (0..1) and whether calibration can run."""

    x: float
    y: float
    size: float
    skew: float
    views: int
    ready: bool
    missing: str

    def as_dict(self) -> dict[str, float]:
        return {'x': self.x, 'y': self.y, 'size': self.size, 'skew': self.skew}


@dataclass
class ViewDatabase:
    """The views kept for calibration.

    The limits come from the configuration (``config/ibec3.yaml``; see
    :func:`ibec3_ros.core.pipeline.view_database`).

    Parameters
    ----------
    cols, rows : int
        Board inner corners.
    width, height : int
        Image size.
    min_distance : float
        L1 distance in (X, Y, Size, Skew) a new view needs from all kept views.
    min_views : int
        Fewest views calibration runs on.
    ready_views : int
        Views after which calibration is offered whatever the coverage (ROS: 40).
    max_views : int
        Largest number of views kept; once there are this many, a new pose replaces
        the kept view that is nearest to another kept one.
    """

    cols: int
    rows: int
    width: int
    height: int
    min_distance: float
    min_views: int
    ready_views: int
    max_views: int
    views: list[View] = field(default_factory=list)

    def offer(self, detection: BoardDetection, *, sharpness_px: float, t_ref_ns: int,
              window_index: int, image: np.ndarray | None = None,
              events: EventBatch | None = None, velocity_px_s: np.ndarray | None = None,
              t_ref: float = 0.0) -> str:
        """Consider a detected view; return ViewOutcome.added, 'replaced' or 'redundant'."""
        params = coverage_params(detection.corners, self.cols, self.rows, self.width,
                                 self.height)
        if events is not None:  # compact copy: a slice would keep the whole stream alive
            events = EventBatch(events.x.copy(), events.y.copy(), events.t.copy(),
                                events.p.copy(), events.t0_ns, events.width, events.height)
        view = View(detection.corners.copy(), params, float(sharpness_px), int(t_ref_ns),
                    int(window_index), image, events, velocity_px_s, float(t_ref))
        if not self.views:
            self.views.append(view)
            return ViewOutcome.added
        kept = np.array([v.params for v in self.views])
        dist = np.abs(kept - params).sum(axis=1)
        nearest = int(np.argmin(dist))
        if dist[nearest] > self.min_distance:
            if len(self.views) < self.max_views:
                self.views.append(view)
                return ViewOutcome.added
            # Full: a pose no kept view has takes the place of the kept view nearest to
            # another kept one, if that pair is closer than the new view is to all; else
            # a long session would keep only its first max_views poses.
            pairs = np.abs(kept[:, None, :] - kept[None, :, :]).sum(axis=-1)
            np.fill_diagonal(pairs, np.inf)
            crowded = int(np.argmin(pairs.min(axis=1)))
            if pairs[crowded].min() < dist[nearest]:
                self.views[crowded] = view
                return ViewOutcome.replaced
        if view.sharpness_px < 0.9 * self.views[nearest].sharpness_px:
            self.views[nearest] = view
            return ViewOutcome.replaced
        return ViewOutcome.redundant

    def offer_held_pose(self, detection: BoardDetection, *, t_ref_ns: int, window_index: int,
                        image: np.ndarray | None = None) -> str:
        """Consider a view of a still board (flashing on a screen); return ViewOutcome.merged,
        'added' or 'redundant'.

        Still windows of one pose are one view: a detection whose corners lie within
        :data:`HELD_POSE_TOLERANCE_PX` (mean, over the corners both saw) of a kept view's
        is averaged into it, which lowers the corners' noise (or, where it saw other
        corners, the one with more is kept). Any other pose is a view of its own, whatever its
        coverage distance: the person chose to hold it (only ``max_views`` limits).
        """
        corners = np.asarray(detection.corners, np.float64)
        found = seen(corners)
        for k, view in enumerate(self.views):
            if view.corners.shape != corners.shape:
                continue
            both = found & seen(view.corners)
            if not both.any() or float(np.mean(np.hypot(*(view.corners[both] - corners[both]).T))
                                       ) >= HELD_POSE_TOLERANCE_PX:
                continue
            n = view.windows
            if not np.array_equal(found, seen(view.corners)):
                # Another part of the board read at this pose (a marker board's): the view
                # is the one with more corners.
                if found.sum() > seen(view.corners).sum():
                    params = coverage_params(corners, self.cols, self.rows, self.width,
                                             self.height)
                    self.views[k] = View(corners.copy(), params, view.sharpness_px,
                                         view.t_ref_ns, view.window_index, image)
                return ViewOutcome.merged
            merged = (view.corners * n + corners) / (n + 1)
            params = coverage_params(merged, self.cols, self.rows, self.width, self.height)
            self.views[k] = View(merged, params, view.sharpness_px, view.t_ref_ns,
                                 view.window_index, view.image, windows=n + 1)
            return ViewOutcome.merged
        if len(self.views) >= self.max_views:
            return ViewOutcome.redundant
        params = coverage_params(corners, self.cols, self.rows, self.width, self.height)
        self.views.append(View(corners.copy(), params, float('nan'), int(t_ref_ns),
                               int(window_index), image))
        return ViewOutcome.added

    def clear(self) -> None:
        self.views.clear()

    @property
    def partial_views(self) -> int:
        """Views of a block of the board only."""
        return sum(v.partial for v in self.views)

    def __len__(self) -> int:
        return len(self.views)

    def coverage(self) -> Coverage:
        """Progress bars as in camera_calibration, and readiness."""
        if not self.views:
            return Coverage(0.0, 0.0, 0.0, 0.0, 0, False,
                            f'no views yet (need at least {self.min_views})')
        p = np.array([v.params for v in self.views])
        lo = p.min(axis=0)
        hi = p.max(axis=0)
        lo[2] = 0.0
        lo[3] = 0.0
        ranges = np.array([COVERAGE_RANGES[k] for k in ('x', 'y', 'size', 'skew')])
        progress = np.minimum(1.0, (hi - lo) / ranges)
        n = len(self.views)
        full = bool(np.all(progress >= 1.0))
        # A database capped below ready_views is complete when full.
        enough = min(self.ready_views, self.max_views)
        ready = n >= self.min_views and (full or n >= enough)
        missing = []
        if n < self.min_views:
            missing.append(f'{self.min_views - n} more views (have {n}, need {self.min_views})')
        if not ready and n >= self.min_views:
            names = ('X', 'Y', 'Size', 'Skew')
            short = [f'{names[k]} {progress[k]:.0%}' for k in range(4) if progress[k] < 1.0]
            missing.append('coverage ' + ', '.join(short) + f' (or {enough} views)')
            hint = []
            if progress[0] < 1.0:
                hint.append('move the board to the left and right edges')
            if progress[1] < 1.0:
                hint.append('to the top and bottom edges')
            if progress[2] < 1.0:
                hint.append('closer to the camera')
            if progress[3] < 1.0:
                hint.append('tilt it more')
            if hint:
                missing.append('; '.join(hint))
        return Coverage(float(progress[0]), float(progress[1]), float(progress[2]),
                        float(progress[3]), n, ready, '; '.join(missing))
