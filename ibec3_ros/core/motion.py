"""Motion fit by contrast maximization: one image-plane velocity per window (IBEC3 Sec. 3.2).

The velocity v (px/s) maximizes the contrast of the IWE of the window's events warped
to the window's middle (eq. 4). The objective is the paper's R1 (eq. 6, after
Stoffregen and Kleeman) or the IWE's variance.

Search, coarse to fine, so that the fit cannot lock onto a wrong local optimum
(``_PYRAMID``):

1. a grid of velocities on a 32x downsampled count image, all grid points voted in one
   ``np.bincount`` (velocities x events), over the whole allowed speed range;
2. local grids of +-4 steps at 8x and of +-2 steps at 2x downsampling around the best
   point so far (and around the previous window's velocity when that is elsewhere);
3. L-BFGS on the full-resolution objective with its analytic gradient (the chain rule
   through bilinear voting, :class:`~ibec3_ros.core.iwe.BilinearVotes`), started from
   the best grid point.

Events are subsampled (evenly, which keeps the time distribution) where it does not
cost accuracy: to a few thousand for the grids and to ``max_events`` for L-BFGS.

References
----------
.. [1] G. Gallego, H. Rebecq, D. Scaramuzza, "A Unifying Contrast Maximization
   Framework for Event Cameras", CVPR 2018. :DOI:`10.1109/CVPR.2018.00407`
.. [2] T. Stoffregen, L. Kleeman, "Event Cameras, Contrast Maximization and Reward
   Functions: An Analysis", CVPR 2019. :DOI:`10.1109/CVPR.2019.01258`
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import minimize

from ..errors import ArgumentError
from .iwe import BilinearVotes, warp_events
from .kernels import kernels

__all__ = ['MotionFit', 'MotionParams', 'PlanarFlow', 'fit_velocity', 'fit_acceleration',
           'dithered_subsample', 'acceleration_shift_px', 'refine_planar_flow', 'contrast',
           'event_bounds', 'OBJECTIVES']

OBJECTIVES = ('r1', 'variance')


@dataclass(frozen=True)
class MotionParams:
    """Options of the contrast maximization.

    No defaults here: ``config/ibec3.yaml`` is their one source
    (:func:`ibec3_ros.core.pipeline.motion_params` builds them from a configuration).

    Attributes
    ----------
    objective : {'r1', 'variance'}
        Contrast measure: R1 of eq. 6 or the IWE's variance.
    epsilon : float
        R1's constant, in (0, 1).
    sigma_px : float
        Gaussian smoothing of the IWE inside the objective, pixels.
    max_speed_px_s : float
        Largest speed the coarse grid searches, pixels per second.
    max_events : int
        Events used by the local optimizer (evenly subsampled above it).
    """

    objective: str
    epsilon: float
    sigma_px: float
    max_speed_px_s: float
    max_events: int

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ArgumentError(f'unknown objective {self.objective!r}; expected one of '
                                f'{OBJECTIVES}')
        if not 0 < self.epsilon < 1:
            raise ArgumentError(f'epsilon must be in (0, 1), got {self.epsilon}')

    @property
    def contrast_options(self) -> dict:
        """Keyword arguments of :func:`contrast`."""
        return dict(objective=self.objective, epsilon=self.epsilon, sigma_px=self.sigma_px)


@dataclass(frozen=True)
class MotionFit:
    """Result of :func:`fit_velocity`.

    Attributes
    ----------
    velocity_px_s : (2,) ndarray
        Fitted image-plane velocity (vx, vy), pixels per second.
    contrast : float
        Variance of the IWE at the fitted velocity (the optimizer's events, smoothed as in
        the objective).
    contrast_zero_motion : float
        The same at v = 0: the fit must beat it to be worth anything.
    evaluations : int
        Objective evaluations spent by the local optimizer.
    events_used : int
        Events used by the local optimizer.
    """

    velocity_px_s: np.ndarray
    contrast: float
    contrast_zero_motion: float
    evaluations: int
    events_used: int

    @property
    def speed_px_s(self) -> float:
        return float(np.hypot(*self.velocity_px_s))

    @property
    def gain(self) -> float:
        """Contrast relative to zero motion (1 means no better than not warping)."""
        if self.contrast_zero_motion <= 0:
            return float('inf') if self.contrast > 0 else 1.0
        return float(self.contrast / self.contrast_zero_motion)


def _objective(image: np.ndarray, kind: str, epsilon: float, size: int | None = None
               ) -> tuple[float, np.ndarray]:
    """Contrast of an IWE and its gradient with respect to every pixel.

    ``image`` may be a crop of the IWE holding all its non-zero pixels; ``size`` is then
    the whole IWE's pixel count (the empty pixels outside count as zeros).
    """
    outside = 0 if size is None else size - image.size
    if kind == 'r1':
        # Eq. 6: sum I^2 + sum eps^I. For a polarity-weighted IWE, I < 0 would make eps^I
        # unbounded, so the exponent is |I|: unchanged for count images, and for signed
        # ones it still rewards empty pixels, the term's purpose (eps^0 = 1 each).
        # In place: each temporary of a large sensor's IWE costs as much as the
        # arithmetic (the same operations in the same order, so the same bits).
        log_eps = np.float32(np.log(epsilon))
        expo = np.abs(image)
        expo *= log_eps
        np.exp(expo, out=expo)
        value = float(np.dot(image.ravel(), image.ravel()) + expo.sum(dtype=np.float64)
                      + outside)
        expo *= log_eps
        expo *= np.sign(image)
        grad = 2.0 * image
        grad += expo
        return value, grad
    if kind == 'variance':
        n = image.size + outside
        mean = image.sum(dtype=np.float64) / n
        centred = image - np.float32(mean)
        value = float((np.dot(centred.ravel(), centred.ravel()) + outside * mean * mean) / n)
        return value, (2.0 / n) * centred
    raise ArgumentError(f'unknown objective {kind!r}; expected one of {OBJECTIVES}')


def event_bounds(x: np.ndarray, y: np.ndarray, dt_s: np.ndarray, *, outliers: float = 0.0
                 ) -> tuple[float, ...]:
    """(x min, x max, y min, y max, dt min, dt max) of events, for :func:`contrast`.

    With ``outliers`` > 0, that fraction of the events at each end of x and of y is left
    outside the box: background noise scattered over a large sensor would otherwise make
    the box the whole sensor, and the few events outside it hardly change the contrast.
    """
    if x.shape[0] == 0:
        return (0.0,) * 6
    if outliers > 0:
        (x_lo, x_hi), (y_lo, y_hi) = (np.quantile(c, [outliers, 1 - outliers]) for c in (x, y))
    else:
        x_lo, x_hi, y_lo, y_hi = x.min(), x.max(), y.min(), y.max()
    return (float(x_lo), float(x_hi), float(y_lo), float(y_hi), float(dt_s.min()),
            float(dt_s.max()))


def _crop(bounds, v, shape, sigma_px) -> tuple[int, int, int, int]:
    """(x0, y0, rows, cols) of the padded IWE that holds every vote and, by a blur's reach
    beyond them, every pixel the objective and its gradient at the events depend on."""
    x_lo, x_hi, y_lo, y_hi, dt_lo, dt_hi = bounds
    height, width = shape
    margin = int(np.ceil(4 * sigma_px)) + 2
    sx = sorted((v[0] * dt_lo, v[0] * dt_hi))
    sy = sorted((v[1] * dt_lo, v[1] * dt_hi))
    x0 = max(0, int(np.floor(x_lo + sx[0] + 1)) - margin)
    x1 = min(width + 2, int(np.floor(x_hi + sx[1] + 1)) + 2 + margin)
    y0 = max(0, int(np.floor(y_lo + sy[0] + 1)) - margin)
    y1 = min(height + 2, int(np.floor(y_hi + sy[1] + 1)) + 2 + margin)
    return x0, y0, max(y1 - y0, 2), max(x1 - x0, 2)


def contrast(
    x: np.ndarray, y: np.ndarray, dt_s: np.ndarray, weights: np.ndarray | None,
    velocity_px_s: np.ndarray, shape: tuple[int, int], *,
    objective: str, epsilon: float, sigma_px: float, with_gradient: bool = False,
    bounds: tuple[float, ...] | None = None,
) -> float | tuple[float, np.ndarray]:
    """Contrast of the IWE for one velocity, optionally with d(contrast)/dv.

    With the compiled kernels, only the part of the IWE the events reach is computed (a
    board covers a fraction of a large sensor); the result is that of the whole IWE.

    Parameters
    ----------
    x, y : (N,) ndarray
        Event pixel coordinates.
    dt_s : (N,) ndarray
        ``t_ref - t`` per event, seconds.
    weights : (N,) ndarray or None
        Polarity (+1/-1) for the signed IWE of eq. 5, or None for counts.
    velocity_px_s : (2,) array_like
        Velocity, pixels per second.
    shape : (int, int)
        (height, width).
    objective : {'r1', 'variance'}
    epsilon : float
        The constant of R1's second term, in (0, 1).
    sigma_px : float
        Gaussian smoothing of the IWE before the objective (0 for none), pixels.
    with_gradient : bool
        Also return the gradient with respect to the velocity, (2,) ndarray.
    bounds : tuple, optional
        :func:`event_bounds` of the events (computed when not given); events whose votes
        fall outside the box it implies are left out.
    """
    v = np.asarray(velocity_px_s, dtype=float)
    fused = kernels()
    size = None
    if fused is not None:   # warp, vote and pull back in one pass each, no warped arrays
        x32, y32, dt32, w32 = (None if a is None else np.ascontiguousarray(a, np.float32)
                               for a in (x, y, dt_s, weights))
        x0, y0, rows, cols = _crop(bounds or event_bounds(x32, y32, dt32), v, shape, sigma_px)
        image = fused.votes_velocity(x32, y32, dt32, float(v[0]), float(v[1]), w32, *shape,
                                     x0, y0, rows, cols).astype(np.float32)
        size = (shape[0] + 2) * (shape[1] + 2)
    else:
        xw, yw = warp_events(x, y, dt_s, v)
        votes = BilinearVotes(xw, yw, weights, shape)
        image = votes.image().astype(np.float32)
    if sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), sigma_px, borderType=cv2.BORDER_CONSTANT)
    value, grad_image = _objective(image, objective, epsilon, size)
    if not with_gradient:
        return value
    grad_image = grad_image.astype(np.float32, copy=False)
    if sigma_px > 0:
        # The Gaussian kernel is symmetric, so blurring is its own adjoint.
        grad_image = cv2.GaussianBlur(grad_image, (0, 0), sigma_px,
                                      borderType=cv2.BORDER_CONSTANT)
    if fused is not None:
        return value, np.array(fused.pullback_velocity(x32, y32, dt32, float(v[0]),
                                                       float(v[1]), w32, grad_image, *shape,
                                                       x0, y0))
    gx, gy = votes.pullback(grad_image)
    dt = dt_s.astype(np.float32, copy=False)
    return value, np.array([float(np.dot(gx, dt)), float(np.dot(gy, dt))])


def _grid_best(xs, ys, dts, velocities, shape, scale):
    """Velocity of a grid whose downsampled count IWE has the highest sum of squares.

    ``xs``, ``ys`` (float32, offset so that warped coordinates stay positive) and ``dts``
    (float32) are shared by all levels. All grid velocities are voted at once: one
    bincount over (velocity, pixel), events warped out of the image go to an extra bin.
    """
    height, width = shape
    fused = kernels()
    if fused is not None:
        scores = fused.grid_scores(xs, ys, dts, np.ascontiguousarray(velocities[:, 0],
                                                                     np.float32),
                                   np.ascontiguousarray(velocities[:, 1], np.float32), scale,
                                   height, width)
        return velocities[int(np.argmax(scores))], scores
    hs, ws = height // scale + 1, width // scale + 1
    inv = np.float32(1.0 / scale)
    vx = velocities[:, 0].astype(np.float32)[:, None]
    vy = velocities[:, 1].astype(np.float32)[:, None]
    cx = ((xs[None, :] + vx * dts[None, :]) * inv).astype(np.intp)
    cy = ((ys[None, :] + vy * dts[None, :]) * inv).astype(np.intp)
    cx -= _GRID_OFFSET // scale
    cy -= _GRID_OFFSET // scale
    inside = (cx.view(np.uintp) < ws) & (cy.view(np.uintp) < hs)
    n_bins = velocities.shape[0] * hs * ws
    g = np.arange(velocities.shape[0], dtype=np.intp)[:, None] * (hs * ws)
    flat = np.where(inside, g + cy * ws + cx, n_bins)
    counts = np.bincount(flat.ravel(), minlength=n_bins + 1)[:n_bins].reshape(
        velocities.shape[0], hs * ws)
    scores = np.einsum('ij,ij->i', counts, counts)
    return velocities[int(np.argmax(scores))], scores


# Pixels added to grid coordinates (a multiple of every level's scale) so that events
# warped up to this far outside the image truncate like floor.
_GRID_OFFSET = 4096


# (downsampling factor, half width of the local grid in steps) of the coarse levels; the
# first level searches the whole speed range.
_PYRAMID = ((32, 0), (8, 4), (2, 2))
_PYRAMID_EVENTS = (0.4, 0.7, 1.0)


def dithered_subsample(x, y, limit: int):
    """Indices of an even subsample, and its coordinates with a fixed sub-pixel dither.

    Without the dither every event sits on a pixel centre at v = 0, which makes each
    zero velocity component a spurious local optimum of the bilinear IWE's contrast.
    The seed is fixed, so fits are repeatable.
    """
    sub = _even_subsample(x.shape[0], limit)
    xs = x[sub].astype(np.float32)
    dither = np.random.default_rng(12345).uniform(-0.5, 0.5, (2, xs.shape[0])).astype(
        np.float32)
    return sub, xs + dither[0], y[sub].astype(np.float32) + dither[1]


def _even_subsample(n: int, limit: int) -> np.ndarray | slice:
    if n <= limit:
        return slice(None)
    return np.linspace(0, n - 1, limit).astype(np.int64)


def fit_velocity(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    *,
    t_ref: float,
    shape: tuple[int, int],
    params: MotionParams,
    grid_events: int = 1500,
    initial_velocity_px_s: np.ndarray | None = None,
    signed: bool = True,
    ftol: float = 1e-6,
    local_only: bool = False,
) -> MotionFit:
    """Fit one image-plane velocity to a window of events by contrast maximization.

    Parameters
    ----------
    x, y, t, p : (N,) ndarray
        Event columns, rows, times in seconds and polarities (+1/-1, or the signed
        weights of :func:`~.iwe.balanced_polarity`), time-sorted.
    t_ref : float
        Reference time (seconds, same base as ``t``), normally the window's middle.
    shape : (int, int)
        Sensor (height, width).
    params : MotionParams
        Objective, speed range and event budget.
    grid_events : int
        Events used by each coarse grid.
    initial_velocity_px_s : (2,) array_like, optional
        Warm start (e.g. the previous window's velocity): the finer grids search around
        it too when it lies away from the coarse grid's best point.
    signed : bool
        Polarity-weighted IWE (eq. 5) in the objective.
    local_only : bool
        Skip the coarse grids and start the local optimizer at
        ``initial_velocity_px_s`` (which must be near the optimum, e.g. the fit of the
        window this part of it belongs to).

    Returns
    -------
    MotionFit
    """
    n = x.shape[0]
    kwargs = params.contrast_options
    max_speed_px_s = params.max_speed_px_s
    zero = np.zeros(2)
    if n < 10:
        return MotionFit(zero, 0.0, 0.0, 0, n)
    # t_ref - t falls as t grows, so its largest magnitude is at t's ends; only the
    # subsamples' t_ref - t are made (each level and the optimizer use a few thousand).
    ends = t_ref - t[[int(np.argmin(t)), int(np.argmax(t))]]
    half_span = max(float(np.max(np.abs(ends))), 1e-6)
    window_s = 2 * half_span

    # Coarse grids on downsampled count images. A velocity step of scale/window_s moves
    # the window's first and last events one downsampled pixel apart, so a grid of that
    # step cannot step over the optimum at that scale.
    # Coarse levels need few events: their pixels are large. Level k uses an even
    # subsample of _PYRAMID_EVENTS[k] of grid_events.
    def level_events(level):
        sub = _even_subsample(n, max(200, int(grid_events * _PYRAMID_EVENTS[level])))
        return (x[sub].astype(np.float32) + np.float32(_GRID_OFFSET),
                y[sub].astype(np.float32) + np.float32(_GRID_OFFSET),
                (t_ref - t[sub]).astype(np.float32))

    warm = None if initial_velocity_px_s is None else np.asarray(initial_velocity_px_s, float)
    if local_only and warm is not None:
        best = warm
    else:
        step = _PYRAMID[0][0] / window_s
        k = int(np.ceil(max_speed_px_s / step))
        axis = step * np.arange(-k, k + 1)
        grid = np.stack(np.meshgrid(axis, axis), -1).reshape(-1, 2)
        grid = grid[np.hypot(grid[:, 0], grid[:, 1]) <= max_speed_px_s + step]
        best, _ = _grid_best(*level_events(0), grid, shape, _PYRAMID[0][0])
        for level, (scale, half_steps) in enumerate(_PYRAMID[1:], start=1):
            step = scale / window_s
            axis = step * np.arange(-half_steps, half_steps + 1)
            local = np.stack(np.meshgrid(axis, axis), -1).reshape(-1, 2)
            near = warm is None or np.max(np.abs(warm - best)) <= half_steps * step
            centres = [best] if near else [best, warm]
            grid = np.concatenate([c + local for c in centres])
            best, _ = _grid_best(*level_events(level), grid, shape, scale)

    # 3: L-BFGS at full resolution on a subsample, velocity scaled to pixels of
    # displacement at the window's ends so that the problem is well conditioned.
    sub, xs, ys = dithered_subsample(x, y, params.max_events)
    dts = (t_ref - t[sub]).astype(np.float32)
    ws = p[sub].astype(np.float32) if signed else None
    # Noise outside the board's box is left out of the objective (0.5 % each side).
    kwargs['bounds'] = event_bounds(xs, ys, dts, outliers=0.005)
    start = best
    scale = half_span
    evaluations = 0
    ref_value = 0.0

    def fun(u):
        nonlocal evaluations, ref_value
        evaluations += 1
        value, grad = contrast(xs, ys, dts, ws, u / scale, shape, with_gradient=True, **kwargs)
        if ref_value == 0.0:  # normalize by the starting contrast, fixed from then on
            ref_value = max(abs(value), 1e-12)
        return -value / ref_value, -grad / (ref_value * scale)

    result = minimize(fun, start * scale, jac=True, method='L-BFGS-B',
                      options={'maxiter': 40, 'gtol': 1e-5, 'ftol': ftol})
    velocity = result.x / scale
    if not np.all(np.isfinite(velocity)):
        velocity = start
    # Sharpness against zero motion by the IWE's variance, whatever the objective: R1's
    # empty-pixel term would make the ratio depend on the event count.
    variance = {**kwargs, 'objective': 'variance'}
    full = contrast(xs, ys, dts, ws, velocity, shape, **variance)
    zero_value = contrast(xs, ys, dts, ws, zero, shape, **variance)
    return MotionFit(velocity_px_s=np.asarray(velocity, dtype=float), contrast=float(full),
                     contrast_zero_motion=float(zero_value), evaluations=evaluations,
                     events_used=int(xs.shape[0]))


def fit_acceleration(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    *,
    t_ref: float,
    span_s: float,
    velocity_px_s: np.ndarray,
    shape: tuple[int, int],
    params: MotionParams,
) -> np.ndarray:
    """The image acceleration within a window, from the velocities of its two halves.

    Each half (before and after ``t_ref``) gets its own velocity by the local optimizer
    of :func:`fit_velocity`, started at the window's ``velocity_px_s``; a half's velocity
    is the motion at its middle, a quarter of the span from ``t_ref``.

    Parameters
    ----------
    x, y, t, p : (N,) ndarray
        The window's events (times in seconds, time-sorted; signed weights).
    t_ref : float
        The window's middle, seconds.
    span_s : float
        The window's duration, seconds.
    velocity_px_s : (2,) ndarray
        The window's fitted velocity.
    shape : (int, int)
        Sensor (height, width).
    params : MotionParams

    Returns
    -------
    (2,) ndarray
        Acceleration, pixels per second squared.
    """
    mid = int(np.searchsorted(t, t_ref))
    quarter = 0.25 * span_s
    halves = []
    for part, centre in ((slice(0, mid), t_ref - quarter), (slice(mid, None), t_ref + quarter)):
        fit = fit_velocity(x[part], y[part], t[part], p[part], t_ref=centre, shape=shape,
                           params=params, initial_velocity_px_s=velocity_px_s,
                           local_only=True)
        halves.append(fit.velocity_px_s)
    return (halves[1] - halves[0]) / (2 * quarter)


def acceleration_shift_px(acceleration_px_s2: np.ndarray, span_s: float) -> float:
    """How far a uniform acceleration moves the features of a one-velocity IWE, pixels.

    Events spread evenly over ``span_s`` around the reference time and warped along one
    velocity pile up at the board's mean position over the span, which an acceleration
    a moves from its position at the reference time by |a| <dt^2> / 2 = |a| span^2 / 24.
    The whole board moves alike, so no reprojection error shows it, but every corner is
    off by that much.
    """
    return float(np.hypot(*acceleration_px_s2)) * span_s * span_s / 24.0


@dataclass(frozen=True)
class PlanarFlow:
    """The image motion of a moving plane seen through a pinhole camera, plus acceleration.

    In undistorted (pinhole) coordinates the instantaneous motion field of a plane is a
    quadratic polynomial with eight coefficients (Longuet-Higgins, 1984):

        u = a0 + a1 x + a2 y + a6 x^2 + a7 x y
        v = a3 + a4 x + a5 y + a6 x y + a7 y^2

    with (x, y) the position relative to ``centre_px`` divided by ``radius_px``. A
    hand-held board also accelerates; a uniform acceleration ``(a8, a9)`` (px/s^2)
    adds 1/2 a t^2 to the warp.

    Attributes
    ----------
    coefficients : (10,) ndarray
        a0..a7 in pixels per second, a8, a9 in pixels per second squared.
    centre_px : (2,) ndarray
    radius_px : float
    """

    coefficients: np.ndarray
    centre_px: np.ndarray
    radius_px: float

    @property
    def velocity_px_s(self) -> np.ndarray:
        """Flow at the centre, pixels per second."""
        return self.coefficients[[0, 3]]

    def warp(self, x: np.ndarray, y: np.ndarray, dt_s: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """Move events by ``dt_s`` (t_ref - t) along the flow at their position (float32)."""
        bx, by = _planar_basis(x, y, self.centre_px, self.radius_px)
        a = self.coefficients.astype(np.float32)
        dt = dt_s.astype(np.float32, copy=False)
        accel = np.float32(0.5) * dt * dt
        xw = x.astype(np.float32) + dt * (a[:8] @ bx) + accel * a[8]
        yw = y.astype(np.float32) + dt * (a[:8] @ by) + accel * a[9]
        return xw, yw


def _planar_basis(x, y, centre, radius):
    """Bases (8, N) of the x and y flow of a plane (see :class:`PlanarFlow`)."""
    rx = (x.astype(np.float32) - np.float32(centre[0])) / np.float32(radius)
    ry = (y.astype(np.float32) - np.float32(centre[1])) / np.float32(radius)
    one = np.ones_like(rx)
    zero = np.zeros_like(rx)
    bx = np.stack([one, rx, ry, zero, zero, zero, rx * rx, rx * ry])
    by = np.stack([zero, zero, zero, one, rx, ry, rx * ry, ry * ry])
    return bx, by


def refine_planar_flow(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    *,
    t_ref: float,
    shape: tuple[int, int],
    velocity_px_s: np.ndarray,
    centre_px: np.ndarray,
    radius_px: float,
    params: MotionParams,
    max_events: int,
    max_iterations: int = 60,
    ftol: float = 1e-6,
) -> PlanarFlow:
    """Refine one velocity into the flow of a moving plane by contrast maximization.

    Meant for undistorted coordinates, where a plane's motion field is exactly
    :class:`PlanarFlow`: a hand-held board turns, approaches and tilts, so one
    velocity blurs the corners far from the board's centre and shifts them. Starting
    from the fitted velocity (all other coefficients zero), L-BFGS maximizes the same
    contrast over the ten coefficients.

    Parameters
    ----------
    x, y : (N,) ndarray
        Event coordinates (undistorted, pixels).
    t, p : (N,) ndarray
        Times (s) and polarities (or signed weights, as for :func:`fit_velocity`).
    t_ref : float
        Reference time, seconds.
    shape : (int, int)
        (height, width) of the image the coordinates live in.
    velocity_px_s : (2,) ndarray
        Starting velocity.
    centre_px : (2,) ndarray
        Centre of the expansion (the board's centre), pixels.
    radius_px : float
        Typical distance of the board's corners from the centre, pixels.
    params : MotionParams
        Objective and its smoothing (the speed range is not used).
    max_events : int
        Events used (evenly subsampled above it).

    Returns
    -------
    PlanarFlow
    """
    sigma_px = params.sigma_px
    sub, xs, ys = dithered_subsample(x, y, max_events)
    dt = (t_ref - t[sub]).astype(np.float32)
    ws = p[sub].astype(np.float32)
    radius = max(float(radius_px), 1.0)
    half_span = max(float(np.max(np.abs(dt))), 1e-6)
    bx, by = _planar_basis(xs, ys, centre_px, radius)
    # Columns of displacement per unit coefficient, scaled so that one unit moves the
    # window's end by about one pixel: flow terms by dt, acceleration terms by dt^2 / 2.
    accel = (0.5 * dt * dt / half_span).astype(np.float32)
    zero = np.zeros_like(dt)
    dx = np.concatenate([bx * dt, accel[None], zero[None]])
    dy = np.concatenate([by * dt, zero[None], accel[None]])
    scale = np.array([half_span] * 8 + [half_span] * 2)
    ref_value = 0.0

    def fun(u):
        nonlocal ref_value
        c = (u / scale).astype(np.float32)
        xw = xs + c @ dx
        yw = ys + c @ dy
        votes = BilinearVotes(xw, yw, ws, shape)
        image = votes.image().astype(np.float32)
        if sigma_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), sigma_px, borderType=cv2.BORDER_CONSTANT)
        value, grad_image = _objective(image, params.objective, params.epsilon)
        grad_image = grad_image.astype(np.float32, copy=False)
        if sigma_px > 0:
            grad_image = cv2.GaussianBlur(grad_image, (0, 0), sigma_px,
                                          borderType=cv2.BORDER_CONSTANT)
        gx, gy = votes.pullback(grad_image)
        grad = (dx @ gx + dy @ gy).astype(np.float64) / scale
        if ref_value == 0.0:
            ref_value = max(abs(value), 1e-12)
        return -value / ref_value, -grad / ref_value

    u0 = np.zeros(10)
    u0[0], u0[3] = np.asarray(velocity_px_s, dtype=float) * half_span
    result = minimize(fun, u0, jac=True, method='L-BFGS-B',
                      options={'maxiter': max_iterations, 'gtol': 1e-6, 'ftol': ftol})
    u = result.x if np.all(np.isfinite(result.x)) and result.fun <= fun(u0)[0] else u0
    # The acceleration columns were scaled by 1 / half_span: undo it.
    coef = u / scale
    coef[8:] = coef[8:] / half_span
    return PlanarFlow(coef, np.asarray(centre_px, dtype=float), radius)
