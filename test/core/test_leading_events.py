"""The leading event of each burst, and the pipeline's second try with them on a lens of
small squares and a lagging photoreceptor."""

import statistics

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.events import (BURST_SPACING_FACTOR, EventBatch, find_bursts,
                                   iter_windows, leading_events)
from ibec3_ros.core.pipeline import MIN_BURST_SPREAD_PX, process_window
from ibec3_ros.sim import preset, simulate


def plain_leading(x, y, t, p, gap):
    """leading_events written out: walk the events in time order per pixel and polarity,
    once for the spacing of each pixel's events, once to keep the first of each burst."""
    last, spacing = {}, []
    for xi, yi, ti, pi in zip(x, y, t, p):
        key = (int(xi), int(yi), int(pi) > 0)
        if key in last:
            spacing.append(ti - last[key])
        last[key] = ti
    if spacing:
        gap = max(gap, BURST_SPACING_FACTOR * statistics.median(spacing))
    last, keep, first, durations = {}, [], {}, []
    for xi, yi, ti, pi in zip(x, y, t, p):
        key = (int(xi), int(yi), int(pi) > 0)
        opens = key not in last or ti - last[key] > gap
        keep.append(opens)
        if opens:
            first[key] = [ti, 1]
            durations.append(first[key])
        else:
            first[key][1] += 1
            first[key].append(ti)
        last[key] = ti
    spans = [b[-1] - b[0] for b in durations if b[1] > 1]
    return np.array(keep, bool), statistics.median(spans) if spans else 0.0


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 2), st.floats(0, 0.05),
                          st.sampled_from([-1, 1])), max_size=200),
       st.sampled_from([0.0, 1e-3, 5e-3, 0.1]), st.sampled_from(['1', '0']))
def test_leading_events_equal_the_plain_walk(events, gap, native):
    """The compiled kernel and numpy, each against the plain walk."""
    import os
    os.environ['IBEC3_NATIVE'] = native
    try:
        _check_against_plain_walk(events, gap)
    finally:
        os.environ.pop('IBEC3_NATIVE')


def _check_against_plain_walk(events, gap):
    events = sorted(events, key=lambda e: e[2])
    x = np.array([e[0] for e in events], np.uint16)
    y = np.array([e[1] for e in events], np.uint16)
    t = np.array([e[2] for e in events], float)
    p = np.array([e[3] for e in events], np.int8)
    batch = EventBatch(x, y, t, p, 0, 4, 3)
    out = leading_events(batch, gap)
    keep, duration = plain_leading(x, y, t, p, gap)
    assert find_bursts(batch, gap).duration_s == duration
    np.testing.assert_array_equal(out.t, t[keep])
    np.testing.assert_array_equal(out.x, x[keep])
    np.testing.assert_array_equal(out.p, p[keep])


def test_the_burst_gap_follows_a_slow_photoreceptor():
    """Dim light: a burst's events 6 ms apart (more than the 5 ms gap) still count as
    one burst, since the gap grows with the spacing of the window's pixel events."""
    pixels, per_burst = 100, 8
    x = np.repeat(np.arange(pixels), per_burst).astype(np.uint16)
    t = np.repeat(np.linspace(0, 0.03, pixels), per_burst) + np.tile(
        0.006 * np.arange(per_burst), pixels)
    order = np.argsort(t, kind='stable')
    batch = EventBatch(x[order], np.zeros(x.size, np.uint16), t[order],
                       -np.ones(x.size, np.int8), 0, pixels, 1)
    lead = leading_events(batch, 0.005)
    assert len(lead) == pixels and np.array_equal(np.sort(lead.x), np.arange(pixels))
    assert np.allclose(np.sort(lead.t), np.linspace(0, 0.03, pixels))


