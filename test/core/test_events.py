from hypothesis import given, settings, strategies as st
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


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(0, 3_000_000), min_size=2, max_size=400),
       st.lists(st.integers(1, 60), min_size=1, max_size=30), st.floats(0.0, 1.0),
       st.sampled_from([0.0, 0.25, 0.5]), st.integers(-2_000, 2_000),
       st.lists(st.integers(0, 399), max_size=3))
def test_a_cutter_started_mid_stream_cuts_the_same_windows(steps, splits, start, overlap,
                                                           base_shift_ns, gaps):
    """Given the stream's origin, a cutter that starts anywhere (an offline worker's
    share) makes the windows of one pass from there on: same indices and bounds, the same
    events with bit-identical times, whatever time base each batch was given, across
    gaps too."""
    step_ns = np.asarray(steps, np.int64) * 37
    step_ns[[g for g in gaps if g < len(step_ns)]] += 80_000_000     # > max_gap_s
    t = 1_700_000_000_000_000_000 + np.cumsum(step_ns)
    window_s = 0.004

    def cut(times, origin, shift):
        cutter = WindowCutter(window_s, overlap, origin_ns=origin, max_gap_s=0.05)
        out, k = [], 0
        for size in splits * (len(times) // sum(splits) + 1):
            chunk = times[k:k + size]
            k += size
            if len(chunk):
                x = (chunk // 37 % 10).astype(np.uint16)      # one pixel per event
                out += cutter.push(EventBatch.from_arrays(
                    x, x, chunk, x % 2, width=10, height=10, t0_ns=int(chunk[0]) + shift))
        return {w.index: w for w in out}

    base = int(t[0])
    whole = cut(t, None, 0)
    begin = int(start * (len(t) - 1))
    share = cut(t[begin:], base, base_shift_ns)

    def starts_in_share(w):
        # At or after the share's first event, and after every event it did not get (the
        # windows an offline worker keeps).
        start = base + round(w.t_start * 1e9)
        return begin == 0 or (start >= int(t[begin]) and start > int(t[begin - 1]))

    assert {i for i, w in whole.items() if starts_in_share(w)} == {
        i for i, w in share.items() if starts_in_share(w)}
    for index, w in share.items():
        if starts_in_share(w):
            ref = whole[index]
            assert (w.t_start, w.t_end) == (ref.t_start, ref.t_end)
            assert w.events.t0_ns == ref.events.t0_ns == base
            np.testing.assert_array_equal(w.events.t, ref.events.t)
            np.testing.assert_array_equal(w.events.x, ref.events.x)


def test_windows_across_a_gap_are_the_cutters():
    ms = 1_000_000
    t = np.r_[np.arange(0, 130 * ms, ms), np.arange(3000 * ms, 3400 * ms, ms)]
    whole = [(w.index, w.t_start, len(w.events)) for w in iter_windows(
        batch(t), window_s=0.1, overlap=0.5, max_gap_s=1.0)]
    cutter, live = WindowCutter(0.1, 0.5, max_gap_s=1.0), []
    for chunk in np.array_split(t, 9):
        live += [(w.index, w.t_start, len(w.events)) for w in cutter.push(batch(chunk))]
    assert live == whole and cutter.time_jumps == 1
    assert [i for i, *_ in whole][:4] == [0, 1, 2, 60]    # 0, 50, 100 ms; then 3 s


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


@settings(max_examples=60, deadline=None)
@given(st.lists(st.booleans(), max_size=300), st.integers(0, 2**32 - 1))
def test_select_keeps_the_masked_events_in_order(keep, seed):
    rng = np.random.default_rng(seed)
    n = len(keep)
    batch = EventBatch(rng.integers(0, 64, n), rng.integers(0, 48, n), np.sort(rng.random(n)),
                       rng.choice([-1, 1], n), 7, 64, 48)
    mask = np.array(keep, bool)
    chosen = batch.select(mask)
    for column in ('x', 'y', 't', 'p'):
        assert np.array_equal(getattr(chosen, column), getattr(batch, column)[mask])
    assert (chosen.t0_ns, chosen.width, chosen.height) == (7, 64, 48)
    with pytest.raises(IndexError, match='mask'):
        batch.select(np.ones(n + 1, bool))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 2_000_000), min_size=1, max_size=300),
       st.lists(st.integers(1, 299), max_size=6, unique=True),
       st.integers(-100_000, 2_100_000), st.integers(0, 1_000_000))
def test_a_window_between_two_times_holds_those_events_and_only_them(times, cuts, start, span):
    # Against a plain reference: the events of time-ordered batches (cut anywhere, each
    # with a base of its own) with start <= t < stop, as one window from start.
    from ibec3_ros.core.events import window_between
    t_ns = 1_700_000_000_000_000_000 + np.sort(np.array(times, dtype=np.int64))
    whole = batch(t_ns)
    edges = [0] + sorted(c for c in cuts if c < len(t_ns)) + [len(t_ns)]
    parts = [whole.slice(a, b).rebased(int(t_ns[a])) for a, b in zip(edges[:-1], edges[1:])
             if b > a]
    lo = int(t_ns[0]) + start
    hi = lo + span
    keep = (t_ns >= lo) & (t_ns < hi)
    window = window_between(parts, lo, hi, 7)
    if not keep.any():
        assert window is None
        return
    ev = window.events
    assert window.index == 7 and ev.t0_ns == lo and abs(window.t_ref_ns - lo - span / 2) <= 1
    np.testing.assert_array_equal(ev.x, whole.x[keep])
    np.testing.assert_array_equal(ev.p, whole.p[keep])
    got_ns = lo + np.round(ev.t * 1e9).astype(np.int64)
    np.testing.assert_array_equal(got_ns, t_ns[keep])
    assert window.t_end == pytest.approx(span * 1e-9) and not np.shares_memory(ev.x, whole.x)
