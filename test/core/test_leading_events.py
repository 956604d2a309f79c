"""The leading event of each burst, and the pipeline's second try with them on a lens of
small squares and a lagging photoreceptor."""

from hypothesis import given, settings, strategies as st
import numpy as np

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.events import EventBatch, iter_windows, leading_events
from ibec3_ros.core.pipeline import process_window
from ibec3_ros.core.simulator import preset, simulate


def plain_leading(x, y, t, p, gap):
    """leading_events written out: walk the events in time order per pixel and polarity."""
    last = {}
    keep = []
    for xi, yi, ti, pi in zip(x, y, t, p):
        key = (int(xi), int(yi), int(pi) > 0)
        keep.append(key not in last or ti - last[key] > gap)
        last[key] = ti
    return np.array(keep, bool)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 2), st.floats(0, 0.05),
                          st.sampled_from([-1, 1])), max_size=200),
       st.sampled_from([0.0, 1e-3, 5e-3]))
def test_leading_events_equal_the_plain_walk(events, gap):
    events = sorted(events, key=lambda e: e[2])
    x = np.array([e[0] for e in events], np.uint16)
    y = np.array([e[1] for e in events], np.uint16)
    t = np.array([e[2] for e in events], float)
    p = np.array([e[3] for e in events], np.int8)
    out = leading_events(EventBatch(x, y, t, p, 0, 4, 3), gap)
    keep = plain_leading(x, y, t, p, gap)
    np.testing.assert_array_equal(out.t, t[keep])
    np.testing.assert_array_equal(out.x, x[keep])
    np.testing.assert_array_equal(out.p, p[keep])


def test_the_second_try_recovers_windows_of_small_lagging_squares():
    """A fisheye lens (squares a few pixels wide) and the indoor sensor (a darkening
    pixel's events spread over milliseconds): the retry on leading events accepts windows
    the full events lose."""
    sim = simulate(preset('davis346_fisheye', duration_s=4.0, seed=1, sensor='indoor'))
    cfg = Ibec3Config(distortion_model='equidistant')
    windows = list(iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap))
    without = [process_window(w, cfg.updated(burst_retry_gap_s=0.0)) for w in windows]
    with_retry = [process_window(w, cfg) for w in windows]
    n_without = sum(r.accepted for r in without)
    n_with = sum(r.accepted for r in with_retry)
    assert sum(r.leading_events for r in with_retry) >= 3
    assert n_with >= n_without + 3
    # The retry only adds: a window accepted on all its events keeps that verdict.
    for a, b in zip(without, with_retry):
        if a.accepted:
            assert b.accepted and not b.leading_events
