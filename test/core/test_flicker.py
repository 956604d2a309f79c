"""Lamp flicker: the simulator's flickering light, and the pipeline's notch that removes
its events from each window."""

from dataclasses import replace

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.events import EventBatch, EventWindow, iter_windows
from ibec3_ros.core.flicker import find_flicker, phase_notch
from ibec3_ros.core.pipeline import CalibrationSession, process_window
from ibec3_ros.sim.sensor import SENSOR_PRESETS, _flicker_events, pixel_thresholds

SHAPE = (260, 346)


def lamp_events(duration_s, *, hz=100.0, depth=0.35, seed=0):
    """The flicker events of the ``flicker`` preset's sensor alone, sorted."""
    sensor = replace(SENSOR_PRESETS['flicker'], flicker_hz=hz, flicker_depth=depth)
    rng = np.random.default_rng(seed)
    c_on, c_off = pixel_thresholds(sensor, SHAPE, rng)
    x, y, t, p = _flicker_events(sensor, c_on, c_off, duration_s, rng)
    order = np.argsort(t, kind='stable')
    return x[order], y[order], t[order], p[order]


def test_the_lamp_fires_on_rising_and_off_falling_light_at_its_frequency():
    x, y, t, p = lamp_events(0.2)
    assert 2e5 < len(t) < 2e6            # 1-10 M events/s: a strong but readable flicker
    assert 0.2 < np.mean(p > 0) < 0.5    # ON thresholds above OFF ones: fewer ON events
    # Every firing pixel repeats each period: the rate's spectrum has its line at 100 Hz.
    rate = np.bincount((t / 1e-4).astype(int), minlength=2000)[:2000]
    spectrum = np.abs(np.fft.rfft(rate - rate.mean()))
    freq = np.fft.rfftfreq(2000, 1e-4)
    assert freq[np.argmax(spectrum[1:]) + 1] in (100.0, 200.0, 300.0)
    # ON while the light rises, OFF while it falls: the polarities occupy different
    # halves of the period (their mean phases half a period apart, within a quarter).
    angle = 2 * np.pi * t / 0.01
    on = np.angle(np.mean(np.exp(1j * angle[p > 0])))
    off = np.angle(np.mean(np.exp(1j * angle[p < 0])))
    assert abs(abs(np.angle(np.exp(1j * (on - off)))) - np.pi) < np.pi / 4


def test_steady_or_shallow_light_makes_no_flicker_events():
    assert len(lamp_events(0.1, depth=0.0)[2]) == 0
    # A few % of flicker (a good LED driver) stays below every pixel's thresholds.
    assert len(lamp_events(0.1, depth=0.05)[2]) == 0


def board_plus_lamp(sim, t0, t1, **lamp):
    """The events of a simulated board in [t0, t1) with a lamp's on top, and which are the
    lamp's."""
    ev = sim.events
    a, b = np.searchsorted(ev.t, [t0, t1])
    lx, ly, lt, lp = lamp_events(t1 - t0, **lamp)
    lt = lt + t0
    x = np.concatenate([ev.x[a:b], lx])
    y = np.concatenate([ev.y[a:b], ly])
    t = np.concatenate([ev.t[a:b], lt])
    p = np.concatenate([ev.p[a:b], lp])
    lamp_mask = np.concatenate([np.zeros(b - a, bool), np.ones(lt.size, bool)])
    order = np.argsort(t, kind='stable')
    batch = EventBatch(x[order], y[order], t[order], p[order], ev.t0_ns, ev.width, ev.height)
    return batch, lamp_mask[order]


@pytest.mark.parametrize('hz', [100.0, 120.0])
def test_the_notch_removes_the_lamp_and_an_even_share_of_the_board(sim_recording, hz):
    batch, lamp = board_plus_lamp(sim_recording, 2.0, 2.1, hz=hz, seed=int(hz))
    found = find_flicker(batch.t, batch.p)
    assert found.frequency_hz == hz
    removed = found.flicker
    assert np.mean(removed[lamp]) > 0.9
    board = ~lamp
    assert np.mean(removed[board]) < 0.5
    # The board's events are removed evenly over the window (a notch in time, not a
    # choice of pixels): in each tenth of the window about the same share.
    tenths = ((batch.t[board] - 2.0) / 0.01).astype(int).clip(0, 9)
    share = np.bincount(tenths, removed[board], 10) / np.bincount(tenths, minlength=10)
    assert np.ptp(share) < 0.15


