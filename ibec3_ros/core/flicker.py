"""Mains flicker: the events a flickering lamp makes, found and removed per window.

Lamps on an AC supply flicker at twice the mains frequency (100 Hz on 50 Hz grids,
120 Hz on 60 Hz ones; lamps that flicker at 50 or 60 Hz are not looked for, see
:data:`FLICKER_FREQUENCIES_HZ`). The flicker changes the log intensity of every pixel by the same
amount whatever its reflectance, so the pixels whose swing exceeds their thresholds fire
at the same phases of every period, all over the image: ON events while the light
rises, OFF events while it falls. Those events do not move with the board: in a waved
board's window they lay a haze over its IWE that no motion sharpens, and in a still
one they make the event rate periodic, like a flashing screen.

A window is searched in two steps. The event rate (0.25 ms bins) is cheap to test: a
flickering scene puts a line at the flicker frequency. Only then are the events binned
by their phase in the flicker period, per polarity: a moving board's events fall at
every phase alike, the lamp's pile up at a few. Every event of a
polarity in a phase bin that holds more than :data:`FLICKER_NOTCH_FACTOR` times the
polarity's quiet level (the lower quartile of its bins) is removed: a notch in time.
It removes the board's events in those bins too, but evenly over the window's motion,
so their IWE keeps its shape and only loses weight; a filter that chose events by
pixel would remove the bursts behind a darkening edge preferentially and shift it.
A screen flashing a board toggles at a few tens of Hz, and the harmonics of its event
rate can fall on a mains frequency: a line is not taken for a lamp when the rate's own
period (:func:`~.flashing.flash_period`) is longer than the line's, nor unless the
notched events of both polarities come in (nearly) every period of it (a screen's repeat
only every second toggle). A screen toggling 100-120 times a second would still look like
a lamp: keep ``ibec3 pattern --rate`` at 60 or less.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .flashing import event_rate, flash_period

__all__ = ['FLICKER_FREQUENCIES_HZ', 'FLICKER_BIN_S', 'FLICKER_NOTCH_FACTOR', 'FlickerFilter',
           'find_flicker', 'phase_notch']

# Twice the mains frequency of 50 and 60 Hz grids. Not the mains frequency itself (lamps
# lit on one half-wave only): a screen flashing a board at 30 Hz, or at 60 Hz, puts
# strong lines there, and its events spread over much of each period.
FLICKER_FREQUENCIES_HZ = (120.0, 100.0)
# Phase bin of the notch, seconds (about 20 bins per period).
FLICKER_BIN_S = 0.5e-3
# A phase bin is the lamp's when it holds this many times the quiet level.
FLICKER_NOTCH_FACTOR = 2.0
# Rate bins of the spectral test, seconds.
_RATE_BIN_S = 0.25e-3
# A line: power at a flicker frequency over the median power of the spectrum between
# 50 Hz and 2 kHz.
_MIN_LINE_RATIO = 8.0
# Fewest events in the notch, as a share of the window, for it to count as flickering
# (a spectral line of a few events is not worth removing anything for).
_MIN_SHARE = 0.02


@dataclass(frozen=True)
class FlickerFilter:
    """What :func:`find_flicker` found in one window.

    Attributes
    ----------
    frequency_hz : float or None
        Flicker frequency, Hz; None: no flicker.
    flicker : (N,) bool ndarray or None
        The window's events in the notch (None without flicker).
    """

    frequency_hz: float | None
    flicker: np.ndarray | None = None

    @property
    def removed(self) -> int:
        """Events in the notch."""
        return 0 if self.flicker is None else int(np.count_nonzero(self.flicker))


def _spectral_lines(t_s: np.ndarray, frequencies_hz: tuple[float, ...]) -> list[float]:
    """The candidate frequencies whose line stands out of the event rate's spectrum,
    strongest first."""
    n_bins = int((t_s[-1] - t_s[0]) / _RATE_BIN_S)
    if n_bins < 64:
        return []
    rate = event_rate(t_s, float(t_s[0]), _RATE_BIN_S, n_bins)
    power = np.abs(np.fft.rfft(rate * np.hanning(n_bins))) ** 2
    freq = np.fft.rfftfreq(n_bins, _RATE_BIN_S)
    floor = float(np.median(power[(freq >= 50.0) & (freq <= 2000.0)]))
    if not floor > 0:
        return []
    found = []
    for f in frequencies_hz:
        ratio = power[int(np.argmin(np.abs(freq - f)))] / floor
        if ratio >= _MIN_LINE_RATIO:
            found.append((ratio, f))
    return [f for _, f in sorted(found, reverse=True)]


def phase_notch(t_s: np.ndarray, p: np.ndarray, period_s: float, *,
                bin_s: float = FLICKER_BIN_S, factor: float = FLICKER_NOTCH_FACTOR
                ) -> np.ndarray:
    """Events in the phase bins where one polarity piles up (see the module's text).

    Parameters
    ----------
    t_s : (N,) float ndarray
        Event times, seconds.
    p : (N,) int ndarray
        Polarities (sign).
    period_s : float
        Flicker period, seconds.
    bin_s : float
        Phase bin, seconds.
    factor : float
        A bin holding more than ``factor`` times the polarity's lower quartile of bins is
        notched.

    Returns
    -------
    (N,) bool ndarray
        True for the events in the notch.
    """
    if len(t_s) == 0:
        return np.zeros(0, bool)
    phases = max(4, int(round(period_s / bin_s)))
    phase = (np.mod(np.asarray(t_s, np.float64) / period_s, 1.0) * phases).astype(np.int64)
    np.minimum(phase, phases - 1, out=phase)
    on = (np.asarray(p) > 0).astype(np.int64)
    key = on * phases + phase
    counts = np.bincount(key, minlength=2 * phases).reshape(2, phases).astype(np.float64)
    quiet = np.percentile(counts, 25, axis=1, keepdims=True)
    notched = counts > factor * np.maximum(quiet, 1.0)
    return notched.ravel()[key]


def find_flicker(t_s: np.ndarray, p: np.ndarray, *,
                 frequencies_hz: tuple[float, ...] = FLICKER_FREQUENCIES_HZ) -> FlickerFilter:
    """Find a window's lamp flicker and the events to remove (see the module's text).

    Parameters
    ----------
    t_s : (N,) float ndarray
        Sorted event times, seconds.
    p : (N,) int ndarray
        Polarities.
    frequencies_hz : tuple of float
        Flicker frequencies looked for, Hz.

    Returns
    -------
    FlickerFilter
    """
    if len(t_s) < 64:
        return FlickerFilter(None)
    t = np.asarray(t_s, np.float64)
    lines = _spectral_lines(t, frequencies_hz)
    if not lines:
        return FlickerFilter(None)
    # The rate's own period: a flashing screen's toggles repeat more slowly than these
    # frequencies, which are its harmonics then (a 30 Hz screen's 60 and 120 Hz).
    rate_period = flash_period(t, float(t[0]), float(t[-1]))
    on = np.asarray(p) > 0
    for f in lines:
        if rate_period.periodic and rate_period.period_s > 1.5 / f:
            continue
        notch = phase_notch(t, p, 1.0 / f)
        if np.count_nonzero(notch) < _MIN_SHARE * len(t):
            continue
        # A lamp fires both polarities in every period; a flashing screen's toggles (whose
        # harmonics can fall on these frequencies) repeat each polarity only every few.
        period_index = np.floor((t - t[0]) * f).astype(np.int64)
        if all(_every_period(period_index[notch & polarity]) for polarity in (on, ~on)):
            return FlickerFilter(f, notch)
    return FlickerFilter(None)


def _every_period(period_index: np.ndarray) -> bool:
    """Whether events come in (nearly) every whole period of the span, not every second
    or fourth one (the first and last periods are partial and left out)."""
    counts = np.bincount(period_index)[1:-1]
    return counts.size >= 3 and bool(np.mean(counts >= 0.25 * counts.mean()) >= 0.8)
