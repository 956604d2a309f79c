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
    (dict(x=[10]), 'outside'), (dict(t=[5, 4]), 'decrease'), (dict(y=[0, 0]), 'one length'),
    (dict(width=0), 'positive')])
def test_invalid_events_raise(bad, match):
    x = bad.get('x', [0] * len(bad.get('t', [0])))
    t = bad.get('t', [0])
    with pytest.raises(EventDataError, match=match):
        EventBatch.from_arrays(x, bad.get('y', [0] * len(x)), t, [1] * len(x),
                               width=bad.get('width', 10), height=10)


def test_non_finite_times_and_signed_polarities():
    b = EventBatch(np.zeros(2, np.uint16), np.zeros(2, np.uint16), np.array([0.0, np.nan]),
                   np.ones(2, np.int8), 0, 4, 4)
    with pytest.raises(EventDataError, match='not finite'):
        b.validate()
    signed = EventBatch.from_arrays([0, 1], [0, 1], [0, 1], [-1, 1], width=4, height=4)
    assert signed.p.tolist() == [-1, 1] and signed.duration_s == pytest.approx(1e-9)
    assert EventBatch.empty(4, 4).duration_s == 0.0
    EventBatch.empty(4, 4).validate()


def test_bad_window_arguments_and_short_streams():
    with pytest.raises(ValueError, match='window_s'):
        list(iter_windows(batch([0, 1]), window_s=0))
    with pytest.raises(ValueError, match='overlap'):
        list(iter_windows(batch([0, 1]), window_s=0.1, overlap=1.0))
    with pytest.raises(ValueError, match='window_s'):
        WindowCutter(0.1, overlap=-0.1)
    assert list(iter_windows(EventBatch.empty(4, 4), window_s=0.1)) == []
    assert list(iter_windows(batch([0, 10 ** 6]), window_s=0.1)) == []   # shorter than one
    assert WindowCutter(0.1).push(EventBatch.empty(4, 4)) == []


def test_concatenate_refuses_nothing_and_mixed_sensors():
    with pytest.raises(EventDataError, match='nothing'):
        concatenate([])
    with pytest.raises(EventDataError, match='sensor sizes'):
        concatenate([batch([0]), batch([1], width=20)])


def test_cutter_sorts_late_events_into_their_window():
    """Events up to the tolerance before the previous batch's end go where they belong."""
    ms = 1_000_000
    cutter = WindowCutter(0.1, 0.0, backwards_tolerance_s=0.005)
    windows = cutter.push(batch(np.arange(0, 150 * ms, ms)))
    windows += cutter.push(batch(np.array([147 * ms + 500_000, 148 * ms + 200_000])))
    windows += cutter.push(batch(np.arange(150 * ms, 320 * ms, ms)))
    assert cutter.unsorted_batches == 1 and cutter.time_resets == 0
    assert [len(w.events) for w in windows] == [100, 102, 100]
    assert all(np.all(np.diff(w.events.t) >= 0) for w in windows)


def test_cutter_starts_over_when_the_sensor_changes():
    ms = 1_000_000
    cutter = WindowCutter(0.1)
    cutter.push(batch(np.arange(0, 50 * ms, ms)))
    windows = cutter.push(batch(np.arange(50 * ms, 260 * ms, ms), width=20, height=20))
    assert windows[0].events.width == 20 and windows[0].t_ref_ns == 100 * ms   # 50-150 ms
    assert all(len(w.events) == 100 for w in windows)


def test_cutter_drops_old_pending_events():
    ms = 1_000_000
    cutter = WindowCutter(0.1)
    assert cutter.drop_before(10 * ms) == 0                       # nothing pending
    cutter.push(batch(np.arange(0, 80 * ms, ms)))
    assert cutter.drop_before(50 * ms) == 50 and cutter.pending_events == 30
    windows = cutter.push(batch(np.arange(80 * ms, 300 * ms, ms)))
    assert windows[0].t_start == pytest.approx(0.1)               # the next whole window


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
