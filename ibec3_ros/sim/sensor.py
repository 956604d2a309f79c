"""The event sensor of a simulated recording: its pixels' thresholds, photoreceptor, noise
and readout (:class:`SensorSpec`), the presets of real sensors' behaviour
(:data:`SENSOR_PRESETS`), and the events a flickering lamp makes of the static scene."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ['SensorSpec', 'SENSOR_PRESETS', 'pixel_thresholds']


@dataclass(frozen=True)
class SensorSpec:
    """Event sensor behaviour.

    Attributes
    ----------
    contrast_on, contrast_off : float
        Mean log-intensity thresholds of ON and OFF events.
    contrast_mismatch : float
        Standard deviation of the per-pixel thresholds around their means.
    refractory_s : float
        Minimum time between two events of one pixel, seconds.
    noise_rate_hz : float
        Background activity per pixel, events per second (random polarity and time).
    hot_pixels : int
        Number of pixels that fire regardless of the scene.
    hot_pixel_rate_hz : float
        Event rate of each hot pixel.
    clock_s : float
        Timestamp resolution, seconds.
    background : float
        Reflectance of the uniform scene behind the board.
    photoreceptor_hz : float
        Cutoff of the photoreceptor's first-order low-pass for a white (reflectance 1)
        pixel at ``illumination`` 1; it scales with the pixel's intensity, so dark
        pixels lag more (v2e, Hu et al. 2021: a few hundred Hz in a lit room, tens of Hz
        in dim light). 0: no low-pass (an ideal, instantaneous pixel).
    illumination : float
        Scene light relative to a lit office (1): scales the photoreceptor cutoff, and
        shot noise grows as it falls.
    leak_rate_hz : float
        Leak events per pixel per second (ON: the reference drifts; v2e: about 0.1 Hz).
    shot_noise_hz : float
        Shot-noise events per pixel per second at ``illumination`` 1, divided by the
        illumination (v2e: about 1 Hz in dim light).
    jitter_s : float
        Standard deviation of Gaussian timestamp jitter, seconds.
    max_rate_eps : float
        Readout limit, events per second (the DAVIS346 data sheet: 12 M): events beyond
        it wait their turn (their timestamps are delayed). 0: no limit.
    flicker_hz : float
        Flicker frequency of the light, Hz: twice the mains frequency (100 Hz on 50 Hz
        grids, 120 Hz on 60 Hz ones). 0: steady light.
    flicker_depth : float
        Modulation depth m of the light, I(t) = I (1 + m sin(2 pi f t)), in [0, 1)
        (IEEE 1789's "percent flicker" / 100: a few % for good LED drivers, 0.1-0.4 for
        fluorescent tubes on magnetic ballasts and cheap LED lamps).
    """

    contrast_on: float = 0.50
    contrast_off: float = 0.50
    contrast_mismatch: float = 0.03
    refractory_s: float = 50e-6
    noise_rate_hz: float = 0.2
    hot_pixels: int = 8
    hot_pixel_rate_hz: float = 300.0
    clock_s: float = 1e-6
    background: float = 0.30
    photoreceptor_hz: float = 0.0
    illumination: float = 1.0
    leak_rate_hz: float = 0.0
    shot_noise_hz: float = 0.0
    jitter_s: float = 0.0
    max_rate_eps: float = 0.0
    flicker_hz: float = 0.0
    flicker_depth: float = 0.0


# Sensor behaviours (``ibec3 simulate --sensor``). ``ideal`` is the idealized DVS every
# figure before them used. ``indoor`` and ``dim`` follow v2e's (Hu et al. 2021) typical
# values and the DAVIS346 data sheet: thresholds about 0.2-0.35 with 0.03-0.05 mismatch,
# ON thresholds higher than OFF ones (the real DAVIS346 recording of ../shared/data has
# 37 % ON events: c_off / (c_on + c_off) = 0.37), refractory 0.1-0.5 ms, photoreceptor
# cutoff a few hundred Hz indoors and tens of Hz in dim light, leak 0.1 Hz, shot noise
# up to a few Hz per pixel in the dark, 12 M events/s readout. ``flicker`` is ``indoor``
# under a lamp flickering at 100 Hz with depth 0.35 (a fluorescent tube on a magnetic
# ballast): every pixel of the scene fires at fixed phases of each flicker period.
# ``busy`` is ``indoor`` with people walking past behind the board (:func:`passers_by`).
_INDOOR = SensorSpec(contrast_on=0.34, contrast_off=0.20, contrast_mismatch=0.04,
                     refractory_s=100e-6, noise_rate_hz=0.5, hot_pixels=20,
                     photoreceptor_hz=300.0, illumination=1.0, leak_rate_hz=0.1,
                     shot_noise_hz=0.2, jitter_s=50e-6, max_rate_eps=12e6)
SENSOR_PRESETS: dict[str, SensorSpec] = {
    'ideal': SensorSpec(),
    'indoor': _INDOOR,
    'dim': SensorSpec(contrast_on=0.34, contrast_off=0.20, contrast_mismatch=0.05,
                      refractory_s=300e-6, noise_rate_hz=0.5, hot_pixels=20,
                      photoreceptor_hz=300.0, illumination=0.15, leak_rate_hz=0.1,
                      shot_noise_hz=0.2, jitter_s=200e-6, max_rate_eps=12e6),
    'flicker': replace(_INDOOR, flicker_hz=100.0, flicker_depth=0.35),
    'busy': _INDOOR,
}


def pixel_thresholds(sensor: SensorSpec, shape: tuple[int, int], rng: np.random.Generator
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel's ON and OFF thresholds (log intensity, at least 0.05), two (H, W)
    float32 arrays drawn in that order."""
    c_on = np.maximum(0.05, rng.normal(sensor.contrast_on, sensor.contrast_mismatch, shape))
    c_off = np.maximum(0.05, rng.normal(sensor.contrast_off, sensor.contrast_mismatch, shape))
    return c_on.astype(np.float32), c_off.astype(np.float32)


