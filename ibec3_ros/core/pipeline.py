"""The IBEC3 pipeline of Fig. 2, window by window, and a calibration session around it.

:func:`process_window` takes one window of events through motion fit, IWE, quality
checks and corner detection and says what happened (accepted, or the named reason it
was rejected). A still board flashing on a screen takes the stages of
:mod:`.flashing` instead (``target_motion``: flashing, or auto and a still target with
a periodic event rate). :class:`CalibrationSession` keeps the views that add coverage, counts
every outcome, and calibrates on request. The node and the command line both drive a
session; neither contains pipeline logic of its own.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field, replace
import logging
import threading
import time
from typing import Callable

import cv2
import numpy as np

from ..config import Ibec3Config
from ..errors import ArgumentError, CalibrationError
from .calibration import CalibrationResult, calibrate
from .camera import Rectifier
from .corners import (BoardDetection, CornerParams, detect_board,
                      place_by_track, refine_corners, seen, warn_if_square)
from .events import EventBatch, EventWindow, find_bursts
from .flashing import FlashPeriod, detect_flashing_board, flash_image, flash_period
from .flicker import FlickerFilter, find_flicker
from .iwe import balanced_polarity, compute_iwe, normalize_to_uint8
from .markers import detect_marker_board, marker_radius_fraction
from .motion import (MotionFit, MotionParams, acceleration_shift_px, fit_acceleration,
                     fit_velocity)
from .quality import Verdict, WindowQuality, measure_quality, motion_axis_angle_deg
from .refine import refine_view
from .views import Coverage, ViewDatabase, ViewOutcome

__all__ = ['WindowResult', 'MotionSample', 'process_window', 'CalibrationSession', 'corner_params',
           'motion_params', 'view_database']

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class WindowResult:
    """What happened to one window.

    Attributes
    ----------
    index : int
        Window number in its stream.
    t_ref_ns : int
        Reference time (middle) of the window, nanoseconds.
    n_events : int
    motion : MotionFit or None
    quality : WindowQuality or None
    detection : BoardDetection or None
        Present when the board was found (even if a later check rejected the window).
    reason : Verdict or None
        Rejection reason (:class:`~ibec3_ros.core.quality.Verdict`), or None when
        accepted.
    iwe : (H, W) float32 ndarray or None
        Signed IWE at the fitted motion; for a flashing target, the event counts over
        whole flash periods.
    corner_events : EventBatch or None
        The events the IWE was made of (the window's central part).
    t_ref : float
        Reference time in seconds relative to ``corner_events.t0_ns``.
    axis_angle_deg : float or None
        Angle between the motion and the nearest board axis, degrees.
    timings_ms : dict[str, float]
        Time spent per stage, milliseconds.
    target : str
        'moving' or 'flashing': which stages the window went through.
    flash : FlashPeriod or None
        Period and periodicity of the event rate (flashing stages only).
    flash_contrast : float or None
        Flash contrast of the detected board (flashing stages only).
    flicker_hz : float or None
        Frequency of the light's flicker found in the window, Hz (see :mod:`.flicker`).
    flicker_removed : int
        Events removed from the window as flicker (``n_events`` counts them).
    leading_events : bool
        Accepted on a second try with the leading event of each burst only
        (``burst_retry_gap_s``).
    burst_spread_px : float or None
        How far a pixel's burst of events trails its edge: the median burst duration
        times the fitted speed, pixels (computed for the windows the retry was
        considered for).
    """

    index: int
    t_ref_ns: int
    n_events: int
    motion: MotionFit | None = None
    quality: WindowQuality | None = None
    detection: BoardDetection | None = None
    reason: Verdict | None = None
    iwe: np.ndarray | None = None
    axis_angle_deg: float | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    corner_events: EventBatch | None = None
    t_ref: float = 0.0
    target: str = 'moving'
    flash: FlashPeriod | None = None
    flash_contrast: float | None = None
    flicker_hz: float | None = None
    flicker_removed: int = 0
    leading_events: bool = False
    burst_spread_px: float | None = None

    @property
    def accepted(self) -> bool:
        return self.reason is None


def corner_params(config: Ibec3Config) -> CornerParams:
    """Corner detector options from the configuration (on a ChArUco board or an
    AprilGrid, the refinement's disk kept off the markers, :func:`marker_radius_fraction`)."""
    params = CornerParams(quality_level=config.corner_quality_level,
                          max_snap_fraction=config.max_snap_fraction,
                          tau_spacing=config.tau_spacing,
                          tau_orthogonality=config.tau_orthogonality,
                          max_homography_residual=config.max_homography_residual,
                          partial=config.partial_boards)
    if config.marker_board is None:
        return params
    return replace(params, symmetry_radius_fraction=marker_radius_fraction(
        config.marker_board, params.symmetry_radius_fraction))


def motion_params(config: Ibec3Config) -> MotionParams:
    """Contrast maximization options from the configuration."""
    return MotionParams(objective=config.objective, epsilon=config.r1_epsilon,
                        sigma_px=config.objective_sigma_px,
                        max_speed_px_s=config.max_speed_px_s, max_events=config.max_fit_events)


def coverage_rules(config: Ibec3Config) -> dict:
    """The configuration's rules for keeping views (:class:`ViewDatabase` options)."""
    return dict(min_distance=config.coverage_min_distance, min_views=config.min_views,
                ready_views=config.ready_views, max_views=config.max_views)


def calibration_options(config: Ibec3Config) -> dict:
    """The configuration's options of :func:`~.calibration.calibrate`."""
    return dict(model=config.distortion_model, fix_k3=config.fix_k3,
                outlier_mads=config.outlier_mads)


def view_database(config: Ibec3Config, width: int, height: int) -> ViewDatabase:
    """An empty view database with the configuration's coverage rules."""
    return ViewDatabase(*config.corner_grid, width, height,
                        **coverage_rules(config))


# Verdicts of the lattice and sharpness stages a window is tried again for on its leading
# events (see process_window).
RETRY_REASONS = frozenset({Verdict.blurry, Verdict.too_few_candidates, Verdict.no_lattice,
                           Verdict.grid_incomplete, Verdict.spacing_irregular,
                           Verdict.homography_inconsistent})
# Bursts that trail their edge by less than this (pixels) leave the leading events nothing
# to sharpen. An ideal pixel's burst lasts while the edge crosses it (simulated DAVIS346:
# 0.56-0.65 px, 10th-90th percentile of windows); a lit room's photoreceptor lag spreads
# it over 1.1-2.7 px, dim light's over 3-9 px. The retry on windows that do not need it
# accepted views biased by up to 0.35 % in focal length (a fast-waved board, ideal sensor).
MIN_BURST_SPREAD_PX = 1.0
# Verdicts the moving stages give only once a lattice of the board's size was found on a
# sharp IWE: the events are a moving board's, and a periodic event rate is its squares
# passing by (motion along a board axis makes it so), not a screen flashing. Such windows
# skip the flashing stages (findChessboardCornersSB on a flash image costs ~0.3 s where
# it fails). Chosen on the tuning half of the real flashing recordings: every window the
# flashing stages accepted there was rejected by the moving stages as blurry,
# no_motion_gain, slow_motion or too_few_candidates.
MOVING_BOARD_SEEN = frozenset({Verdict.grid_incomplete, Verdict.spacing_irregular,
                               Verdict.not_orthogonal, Verdict.homography_inconsistent,
                               Verdict.accelerating, Verdict.motion_along_board_axis})


@dataclass(frozen=True)
class MotionSample:
    """The fitted velocity of a window whose IWE was sharp, and when (for the acceleration
    between two windows)."""

    velocity_px_s: np.ndarray
    t_ref_ns: int


def process_window(window: EventWindow, config: Ibec3Config, *,
                   previous_velocity_px_s: np.ndarray | None = None,
                   previous_sharp: MotionSample | None = None) -> WindowResult:
    """Run one window through the IBEC3 stages (or the flashing-target ones).

    With ``target_motion`` auto, a window that the motion stages reject as still
    (slow_motion, no_motion_gain) and whose event rate is periodic goes through the
    flashing stages; their verdict stands then. Any other window the motion stages reject
    before a board's lattice was found on a sharp IWE (not :data:`MOVING_BOARD_SEEN`)
    goes through the flashing stages too if its event rate is periodic, and takes their
    verdict if they accept it (a flashing screen's windows are often given a spurious
    speed and called blurry). Lamp flicker is removed first (``flicker_filter``). A moving
    window whose lattice or sharpness checks fail (:data:`RETRY_REASONS`) is tried once
    more on the leading event of each pixel's bursts (:func:`~.events.find_bursts`,
    ``burst_retry_gap_s``) when its bursts trail their edges by more than
    :data:`MIN_BURST_SPREAD_PX`: a lagging photoreceptor smears an edge's later events
    behind it, which costs small squares their lattice; the retry's verdict stands only
    if it accepts.

    The event floor and the speed limits are the configuration's for a 346x260 sensor,
    scaled to the window's (:meth:`~ibec3_ros.config.Ibec3Config.for_sensor`).

    Parameters
    ----------
    window : EventWindow
    config : Ibec3Config
    previous_velocity_px_s : (2,) ndarray, optional
        Velocity of the previous window, a warm start for the motion fit.
    previous_sharp : MotionSample, optional
        The latest earlier window with a sharp IWE: within two window lengths, the
        acceleration is the change of velocity since it (else the window's halves are
        fitted for it).

    Returns
    -------
    WindowResult
    """
    n = len(window.events)
    config = config.for_sensor(window.events.width, window.events.height)
    received = window
    window, stride = _thinned(window, config.max_window_events)
    flicker = FlickerFilter(None)
    timings: dict[str, float] = {}
    if n >= config.min_events and config.flicker_filter == 'auto':
        t0 = time.perf_counter()
        ev = window.events
        flicker = find_flicker(ev.t, ev.p)
        if flicker.flicker is not None:
            window = replace(window, events=ev.select(~flicker.flicker))
        timings['flicker'] = 1e3 * (time.perf_counter() - t0)
    result = _process_stages(window, config, previous_velocity_px_s, previous_sharp,
                             flickering=flicker.frequency_hz is not None)
    spread = None
    if (config.burst_retry_gap_s > 0 and result.target == 'moving'
            and result.reason in RETRY_REASONS and result.motion is not None):
        t0 = time.perf_counter()
        # The bursts of every event received (thinning would cut into them, and a later
        # event of a burst would pass for its leading one); of those the notch kept where
        # there was flicker (its mask is of the thinned window's events).
        source = received if flicker.flicker is None else window
        bursts = find_bursts(source.events, config.burst_retry_gap_s)
        spread = bursts.duration_s * result.motion.speed_px_s
        if spread > MIN_BURST_SPREAD_PX:
            leading, _ = _thinned(replace(source, events=source.events.select(bursts.leading)),
                                  config.max_window_events)
            # The leading events move as all of them do: the fit starts where theirs ended.
            retry = _process_moving(leading, config, result.motion.velocity_px_s,
                                    previous_sharp, local=True)
            if retry.accepted:
                result = replace(retry, leading_events=True)
        timings['retry'] = 1e3 * (time.perf_counter() - t0)
    return replace(result, n_events=n, flicker_hz=flicker.frequency_hz, burst_spread_px=spread,
                   flicker_removed=flicker.removed * stride,   # of the events received
                   timings_ms={**timings, **result.timings_ms})


def _thinned(window: EventWindow, max_events: int) -> tuple[EventWindow, int]:
    """The window with every k-th event only when it holds more than ``max_events``
    (0: no limit), and k. The IWE keeps its shape, with fewer votes per edge."""
    n = len(window.events)
    if not max_events or n <= max_events:
        return window, 1
    stride = -(-n // max_events)
    return replace(window, events=window.events.select(slice(None, None, stride))), stride


def _process_stages(window: EventWindow, config: Ibec3Config,
                    previous_velocity_px_s: np.ndarray | None,
                    previous_sharp: MotionSample | None, *,
                    flickering: bool = False) -> WindowResult:
    """The moving or flashing stages of one window (see :func:`process_window`).

    ``flickering``: lamp flicker was removed from the window. The notch leaves the rate
    periodic, so a moving window it was found in is not taken for a flashing screen
    (only a still one, as before a flashing stage was tried on any window).
    """
    n = len(window.events)
    if n < config.min_events:
        return WindowResult(index=window.index, t_ref_ns=window.t_ref_ns, n_events=n,
                            reason=Verdict.too_few_events, t_ref=window.t_ref,
                            target='flashing' if config.target_motion == 'flashing' else
                            'moving')
    if config.target_motion == 'flashing':
        return _process_flashing(window, config)
    result = _process_moving(window, config, previous_velocity_px_s, previous_sharp)
    still = result.reason in (Verdict.slow_motion, Verdict.no_motion_gain)
    if config.target_motion == 'auto' and not result.accepted and (
            still or not (flickering or result.reason in MOVING_BOARD_SEEN)):
        flashing = _process_flashing(window, config)
        timings = {**result.timings_ms, **flashing.timings_ms}
        if flashing.accepted or (still and flashing.reason != Verdict.not_flashing):
            return replace(flashing, motion=result.motion, timings_ms=timings)
        return replace(result, timings_ms=timings)
    return result


def _process_flashing(window: EventWindow, config: Ibec3Config) -> WindowResult:
    """A still board flashing on a screen: flash period, counts over whole periods,
    filled-board detection, flash contrast (see :mod:`.flashing`)."""
    ev = window.events
    t0 = time.perf_counter()
    timings: dict[str, float] = {}

    def done(reason, period, counts=None, detection=None, contrast=None):
        timings['flashing'] = 1e3 * (time.perf_counter() - t0)
        return WindowResult(index=window.index, t_ref_ns=window.t_ref_ns, n_events=len(ev),
                            detection=detection, reason=reason, iwe=counts,
                            timings_ms=timings, t_ref=window.t_ref, target='flashing',
                            flash=period, flash_contrast=contrast)

    period = flash_period(ev.t, window.t_start, window.t_end)
    if not period.periodic:
        return done(Verdict.not_flashing, period)
    span = window.t_end - window.t_start
    # Whole periods only: the refresh sweeps down the screen, so part of a period shows
    # part of the board. A period estimate a hair too long must not lose one of them.
    n_periods = int(span / period.period_s + 0.02)
    counts = flash_image(ev.x, ev.y, ev.t, window.t_start, period.period_s, n_periods,
                         (ev.height, ev.width))
    if config.marker_board is not None:
        # The screen toggles the board's white: the counts are its image, its markers
        # read on it (they place it: no filled-board stage).
        found = detect_marker_board(counts, config.marker_board, corner_params(config))
        return done(found.reason, period, counts, found.detection)
    found = detect_flashing_board(counts, config.board_cols, config.board_rows,
                                  min_contrast=config.flash_min_contrast,
                                  refine=config.flash_refine_corners)
    return done(found.reason, period, counts, found.detection,
                None if found.reason == Verdict.board_not_found else found.contrast)


def _process_moving(window: EventWindow, config: Ibec3Config,
                    previous_velocity_px_s: np.ndarray | None,
                    previous_sharp: MotionSample | None, *,
                    local: bool = False) -> WindowResult:
    """The paper's stages: motion fit, IWE, speed, gain and sharpness checks, corners,
    motion direction. ``local``: the motion fit only refines ``previous_velocity_px_s``
    (no coarse search)."""
    ev = window.events
    n = len(ev)
    shape = (ev.height, ev.width)
    timings: dict[str, float] = {}

    corner_events = None

    def done(reason, motion=None, quality=None, detection=None, iwe=None, angle=None):
        return WindowResult(index=window.index, t_ref_ns=window.t_ref_ns, n_events=n,
                            motion=motion, quality=quality, detection=detection,
                            reason=reason, iwe=iwe, axis_angle_deg=angle, timings_ms=timings,
                            corner_events=corner_events, t_ref=window.t_ref)

    t0 = time.perf_counter()
    weights = balanced_polarity(ev.p)
    motion = fit_velocity(ev.x, ev.y, ev.t, weights, t_ref=window.t_ref, shape=shape,
                          params=motion_params(config),
                          initial_velocity_px_s=previous_velocity_px_s, local_only=local)
    t1 = time.perf_counter()
    timings['motion'] = 1e3 * (t1 - t0)
    # Corners come from the window's central part: the fit needs the whole window to be
    # robust, but over a shorter span the hand's acceleration and the motion's variation
    # across the board blur and shift the corners less (errors grow with the span).
    half = 0.5 * config.corner_window_fraction * (window.t_end - window.t_start)
    lo, hi = np.searchsorted(ev.t, [window.t_ref - half, window.t_ref + half])
    corner_events = ev.slice(int(lo), int(hi))
    iwe = compute_iwe(ev.x[lo:hi], ev.y[lo:hi], ev.t[lo:hi], weights[lo:hi],
                      velocity_px_s=motion.velocity_px_s, t_ref=window.t_ref, shape=shape)
    t2 = time.perf_counter()
    timings['iwe'] = 1e3 * (t2 - t1)
    if motion.speed_px_s < config.min_speed_px_s:
        return done(Verdict.slow_motion, motion, iwe=iwe)
    if motion.gain < config.min_motion_gain:
        return done(Verdict.no_motion_gain, motion, iwe=iwe)
    quality = measure_quality(iwe)
    t3 = time.perf_counter()
    timings['quality'] = 1e3 * (t3 - t2)
    if quality.edge_width_px > config.max_edge_width_px:
        return done(Verdict.blurry, motion, quality, iwe=iwe)
    if config.marker_board is not None:
        result = detect_marker_board(iwe, config.marker_board, corner_params(config),
                                     motion.velocity_px_s)
    else:
        result = detect_board(iwe, cols=config.board_cols, rows=config.board_rows,
                              params=corner_params(config))
    t4 = time.perf_counter()
    timings['corners'] = 1e3 * (t4 - t3)
    if not result.ok:
        return done(result.reason, motion, quality, iwe=iwe)
    det = result.detection
    if config.max_acceleration_shift_px > 0:
        shorter = _shorter_corner_span(window, weights, motion, det, half, config,
                                       previous_sharp)
        timings['acceleration'] = 1e3 * (time.perf_counter() - t4)
        if shorter is None:
            return done(Verdict.accelerating, motion, quality, det, iwe)
        if shorter is not True:
            det, corner_events, iwe = shorter
    angle = motion_axis_angle_deg(motion.velocity_px_s, det.col_direction, det.row_direction)
    if angle < config.max_axis_angle_deg:
        return done(Verdict.motion_along_board_axis, motion, quality, det, iwe, angle)
    return done(None, motion, quality, det, iwe, angle)


# The shortened corner span's corners must still be X-junctions this clear (the
# point-symmetry score of refine_corners, 1 = perfect; the accepted windows of a fast
# hand score 0.88-1.0 where the shorter span finds the board, 0.3 where it loses it).
_MIN_SHORT_SPAN_SYMMETRY = 0.8


def _shorter_corner_span(window: EventWindow, weights: np.ndarray, motion: MotionFit,
                         detection: BoardDetection, half_span_s: float, config: Ibec3Config,
                         previous: MotionSample | None):
    """Corners on a span short enough that the window's acceleration cannot shift them.

    The acceleration is the change of velocity since ``previous`` (a sharp window at most
    two window lengths before), or else from the motion of the window's two halves
    (:func:`fit_acceleration`, on a third of the events the window's fit used); if over
    the corner span it would move the corners by more than
    ``max_acceleration_shift_px`` (:func:`acceleration_shift_px`: the shift grows with
    the span squared), the span is shortened to where it would not, the IWE rebuilt from
    those events and the corners re-located on it.

    Returns
    -------
    True (the span is short enough as it is), None (the shorter span loses the
    corners), or (detection, corner events, IWE) of the shorter span.
    """
    ev = window.events
    shape = (ev.height, ev.width)
    span = window.t_end - window.t_start
    elapsed = None if previous is None else (window.t_ref_ns - previous.t_ref_ns) * 1e-9
    if elapsed is not None and 0 < elapsed <= 2 * span:
        accel = (motion.velocity_px_s - previous.velocity_px_s) / elapsed
    else:
        params = replace(motion_params(config), max_events=max(1000, config.max_fit_events // 3))
        accel = fit_acceleration(ev.x, ev.y, ev.t, weights, t_ref=window.t_ref, span_s=span,
                                 velocity_px_s=motion.velocity_px_s, shape=shape,
                                 params=params)
    shift = acceleration_shift_px(accel, 2 * half_span_s)
    limit = config.max_acceleration_shift_px
    if shift <= limit:
        return True
    half = half_span_s * float(np.sqrt(limit / shift))
    lo, hi = np.searchsorted(ev.t, [window.t_ref - half, window.t_ref + half])
    if hi - lo < 0.1 * config.min_events:
        return None
    iwe = compute_iwe(ev.x[lo:hi], ev.y[lo:hi], ev.t[lo:hi], weights[lo:hi],
                      velocity_px_s=motion.velocity_px_s, t_ref=window.t_ref, shape=shape)
    params = corner_params(config)
    smooth = cv2.GaussianBlur(iwe, (0, 0), params.smoothing_px)
    seen_here = seen(detection.corners)
    refined, symmetry = refine_corners(
        smooth, detection.corners[seen_here],
        params.symmetry_radius_fraction * detection.spacing_px)
    if float(np.min(symmetry)) < _MIN_SHORT_SPAN_SYMMETRY:
        return None
    corners = np.full_like(detection.corners, np.nan)
    corners[seen_here] = refined
    return replace(detection, corners=corners), ev.slice(int(lo), int(hi)), iwe


def _light(result: WindowResult) -> WindowResult:
    """A result without what only an accepted window needs (IWE, events): cheap to keep
    and to send to another process."""
    if result.accepted:
        events = result.corner_events
        if events is not None:   # a compact copy: a view would keep the stream alive
            events = EventBatch(events.x.copy(), events.y.copy(), events.t.copy(),
                                events.p.copy(), events.t0_ns, events.width, events.height)
        return replace(result, corner_events=events)
    return replace(result, iwe=None, corner_events=None)


def _refine_one(task) -> np.ndarray | None:
    """Refined corners of one view, or None when it keeps its first ones (a pool's task)."""
    view, rectifier, cfg = task
    if view.events is None or view.velocity_px_s is None:
        return None
    try:
        r = refine_view(view.events, view.t_ref, view.corners, *cfg.corner_grid,
                        view.velocity_px_s, rectifier, motion=motion_params(cfg),
                        corner=corner_params(cfg), lattice=cfg.board_lattice)
    except (ValueError, cv2.error, np.linalg.LinAlgError) as err:
        # A view refinement cannot handle keeps its first corners.
        log.warning('refinement of view %d failed: %s', view.window_index, err)
        return None
    return None if r is None or r.corners is None else r.corners


@dataclass
class SessionStats:
    """Counters of a calibration session."""

    windows_processed: int = 0
    windows_accepted: int = 0
    rejections: Counter = field(default_factory=Counter)
    views_added: int = 0
    views_replaced: int = 0
    views_redundant: int = 0
    views_merged: int = 0
    flicker_windows: int = 0
    flicker_events_removed: int = 0
    leading_event_windows: int = 0
    partial_windows: int = 0
    partial_placed: int = 0
    # Event counts of the latest windows (for the hint on too few events).
    window_events: deque = field(default_factory=lambda: deque(maxlen=500))

    def median_window_events(self) -> float | None:
        return float(np.median(self.window_events)) if self.window_events else None


class CalibrationSession:
    """Views, counters and calibration of one run; safe to use from several threads.

    Parameters
    ----------
    config : Ibec3Config
    width, height : int
        Sensor size, pixels.
    keep_results : bool
        Keep a light copy of every window's result (:meth:`take_results`).
    """

    def __init__(self, config: Ibec3Config, width: int, height: int, *,
                 keep_results: bool = False) -> None:
        self._lock = threading.RLock()
        # Light copies of every processed window's result (see take_results).
        self._results: list[WindowResult] | None = [] if keep_results else None
        self.config = config
        self.width = int(width)
        self.height = int(height)
        if config.marker_board is None:     # markers' IDs fix a board's orientation
            warn_if_square(config.board_cols, config.board_rows)
        self.views = view_database(config, self.width, self.height)
        self.stats = SessionStats()
        self._previous_velocity: np.ndarray | None = None
        self._previous_sharp: MotionSample | None = None
        # The latest accepted moving window with its corners placed on the board: window
        # index, reference time (ns), corners (NaN where unseen), velocity (px/s).
        self._track: tuple[int, int, np.ndarray, np.ndarray] | None = None
        self.last_result: CalibrationResult | None = None
        self.last_views: list = []
        self.refined_views = 0
        # Bumped by reset(): work started before a reset must not write its result after.
        self._generation = 0

    def reconfigure(self, config: Ibec3Config) -> None:
        """Apply changed thresholds; a different board or sensor starts the views over."""
        with self._lock:
            board_changed = (config.board_type, config.corner_grid) != (
                self.config.board_type, self.config.corner_grid)
            self.config = config
            for name, value in coverage_rules(config).items():
                setattr(self.views, name, value)
            if board_changed:
                self.views = view_database(config, self.width, self.height)
                self._forget_locked()

    def process(self, window: EventWindow, run: Callable[..., WindowResult] = process_window
                ) -> WindowResult:
        """Process one window and update views and counters.

        ``run``: what runs the window through the stages, with :func:`process_window`'s
        signature (the live node's worker processes: :mod:`ibec3_ros.workers`).
        """
        if (window.events.width, window.events.height) != (self.width, self.height):
            raise ArgumentError(f'window from a {window.events.width}x{window.events.height} '
                                f'sensor in a {self.width}x{self.height} session')
        with self._lock:
            config = self.config
            previous = self._previous_velocity
            sharp = self._previous_sharp
            generation = self._generation
        result = run(window, config, previous_velocity_px_s=previous, previous_sharp=sharp)
        return self.record(result, generation)

    def record(self, result: WindowResult, generation: int | None = None) -> WindowResult:
        """Count a processed window and offer its view (done by :meth:`process`; also for
        windows processed elsewhere, e.g. by :mod:`ibec3_ros.offline`'s worker processes).
        Returns the result as kept: a partial view's block placed on the board by the
        window before (:meth:`_placed_by_track`).

        ``generation``: the session's generation when the window started (a window from
        before a :meth:`reset` is counted but not kept).
        """
        with self._lock:
            if generation is None or generation == self._generation:
                result = self._placed_by_track(result)
            if self._results is not None:
                self._results.append(_light(result))
            self.stats.windows_processed += 1
            self.stats.window_events.append(result.n_events)
            if result.flicker_hz is not None:
                self.stats.flicker_windows += 1
                self.stats.flicker_events_removed += result.flicker_removed
            if result.reason is not None:
                self.stats.rejections[result.reason] += 1
            if generation is not None and generation != self._generation:
                return result   # reset meanwhile: this window belongs to the old run
            if result.motion is not None and result.reason not in (Verdict.no_motion_gain,):
                self._previous_velocity = result.motion.velocity_px_s
            if (result.motion is not None and result.quality is not None
                    and result.reason != Verdict.blurry and not result.leading_events):
                self._previous_sharp = MotionSample(result.motion.velocity_px_s,
                                                    result.t_ref_ns)
            if result.reason is not None:
                return result
            self.stats.windows_accepted += 1
            if result.leading_events:
                self.stats.leading_event_windows += 1
            if result.detection.partial:
                self.stats.partial_windows += 1
                self.stats.partial_placed += result.detection.placed
            if result.target == 'flashing':
                # A still board: every window of one held pose is one view (averaged).
                outcome = self.views.offer_held_pose(
                    result.detection, t_ref_ns=result.t_ref_ns, window_index=result.index,
                    image=normalize_to_uint8(result.iwe))
            else:
                outcome = self.views.offer(
                    result.detection, sharpness_px=result.quality.edge_width_px,
                    t_ref_ns=result.t_ref_ns, window_index=result.index,
                    image=normalize_to_uint8(result.iwe), events=result.corner_events,
                    velocity_px_s=result.motion.velocity_px_s, t_ref=result.t_ref)
            self._count(outcome)
            return result

    def record_frame(self, detection: BoardDetection | None, stamp_ns: int, index: int,
                     image: np.ndarray) -> None:
        """Count a frame camera's frame and offer its view: ``detection`` the board found
        on it (:func:`~.frames.frame_detection`; None: not found), ``image`` the frame
        (H, W) uint8, kept with the view."""
        with self._lock:
            self.stats.windows_processed += 1
            if detection is None:
                self.stats.rejections[Verdict.board_not_found] += 1
                return
            self.stats.windows_accepted += 1
            self._count(self.views.offer(detection, sharpness_px=1.0, t_ref_ns=stamp_ns,
                                         window_index=index, image=image))

    def _count(self, outcome: ViewOutcome) -> None:
        if outcome == ViewOutcome.added:
            self.stats.views_added += 1
        elif outcome == ViewOutcome.merged:
            self.stats.views_merged += 1
        elif outcome == ViewOutcome.replaced:
            self.stats.views_replaced += 1
        else:
            self.stats.views_redundant += 1

    def _placed_by_track(self, result: WindowResult) -> WindowResult:
        """(Under the lock.) ``result`` with a partial view's block placed on the board
        by the window just before it, when that window's corners were placed (a whole
        board, or a block placed so: a continuous track) and the block fits them moved
        by the board's motion between the two (:func:`~.corners.place_by_track`); and the
        track moved on to it. Windows recorded out of order (several worker threads)
        leave their blocks unplaced."""
        if not (result.accepted and result.target == 'moving' and result.motion is not None):
            return result
        detection = result.detection
        track, velocity = self._track, result.motion.velocity_px_s
        if not detection.placed and track is not None and track[0] == result.index - 1:
            # The mean of the two velocities: exact for a constant acceleration.
            shift = 0.5 * (track[3] + velocity) * (result.t_ref_ns - track[1]) * 1e-9
            corners = place_by_track(detection.corners, detection.cols, detection.rows,
                                     track[2], shift)
            if corners is not None:
                detection = replace(detection, corners=corners, placed=True)
                result = replace(result, detection=detection)
        if detection.placed:
            self._track = (result.index, result.t_ref_ns, detection.corners, velocity)
        return result

    def take_results(self) -> list[WindowResult]:
        """The light results kept since the last call (``keep_results``): what another
        session needs to :meth:`record` these windows."""
        with self._lock:
            out, self._results = self._results or [], [] if self._results is not None else None
        return out

    def coverage(self) -> Coverage:
        with self._lock:
            return self.views.coverage()

    def reset(self) -> None:
        """Forget all views and the last velocity (counters are kept)."""
        with self._lock:
            self.views.clear()
            self._forget_locked()

    def _forget_locked(self) -> None:
        self._generation += 1
        self._previous_velocity = None
        self._previous_sharp = None
        self._track = None
        self.last_result = None
        self.last_views = []

    def _calibrate(self, corners: list[np.ndarray], cfg: Ibec3Config, *,
                   selection: str = 'held_out', map_fits: Callable = map
                   ) -> CalibrationResult:
        """Calibrate ``corners``; ``selection`` 'valid' skips the held-out comparison of
        models (the start of refinement); ``map_fits`` as :func:`calibrate`'s."""
        obj = cfg.board_points
        return calibrate(corners, obj, (self.width, self.height), **calibration_options(cfg),
                         min_views=min(cfg.min_views, len(corners)) or 1, selection=selection,
                         map_fits=map_fits)

    def _refine(self, result: CalibrationResult, views: list, cfg: Ibec3Config,
                map_views: Callable = map) -> tuple[CalibrationResult, int]:
        """Refinement passes (see :mod:`.refine`); return the result and views refined.

        A moving view whose refinement fails (its corners are no X-junctions, or not one
        homography, on the planar-flow IWE) is left out of the calibration when at least
        ``min_views`` others remain: its first corners are the ones one velocity could
        not hold still (a fast, accelerating hand shifts them by pixels, all together,
        which no reprojection error shows). Its index is in ``views_unrefined``.
        """
        refined_count = 0
        for done in range(1, cfg.refine_passes + 1):
            rectifier = Rectifier.from_camera(result.camera)
            refined = list(map_views(_refine_one, [(view, rectifier, cfg) for view in views]))
            refined_count = sum(r is not None for r in refined)
            corners = [view.corners if r is None else r for view, r in zip(views, refined)]
            failed = [k for k, (view, r) in enumerate(zip(views, refined))
                      if r is None and view.events is not None]
            keep = [k for k in range(len(views)) if k not in set(failed)]
            if not failed or len(keep) < cfg.min_views:
                keep, failed = list(range(len(views))), []
            last = done == cfg.refine_passes
            result = self._calibrate([corners[k] for k in keep], cfg,
                                     selection='held_out' if last else 'valid',
                                     map_fits=map_views)
            result = replace(result, views_used=[keep[k] for k in result.views_used],
                             views_dropped=[keep[k] for k in result.views_dropped],
                             views_unrefined=failed)
        return result, refined_count

    def calibrate(self, *, require_ready: bool = True, refine_passes: int | None = None,
                  map_views: Callable = map) -> CalibrationResult:
        """Calibrate from the kept views.

        Parameters
        ----------
        require_ready : bool
            Refuse unless the coverage is complete (or there are ``ready_views``).
        refine_passes : int, optional
            Override the configuration's ``refine_passes`` (0: the paper's corners only).
        map_views : callable
            ``map`` of the view refinement and of the calibration's independent fits (a
            process pool's, to use more cores; the results are the same).

        Raises
        ------
        CalibrationError
            Not ready (``require_ready``: too few views or too little coverage, with what
            is missing), or the calibration failed.
        """
        with self._lock:
            coverage = self.views.coverage()
            if len(self.views) < self.config.min_views or (require_ready and not coverage.ready):
                raise CalibrationError(f'not ready to calibrate: {coverage.missing}')
            # A snapshot: views are immutable, so the heavy work below runs unlocked and a
            # live stream keeps being processed meanwhile.
            views = list(self.views.views)
            cfg = self.config
            generation = self._generation
        if refine_passes is not None:
            cfg = cfg.updated(refine_passes=refine_passes)
        result = self._calibrate([v.corners for v in views], cfg,
                                 selection='valid' if cfg.refine_passes > 0 else 'held_out',
                                 map_fits=map_views)
        refined = 0
        if cfg.refine_passes > 0:
            result, refined = self._refine(result, views, cfg, map_views)
        with self._lock:
            if generation == self._generation:
                self.refined_views = refined
                self.last_result = result
                self.last_views = views
        return result