def test_no_flicker_no_removal(sim_recording):
    ev = sim_recording.events
    for t0 in (1.0, 3.0, 5.0):
        a, b = np.searchsorted(ev.t, [t0, t0 + 0.1])
        found = find_flicker(ev.t[a:b], ev.p[a:b])
        assert found.frequency_hz is None and found.removed == 0


def plain_notch(t, p, period, bin_s, factor):
    """phase_notch written out event by event."""
    phases = max(4, int(round(period / bin_s)))
    counts = [[0] * phases, [0] * phases]
    bins = []
    for ti, pi in zip(t, p):
        k = min(int((ti / period % 1.0) * phases), phases - 1)
        counts[int(pi > 0)][k] += 1
        bins.append((int(pi > 0), k))
    quiet = [max(float(np.percentile(c, 25)), 1.0) for c in counts]
    return np.array([counts[pol][k] > factor * quiet[pol] for pol, k in bins], bool)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 0.2), st.sampled_from([-1, 1])), max_size=300),
       st.sampled_from([1 / 100, 1 / 120]), st.sampled_from([0.5e-3, 1e-3]),
       st.floats(1.0, 4.0))
def test_phase_notch_equals_the_plain_count(events, period, bin_s, factor):
    t = np.array([e[0] for e in events], float)
    p = np.array([e[1] for e in events], np.int8)
    got = phase_notch(t, p, period, bin_s=bin_s, factor=factor)
    np.testing.assert_array_equal(got, plain_notch(t, p, period, bin_s, factor))


def test_windows_count_the_flicker_and_off_keeps_every_event(sim_recording):
    batch, lamp = board_plus_lamp(sim_recording, 3.0, 3.1)
    window = EventWindow(0, 3.0, 3.1, batch)
    cfg = Ibec3Config()
    result = process_window(window, cfg)
    assert result.flicker_hz == 100.0
    assert result.flicker_removed >= 0.9 * lamp.sum()
    assert result.n_events == len(batch)     # counted as received
    off = process_window(window, cfg.updated(flicker_filter='off'))
    assert off.flicker_hz is None and off.flicker_removed == 0
    session = CalibrationSession(cfg, batch.width, batch.height)
    session.record(result)
    session.record(off)
    assert session.stats.flicker_windows == 1
    assert session.stats.flicker_events_removed == result.flicker_removed


def test_a_board_under_a_flickering_lamp_is_still_calibrated(sim_recording):
    """4 s of the simulated board with a lamp flickering over the whole scene: with the
    notch the windows are accepted as without the lamp; without it the haze of the lamp's
    events blurs most of them away."""
    ev = sim_recording.events
    batch, _ = board_plus_lamp(sim_recording, 0.0, 4.0)
    cfg = Ibec3Config()
    accepted = {}
    for name, events, filt in (('clean', ev.slice(0, int(np.searchsorted(ev.t, 4.0))), 'auto'),
                               ('notch', batch, 'auto'), ('no notch', batch, 'off')):
        session = CalibrationSession(cfg.updated(flicker_filter=filt), ev.width, ev.height)
        for window in iter_windows(events, window_s=cfg.window_s, overlap=cfg.window_overlap):
            session.process(window)
        accepted[name] = session.stats.windows_accepted
    assert accepted['clean'] >= 10
    assert accepted['notch'] >= 0.6 * accepted['clean']
    assert accepted['no notch'] < 0.5 * accepted['notch']


@pytest.mark.parametrize('toggles_per_s', [30.0, 60.0])
def test_a_flashing_screen_is_not_a_lamp(toggles_per_s):
    """A screen's toggles are periodic too, and their harmonics fall on 60 and 120 Hz; but
    each polarity comes only every second toggle."""
    rng = np.random.default_rng(7)
    k = np.arange(int(0.1 * toggles_per_s))
    t = np.concatenate([rng.normal(ki / toggles_per_s, 2e-4, 20000) for ki in k])
    p = np.repeat(np.where(k % 2 == 0, 1, -1), 20000).astype(np.int8)
    noise = rng.uniform(0, 0.1, 5000)
    t = np.concatenate([t, noise])
    p = np.concatenate([p, rng.choice(np.array([-1, 1], np.int8), 5000)])
    order = np.argsort(t)
    assert find_flicker(t[order], p[order]).frequency_hz is None
