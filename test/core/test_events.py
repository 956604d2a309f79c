import numpy as np
import pytest

from ibec3_ros.core.events import EventBatch, WindowCutter, concatenate, iter_windows
from ibec3_ros.errors import EventDataError


def batch(t_ns, width=10, height=10, t0=None):
    n = len(t_ns)
    return EventBatch.from_arrays(np.arange(n) % width, np.arange(n) % height, t_ns,
                                  np.arange(n) % 2, width=width, height=height, t0_ns=t0)


def test_times_keep_nanoseconds_after_a_day():
    base = 1_700_000_000_000_000_000 + 86_400 * 10 ** 9
    b = batch([base, base + 1, base + 1001])
    assert b.t.dtype == np.float64
    np.testing.assert_allclose(b.t, [0.0, 1e-9, 1.001e-6], rtol=0, atol=1e-15)


@pytest.mark.parametrize('bad, match', [
    (dict(x=[10]), 'outside'), (dict(t=[5, 4]), 'decrease')])
def test_invalid_events_raise(bad, match):
    x = bad.get('x', [0] * len(bad.get('t', [0])))
    t = bad.get('t', [0])
    with pytest.raises(EventDataError, match=match):
        EventBatch.from_arrays(x, [0] * len(x), t, [1] * len(x), width=10, height=10)


def test_windows_cover_the_stream_with_overlap():
    t = np.arange(0, 1_000_000_000, 1_000_000)  # 1000 events, 1 ms apart
    wins = list(iter_windows(batch(t), window_s=0.1, overlap=0.5))
    assert len(wins) == 18
    assert all(len(w.events) == 100 for w in wins)
    assert wins[1].t_start == pytest.approx(0.05)
    assert wins[0].t_ref == pytest.approx(0.05)


def test_cutter_matches_offline_windows_across_batches():
    t = np.arange(0, 2_000_000_000, 500_000)
    offline = list(iter_windows(batch(t), window_s=0.1, overlap=0.5))
    cutter = WindowCutter(0.1, 0.5)
    live = []
    for chunk in np.array_split(t, 37):
        live += cutter.push(batch(chunk))
    assert len(live) == len(offline)
    for a, b in zip(live, offline):
        assert a.t_ref_ns == b.t_ref_ns
        assert len(a.events) == len(b.events)


def test_cutter_survives_backwards_time_and_jumps():
    cutter = WindowCutter(0.1, 0.0, max_gap_s=1.0)
    s = 10 ** 9
    assert cutter.push(batch(np.arange(0, s // 2, 1_000_000)))
    assert cutter.push(batch(np.arange(s // 4, s // 3, 1_000_000))) == []  # went back
    assert cutter.time_resets == 1
    cutter.push(batch(np.arange(s, 2 * s, 1_000_000)))
    cutter.push(batch(np.arange(20 * s, 21 * s, 1_000_000)))  # 18 s gap
    assert cutter.time_jumps == 1


def test_cutter_sorts_shuffled_batches():
    cutter = WindowCutter(0.1, 0.0)
    t = np.arange(0, 10 ** 9, 1_000_000)
    rng = np.random.default_rng(0)
    shuffled = t.copy()
    rng.shuffle(shuffled)
    b = EventBatch.from_arrays(np.zeros(t.size), np.zeros(t.size), shuffled, np.ones(t.size),
                               width=4, height=4, t0_ns=0, check=False)
    wins = cutter.push(b)
    assert cutter.unsorted_batches == 1
    assert sum(len(w.events) for w in wins) == 900


def test_concatenate_rebases():
    a = batch([0, 10])
    b = batch([1_000_000_000, 1_000_000_010])
    joined = concatenate([a, b])
    np.testing.assert_allclose(joined.t, [0, 1e-8, 1.0, 1.0 + 1e-8])
