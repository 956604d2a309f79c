"""The events of a simulated recording (:func:`simulate`), from its spec.

Events follow the usual DVS model: each pixel fires an ON (OFF) event whenever its log
intensity rose (fell) by its contrast threshold since its last event. Thresholds differ
per pixel (mismatch); crossing times are interpolated between renders (linearly in
intensity, which is exact for a box-filtered edge moving at constant speed); a pixel
cannot fire twice within its refractory period; background-activity noise and hot
pixels are added; timestamps are quantized to the sensor's clock (1 us for a DAVIS).
Renders are taken often enough that the board moves at most ``max_step_px`` between two
of them. Everything is seeded: one seed gives the same events on every machine.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..core.camera import CameraModel
from ..core.events import EventBatch
from .motion import MotionSpec, Trajectory, _TrajectoryBase
from .render import _event_roi, _passer_rois, render_intensity, scene_rays
from .scene import BoardSpec, PasserBy
from .sensor import SensorSpec, _flicker_events, pixel_thresholds

# ``progress`` is called every this many renders (and at the end).
PROGRESS_EVERY_RENDERS = 2000

__all__ = ['SimulationSpec', 'SimulationResult', 'simulate']


@dataclass(frozen=True)
class SimulationSpec:
    """Everything a simulation needs; with the seed, it defines the output exactly."""

    camera: CameraModel
    board: BoardSpec = field(default_factory=BoardSpec)
    sensor: SensorSpec = field(default_factory=SensorSpec)
    motion: MotionSpec = field(default_factory=MotionSpec)
    duration_s: float = 10.0
    seed: int = 0
    max_step_px: float = 0.5
    t0_ns: int = 1_700_000_000_000_000_000
    name: str = 'custom'
    passers_by: tuple[PasserBy, ...] = ()


@dataclass
class SimulationResult:
    """Output of :func:`simulate`.

    Attributes
    ----------
    events : EventBatch
        All events, time-sorted, times relative to ``spec.t0_ns``.
    spec : SimulationSpec
    trajectory : Trajectory or LinearTrajectory
        The board's motion (ground truth poses and corners at any time).
    renders : int
        Number of rendered images.
    """

    events: EventBatch
    spec: SimulationSpec
    trajectory: _TrajectoryBase
    renders: int

    @property
    def camera(self) -> CameraModel:
        return self.spec.camera


def _render_times(traj: Trajectory, duration_s: float, max_step_px: float) -> np.ndarray:
    """Render times such that the board moves at most ``max_step_px`` between renders."""
    probe_dt = 1e-3
    times = np.arange(0.0, duration_s + probe_dt, probe_dt)
    pts = [traj.outline_points(t) for t in times]
    speeds = np.zeros(times.size)
    for k in range(times.size - 1):
        a, b = pts[k], pts[k + 1]
        if a.size and b.size:
            speeds[k] = np.max(np.hypot(*(b - a).T)) / probe_dt
    speeds[-1] = speeds[-2] if speeds.size > 1 else 0.0
    # Steps per probe interval; at least one render per millisecond.
    steps = np.maximum(1, np.ceil(speeds * probe_dt / max_step_px)).astype(int)
    out = [times[k] + probe_dt * np.arange(steps[k]) / steps[k] for k in range(times.size - 1)]
    out.append(np.array([times[-1]]))
    t = np.concatenate(out)
    return t[t <= duration_s]


def simulate(spec: SimulationSpec, *, progress: Callable[[float], None] | None = None,
             trajectory: _TrajectoryBase | None = None) -> SimulationResult:
    """Simulate the events of a hand-waved checkerboard.

    Parameters
    ----------
    spec : SimulationSpec
    progress : callable, optional
        Called with the fraction done (0..1) now and then.
    trajectory : optional
        Board motion; defaults to the hand-like :class:`Trajectory` drawn from the seed.

    Returns
    -------
    SimulationResult
    """
    rng = np.random.default_rng(spec.seed)
    cam = spec.camera
    sensor = spec.sensor
    traj = Trajectory(spec, rng) if trajectory is None else trajectory
    rays = scene_rays(cam).astype(np.float32)
    H, W = cam.height, cam.width
    c_on, c_off = pixel_thresholds(sensor, (H, W), rng)

    times = _render_times(traj, spec.duration_s, spec.max_step_px)
    intensity = np.full((H, W), sensor.background, np.float32)
    R, T = traj.pose(times[0])
    intensity[:] = render_intensity(spec, R, T, rays)
    log_ref = np.log(intensity)
    # Random reference levels within one threshold, as after a long history of events.
    log_ref -= rng.uniform(0, 1, (H, W)).astype(np.float32) * c_off
    last_event = np.full((H, W), -1.0)
    outline_prev = traj.outline_points(times[0])

    # The photoreceptor: its output ``lp`` follows the log intensity ``log_int`` through a
    # first-order low-pass whose cutoff scales with the intensity; ``active`` marks the
    # pixels that have not caught up yet (they keep changing, and firing, off the board).
    lowpass = sensor.photoreceptor_hz > 0
    log_int = np.log(intensity)
    lp = log_int.copy()
    active = np.zeros((H, W), bool)
    omega = np.float32(2 * np.pi * sensor.photoreceptor_hz * sensor.illumination)

    chunks_x, chunks_y, chunks_t, chunks_p = [], [], [], []
    for k in range(1, times.size):
        t_prev, t_now = times[k - 1], times[k]
        outline = traj.outline_points(t_now)
        rois = [roi for roi in [_event_roi(outline_prev, outline, W, H)]
                + _passer_rois(spec, t_prev, t_now) if roi is not None]
        outline_prev = outline
        if not rois and not (lowpass and active.any()):
            continue
        R, T = traj.pose(t_now)
        changes = []
        for n_done, roi in enumerate(rois):
            x0, y0, x1, y1 = roi
            new = render_intensity(spec, R, T, rays, roi, t_now)
            old = intensity[y0:y1, x0:x1]
            # A pixel is rendered once per step: where rectangles overlap, the first
            # one's render (stored already) stands. Each render has its own footprint,
            # so a second one could soften the board's edges a little differently.
            for a0, b0, a1, b1 in rois[:n_done]:
                u0, v0, u1, v1 = max(x0, a0), max(y0, b0), min(x1, a1), min(y1, b1)
                if u1 > u0 and v1 > v0:
                    new[v0 - y0:v1 - y0, u0 - x0:u1 - x0] = old[v0 - y0:v1 - y0,
                                                                u0 - x0:u1 - x0]
            changed = new != old
            if lowpass:
                log_int[y0:y1, x0:x1] = np.log(new)
                active[y0:y1, x0:x1] |= changed
            else:
                r_c, c_c = np.nonzero(changed)
                changes.append((r_c + y0, c_c + x0, old[r_c, c_c], new[r_c, c_c]))
            intensity[y0:y1, x0:x1] = new
        if lowpass:
            rr, cc = np.nonzero(active)
            target = log_int[rr, cc]
            v_old = lp[rr, cc]
            alpha = 1 - np.exp(-omega * np.exp(target) * np.float32(t_now - t_prev))
            v_new = v_old + alpha * (target - v_old)
            lp[rr, cc] = v_new
            active[rr, cc] = np.abs(target - v_new) > 1e-3
        else:
            # Only pixels whose intensity changed can fire.
            rr, cc, i_old, i_new = (np.concatenate(part) for part in zip(*changes))
            v_old, v_new = i_old, np.log(i_new)
        if rr.size:
            ref = log_ref[rr, cc]
            d_on = c_on[rr, cc]
            d_off = c_off[rr, cc]
            delta = v_new - ref
            n_on = np.floor(delta / d_on).astype(np.int32)
            n_off = np.floor(-delta / d_off).astype(np.int32)
            fire = (n_on > 0) | (n_off > 0)
            if fire.any():
                rr, cc = rr[fire], cc[fire]
                n_on, n_off = n_on[fire], n_off[fire]
                ref, v_old_f = ref[fire], v_old[fire]
                v_new_f = v_new[fire] if lowpass else i_new[fire]
                counts = np.maximum(n_on, n_off)
                sign = np.where(n_on > 0, 1, -1).astype(np.int8)
                step = np.where(sign > 0, d_on[fire], -d_off[fire])
                idx = np.repeat(np.arange(rr.size), counts)
                m = np.arange(idx.size) - np.repeat(np.cumsum(counts) - counts, counts) + 1
                level = ref[idx] + m * step[idx]
                # Crossing times: linear in what moves linearly within a step, the
                # photoreceptor output, or without one the intensity (exact for a
                # box-filtered edge at constant speed); v_* hold intensities then.
                denom = (v_new_f - v_old_f)[idx]
                num = level - v_old_f[idx] if lowpass else np.exp(level) - v_old_f[idx]
                safe = np.where(np.abs(denom) > 1e-12, denom, np.float32(1.0))
                frac = np.where(np.abs(denom) > 1e-12, num / safe, 1.0)
                t_ev = t_prev + np.clip(frac, 0.0, 1.0) * (t_now - t_prev)
                ev_r, ev_c = rr[idx], cc[idx]
                # Refractory period: keep an event only if the pixel's previous kept event
                # is old enough. Events of one pixel within a step are equally spaced, so
                # keeping every k-th one from the first allowed one is exact for them.
                if sensor.refractory_s > 0:
                    spacing = (t_now - t_prev) / counts
                    stride = np.maximum(1, np.ceil(sensor.refractory_s / spacing)).astype(np.int64)
                    first_ok = t_ev >= last_event[ev_r, ev_c] + sensor.refractory_s
                    keep = first_ok & (((m - 1) % stride[idx]) == 0)
                    ev_r, ev_c, t_ev, ev_p = ev_r[keep], ev_c[keep], t_ev[keep], sign[idx][keep]
                else:
                    ev_p = sign[idx]
                chunks_x.append(ev_c.astype(np.uint16))
                chunks_y.append(ev_r.astype(np.uint16))
                chunks_t.append(t_ev)
                chunks_p.append(ev_p)
                if t_ev.size:
                    last_event[ev_r, ev_c] = t_ev
                log_ref[rr, cc] = ref + counts * step
        if progress is not None and k % PROGRESS_EVERY_RENDERS == 0:
            progress(k / times.size)

    # Background activity and hot pixels.
    n_noise = rng.poisson(sensor.noise_rate_hz * H * W * spec.duration_s)
    noise_x = rng.integers(0, W, n_noise)
    noise_y = rng.integers(0, H, n_noise)
    noise_t = rng.uniform(0, spec.duration_s, n_noise)
    noise_p = rng.choice(np.array([-1, 1], np.int8), n_noise)
    hot_idx = rng.choice(H * W, size=min(sensor.hot_pixels, H * W), replace=False)
    hot_x, hot_y, hot_t, hot_p = [], [], [], []
    for h in hot_idx:
        n = rng.poisson(sensor.hot_pixel_rate_hz * spec.duration_s)
        hot_x.append(np.full(n, h % W))
        hot_y.append(np.full(n, h // W))
        hot_t.append(rng.uniform(0, spec.duration_s, n))
        hot_p.append(np.full(n, 1 if rng.uniform() < 0.5 else -1, np.int8))

    # Leak (ON) and shot noise (either polarity, more in dim light).
    n_leak = rng.poisson(sensor.leak_rate_hz * H * W * spec.duration_s)
    n_shot = rng.poisson(sensor.shot_noise_hz / max(sensor.illumination, 1e-3) * H * W
                         * spec.duration_s)
    extra_x = [rng.integers(0, W, n_leak), rng.integers(0, W, n_shot)]
    extra_y = [rng.integers(0, H, n_leak), rng.integers(0, H, n_shot)]
    extra_t = [rng.uniform(0, spec.duration_s, n_leak), rng.uniform(0, spec.duration_s, n_shot)]
    extra_p = [np.ones(n_leak, np.int8), rng.choice(np.array([-1, 1], np.int8), n_shot)]

    if sensor.flicker_hz > 0 and sensor.flicker_depth > 0:
        fx, fy, ft, fp = _flicker_events(sensor, c_on, c_off, spec.duration_s, rng)
        extra_x.append(fx)
        extra_y.append(fy)
        extra_t.append(ft)
        extra_p.append(fp)

    x = np.concatenate(chunks_x + [noise_x] + hot_x + extra_x).astype(np.uint16)
    y = np.concatenate(chunks_y + [noise_y] + hot_y + extra_y).astype(np.uint16)
    t = np.concatenate(chunks_t + [noise_t] + hot_t + extra_t)
    p = np.concatenate(chunks_p + [noise_p] + hot_p + extra_p).astype(np.int8)
    if sensor.jitter_s > 0:
        t = np.clip(t + rng.normal(0, sensor.jitter_s, t.size), 0, spec.duration_s)
    if sensor.max_rate_eps > 0:
        # A readout of at most max_rate events per second: each event leaves when it has
        # happened and the one before it has left (t_out[k] = max(t[k], t_out[k-1] + 1/R)).
        order = np.argsort(t, kind='stable')
        x, y, t, p = x[order], y[order], t[order], p[order]
        k = np.arange(t.size) / sensor.max_rate_eps
        t = np.maximum.accumulate(t - k) + k
    # Sensor clock.
    ticks = np.floor(t / sensor.clock_s).astype(np.int64)
    order = np.argsort(ticks, kind='stable')
    t_ns = spec.t0_ns + (ticks[order] * int(round(sensor.clock_s * 1e9)))
    events = EventBatch.from_arrays(x[order], y[order], t_ns, p[order], width=W, height=H,
                                    t0_ns=spec.t0_ns)
    if progress is not None:
        progress(1.0)
    return SimulationResult(events=events, spec=spec, trajectory=traj, renders=int(times.size))