# Phase samples per flicker period, warm-up periods and periods of the repeating pattern
# in :func:`_flicker_events`.
_FLICKER_SAMPLES = 128
_FLICKER_WARMUP = 6
_FLICKER_PATTERN = 4


def _flicker_events(sensor: SensorSpec, c_on: np.ndarray, c_off: np.ndarray,
                    duration_s: float, rng: np.random.Generator
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Events of the static scene under flickering light, every pixel, (x, y, t, p).

    The light's flicker adds log(1 + m sin(2 pi f t)) to every pixel's log intensity,
    whatever its reflectance; the photoreceptor low-pass (cutoff scaling with the
    instantaneous intensity, as for the board) follows it. Each pixel's events are
    computed with its own thresholds and a random reference level for a few periods
    until they repeat, and that pattern is tiled over the recording. The scene is the
    background everywhere: over the board its flicker events are superposed on the
    board's own events (the pixel's reference level is not shared between the two, an
    approximation).
    """
    period = 1.0 / sensor.flicker_hz
    n_steps = _FLICKER_SAMPLES * (_FLICKER_WARMUP + _FLICKER_PATTERN)
    dt = period / _FLICKER_SAMPLES
    t = np.arange(n_steps + 1) * dt
    light = 1.0 + sensor.flicker_depth * np.sin(2 * np.pi * sensor.flicker_hz * t)
    target = np.log(sensor.background * light)
    if sensor.photoreceptor_hz > 0:
        omega = 2 * np.pi * sensor.photoreceptor_hz * sensor.illumination
        lp = np.empty_like(target)
        lp[0] = target.mean()
        alpha = 1 - np.exp(-omega * sensor.background * light * dt)
        for k in range(1, target.size):   # one signal for all pixels: n_steps scalars
            lp[k] = lp[k - 1] + alpha[k] * (target[k] - lp[k - 1])
    else:
        lp = target
    h, w = c_on.shape
    ref = lp[0] - rng.uniform(0, 1, (h, w)).astype(np.float32) * c_off
    first = _FLICKER_SAMPLES * _FLICKER_WARMUP
    xs, ys, ts, ps = [], [], [], []
    for k in range(1, target.size):
        delta = np.float32(lp[k]) - ref
        n_on = np.floor(delta / c_on)
        n_off = np.floor(-delta / c_off)
        # Steps are small (about a tenth of a threshold): at most a few events each.
        fire_on = n_on > 0
        fire_off = n_off > 0
        if fire_on.any():
            ref[fire_on] += n_on[fire_on] * c_on[fire_on]
        if fire_off.any():
            ref[fire_off] -= n_off[fire_off] * c_off[fire_off]
        if k > first:
            for mask, pol in ((fire_on, 1), (fire_off, -1)):
                yy, xx = np.nonzero(mask)
                if yy.size:
                    xs.append(xx.astype(np.uint16))
                    ys.append(yy.astype(np.uint16))
                    ts.append(np.full(yy.size, t[k] - t[first] - 0.5 * dt))
                    ps.append(np.full(yy.size, pol, np.int8))
    if not xs:
        empty = np.zeros(0)
        return empty.astype(np.uint16), empty.astype(np.uint16), empty, empty.astype(np.int8)
    x, y, tp, p = (np.concatenate(a) for a in (xs, ys, ts, ps))
    span = _FLICKER_PATTERN * period
    reps = int(np.ceil(duration_s / span))
    offsets = rng.uniform(0, span)   # the light's phase at the start of the recording
    t_all = (tp[None, :] + span * np.arange(reps)[:, None] - offsets).ravel()
    keep = (t_all >= 0) & (t_all <= duration_s)
    return (np.tile(x, reps)[keep], np.tile(y, reps)[keep], t_all[keep],
            np.tile(p, reps)[keep])