def test_the_second_try_recovers_windows_of_small_lagging_squares():
    """A fisheye lens (squares a few pixels wide) and the indoor sensor (a darkening
    pixel's events spread over milliseconds): the retry on leading events accepts windows
    the full events lose. One recording (seed 2: 6 of its 53 windows recovered, 14 -> 20
    accepted, on December 20; on seed 1 the curved-grid detector keeps all but two such
    windows on the first try already, and its 40 s of simulation would add little)."""
    cfg = Ibec3Config(distortion_model='equidistant')
    sim = simulate(preset('davis346_fisheye', duration_s=4.0, seed=2, sensor='indoor'))
    windows = list(iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap))
    without = [process_window(w, cfg.updated(burst_retry_gap_s=0.0)) for w in windows]
    with_retry = [process_window(w, cfg) for w in windows]
    n_without = sum(r.accepted for r in without)
    n_with = sum(r.accepted for r in with_retry)
    assert sum(r.leading_events for r in with_retry) >= 3
    assert n_with >= n_without + 3
    spreads = [r.burst_spread_px for r in with_retry if r.burst_spread_px is not None]
    assert np.median(spreads) > 1.0     # the lag trails the edges: the retry runs
    # The retry only adds: a window accepted on all its events keeps that verdict.
    for a, b in zip(without, with_retry):
        if a.accepted:
            assert b.accepted and not b.leading_events


def test_no_second_try_where_the_bursts_do_not_trail_their_edges():
    """An ideal sensor's bursts last while the edge crosses the pixel (under a pixel's
    travel): leading events have nothing to sharpen there, and the retry's views were
    biased (a fast-waved board: 0.35 % in focal length), so it is not run."""
    sim = simulate(preset('davis346_paper', duration_s=1.5, seed=3))
    cfg = Ibec3Config()
    windows = iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap)
    results = [process_window(w, cfg) for w in windows]
    spreads = [r.burst_spread_px for r in results if r.burst_spread_px is not None]
    assert spreads and max(spreads) < MIN_BURST_SPREAD_PX
    assert not any(r.leading_events for r in results)
    assert all('retry' in r.timings_ms for r in results if r.burst_spread_px is not None)


def test_the_retry_reads_the_bursts_of_every_event_received(monkeypatch):
    """A window thinned to max_window_events is fitted on every k-th event, but its
    bursts are found among all its events: thinning cuts into bursts, and a later event
    of a burst would pass for its leading one (on fast waving with the indoor sensor,
    half the windows the retry recovers were lost so)."""
    from ibec3_ros.core import pipeline
    sim = simulate(preset('davis346_fisheye', duration_s=1.5, seed=1, sensor='indoor'))
    cfg = Ibec3Config(distortion_model='equidistant')
    windows = list(iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap))
    retried = next(w for w in windows if process_window(w, cfg).burst_spread_px is not None)
    seen = []
    real = pipeline.find_bursts

    def spy(events, gap_s):
        seen.append(len(events))
        return real(events, gap_s)
    monkeypatch.setattr(pipeline, 'find_bursts', spy)
    thin = cfg.updated(max_window_events=len(retried.events) // 3)
    result = process_window(retried, thin)
    assert result.burst_spread_px is not None and result.n_events == len(retried.events)
    assert seen == [len(retried.events)]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.floats(-1e6, 1e6), st.sampled_from([0.0, 1e-3, 2.5e-3])),
                min_size=1, max_size=60))
def test_the_quick_median_is_numpys(values):
    """find_bursts's median of the spacings and durations (one partition, not numpy's
    two) is np.median's to the last bit, odd and even counts, ties included."""
    from ibec3_ros.core.events import _median_in_place
    array = np.array(values, np.float64)
    expected = float(np.median(array))
    assert _median_in_place(array.copy()) == expected


def test_the_burst_kernels_refuse_what_they_cannot_follow():
    """Links that do not point back to an earlier event, and arrays of the wrong type or
    length, are errors (never a read outside the arrays)."""
    from ibec3_ros.core.kernels import kernels
    compiled = kernels()
    if compiled is None:
        pytest.skip('the compiled kernels are not built here')
    t = np.array([0.0, 0.001, 0.002])
    for links in ([-1, 1, 0], [-1, 0, 5], [-2, 0, 1]):
        with pytest.raises(ValueError, match='earlier event'):
            compiled.burst_leading(np.array(links, np.int32), t, 0.005)
    with pytest.raises(TypeError):
        compiled.burst_leading(np.array([-1, 0], np.int64), t[:2], 0.005)
    with pytest.raises(TypeError):
        compiled.burst_leading(np.array([-1, 0], np.int32), t, 0.005)
    leading, durations = compiled.burst_leading(np.array([-1, 0, 1], np.int32), t, 0.005)
    assert leading.tolist() == [True, False, False] and durations.tolist() == [0.002]
