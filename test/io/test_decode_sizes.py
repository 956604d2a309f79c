"""The stream decoder's bookkeeping at its edges: which declared sensor sizes are believed,
when a new one takes over, and how sequence numbers count lost packets and restarts."""

import numpy as np
import pytest

from ibec3_ros.config import MAX_SENSOR_SIDE
from ibec3_ros.io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET, serialize_dvs_event_array, \
    serialize_event_packet
from ibec3_ros.io.native import available as native_available
from ibec3_ros.io.decode import (MAX_SEQ_GAP, SIZE_CONFIRMATIONS, _FIT_FRACTION,
                                 EventStreamDecoder)

ALL_INSIDE = (lambda w, h: 1.0)   # noqa: E731 (a message whose events all fit)


def decoder():
    return EventStreamDecoder(EVENT_PACKET)


@pytest.mark.parametrize('size,limit', [
    ((1, 1), (65536, 65536)),                           # the smallest sensor
    ((MAX_SENSOR_SIDE, MAX_SENSOR_SIDE), (65536, 65536)),
    ((640, 480), (640, 480)),                           # as large as the encoding allows
    ((600, 300), (640, 480)),                           # each side against its own limit
    ((300, 600), (480, 640)),
])
def test_sizes_within_the_bounds_are_believed(size, limit):
    d = decoder()
    assert d._size_for(size, limit, ALL_INSIDE) == (size, '')
    assert (d.width, d.height) == size and d.counters.invalid_sizes == 0


@pytest.mark.parametrize('size,limit', [
    ((0, 10), (65536, 65536)), ((10, 0), (65536, 65536)),
    ((MAX_SENSOR_SIDE + 1, 10), (65536, 65536)), ((10, MAX_SENSOR_SIDE + 1), (65536, 65536)),
    ((641, 480), (640, 480)), ((640, 481), (640, 480)),
])
def test_sizes_past_the_bounds_are_counted_and_dropped(size, limit):
    d = decoder()
    assert d._size_for(size, limit, ALL_INSIDE) == (None, 'no_sensor_size')
    assert d._size_for(size, limit, ALL_INSIDE) == (None, 'no_sensor_size')
    assert d.counters.invalid_sizes == 2 and d.width == 0


def test_a_size_is_believed_when_enough_events_fit_it():
    d = decoder()
    assert d._size_for((64, 48), (65536, 65536), lambda w, h: _FIT_FRACTION) == ((64, 48), '')
    d = decoder()
    assert d._size_for((64, 48), (65536, 65536), lambda w, h: _FIT_FRACTION - 0.01) == \
        (None, 'no_sensor_size')


def test_a_new_size_takes_over_after_enough_messages_in_a_row():
    d = decoder()
    limit = (65536, 65536)
    assert d._size_for((346, 260), limit, ALL_INSIDE) == ((346, 260), '')
    # Another size seen a few times, then a third one: the count starts again for it.
    for _ in range(SIZE_CONFIRMATIONS // 2):
        assert d._size_for((320, 320), limit, ALL_INSIDE) == (None, 'sensor_size_changed')
    for _ in range(SIZE_CONFIRMATIONS - 1):
        assert d._size_for((640, 480), limit, ALL_INSIDE) == (None, 'sensor_size_changed')
    assert (d.width, d.height) == (346, 260)
    assert d._size_for((640, 480), limit, ALL_INSIDE) == ((640, 480), '')
    assert d.counters.size_changes == 1
    # The current size again resets a candidate.
    for _ in range(SIZE_CONFIRMATIONS - 1):
        d._size_for((346, 260), limit, ALL_INSIDE)
    assert d._size_for((640, 480), limit, ALL_INSIDE) == ((640, 480), '')
    assert (d.width, d.height) == (640, 480)
    for _ in range(SIZE_CONFIRMATIONS):
        d._size_for((346, 260), limit, ALL_INSIDE)
    assert d.counters.size_changes == 2 and (d.width, d.height) == (346, 260)
    # A size its events do not fit is not a candidate: the current one judges them.
    assert d._size_for((8, 8), limit, lambda w, h: 0.0) == ((346, 260), '')


def test_a_fixed_size_judges_every_message():
    d = EventStreamDecoder(EVENT_PACKET, width=346, height=260)
    assert d._size_for((640, 480), (65536, 65536), ALL_INSIDE) == ((346, 260), '')


def seq_counts(*batches):
    d = decoder()
    for seqs in batches:
        d._count_seqs(np.array(seqs, np.uint64))
    return d.counters.lost_packets, d.counters.seq_resets


def test_seq_counts_at_the_edges():
    assert seq_counts([1, 2, 3], [4, 5]) == (0, 0)
    assert seq_counts([1, 3]) == (1, 0)                         # one lost
    assert seq_counts([1, 2, 4, 5]) == (1, 0)                   # not all consecutive
    assert seq_counts([5, 5, 7]) == (1, 1)                      # a repeat, then one lost
    assert seq_counts([1, 2 + MAX_SEQ_GAP]) == (MAX_SEQ_GAP, 0)
    assert seq_counts([1, 3 + MAX_SEQ_GAP]) == (0, 1)           # too far: a restart
    assert seq_counts([9, 3], [1]) == (0, 2)                    # restarts add up
    # Large seqs (CDR's uint64, no wrap): exact, not rounded through a float.
    for top in (2**60 + 5, 2**63 + 5):
        assert seq_counts([top], [top + 1, top + 2]) == (0, 0)
        assert seq_counts([top], [top + 2]) == (1, 0)


# ------------------------------------------------------------------ whole messages

N = 50
_NOT_BUILT = pytest.mark.skipif(not native_available(), reason='compiled decoders not built')
BACKENDS = pytest.mark.parametrize('native', [False, pytest.param(True, marks=_NOT_BUILT)])


def packet(width, height, *, seq=0, n=N):
    """An EventPacket (evt3) declaring width x height, its events inside it."""
    from ibec3_ros.io.codecs import encode_evt3
    x = np.arange(n) % min(width, 40)
    y = np.arange(n) % min(height, 30)
    payload = encode_evt3(x, y, 1000 * np.arange(n), np.arange(n) % 2 == 0)
    return serialize_event_packet(0, 'c', width, height, seq, 10**15, 'evt3', payload)


def dvs(width, height, *, x=None, y=None, t0=10**18, n=N):
    """An EventArray declaring width x height; its events inside it unless given."""
    x = np.arange(n) % min(width, 40) if x is None else np.asarray(x)
    y = np.arange(n) % min(height, 30) if y is None else np.asarray(y)
    t = t0 + 1000 * np.arange(len(x))
    return serialize_dvs_event_array(0, 'c', width, height, x, y, t, np.arange(len(x)) % 2 == 0)


@BACKENDS
@pytest.mark.parametrize('new', [(346, 200), (300, 260)])
@pytest.mark.parametrize('kind', ['dvs', 'packet'])
@pytest.mark.parametrize('mixed', [2, 0])
def test_one_side_changing_is_a_size_change(native, new, kind, mixed):
    msgtype, make = (DVS_EVENT_ARRAY, dvs) if kind == 'dvs' else (EVENT_PACKET, packet)
    d = EventStreamDecoder(msgtype, native=native)
    # The new size's first messages in a chunk with the old size's, or in chunks of their own.
    batches = d.decode_many([make(346, 260)] * 3 + [make(*new)] * mixed)
    batches += d.decode_many([make(*new)] * (SIZE_CONFIRMATIONS + 2 - mixed))
    # Every batch is labelled with the size its events were judged by.
    by_size = {}
    for b in batches:
        by_size[(b.width, b.height)] = by_size.get((b.width, b.height), 0) + len(b)
    assert by_size == {(346, 260): 3 * N, new: 3 * N}
    assert (batches[-1].width, batches[-1].height) == new
    assert d.counters.size_changes == 1
    assert d.counters.dropped_events['sensor_size_changed'] == (SIZE_CONFIRMATIONS - 1) * N
    assert d.counters.events == (3 + 3) * N


@BACKENDS
@pytest.mark.parametrize('kind', ['dvs', 'packet'])
def test_the_current_size_between_candidates_starts_their_count_again(native, kind):
    msgtype, make = (DVS_EVENT_ARRAY, dvs) if kind == 'dvs' else (EVENT_PACKET, packet)
    d = EventStreamDecoder(msgtype, native=native)
    d.decode_many([make(346, 260)] * 3)
    d.decode_many([make(640, 480)] * 5)
    d.decode_many([make(346, 260)] * 2)
    d.decode_many([make(640, 480)] * (SIZE_CONFIRMATIONS - 1))
    assert (d.width, d.height) == (346, 260)
    assert d.counters.dropped_events['sensor_size_changed'] == (5 + SIZE_CONFIRMATIONS - 1) * N
    d.decode_many([make(640, 480)])
    assert (d.width, d.height) == (640, 480)


@BACKENDS
def test_a_candidate_between_messages_of_the_current_size_is_dropped_alone(native):
    d = EventStreamDecoder(DVS_EVENT_ARRAY, native=native)
    d.decode_many([dvs(346, 260)])
    # The candidate's events would fit the current size too: they must not slip through
    # with the messages around it.
    batches = d.decode_many([dvs(346, 260)] * 2 + [dvs(640, 480)] + [dvs(346, 260)] * 2)
    assert sum(len(b) for b in batches) == 4 * N
    assert d.counters.dropped_events['sensor_size_changed'] == N
    assert d.counters.dropped_events['outside_sensor'] == 0


@BACKENDS
@pytest.mark.parametrize('x,y', [(100, 50), (50, 100)])
def test_a_size_most_events_do_not_fit_is_not_believed(native, x, y):
    """Half the first message's events on its declared size's edge (x or y equal to the
    width or height, just outside): the size is not believed and the message is dropped."""
    xs = np.where(np.arange(N) % 2 == 0, x, 10)
    ys = np.where(np.arange(N) % 2 == 0, y, 10)
    d = EventStreamDecoder(DVS_EVENT_ARRAY, native=native)
    assert d.decode(dvs(100, 100, x=xs, y=ys)) is None
    assert d.counters.dropped_events['no_sensor_size'] == N and d.width == 0


@BACKENDS
def test_events_on_the_edge_are_outside_and_counted_over_messages(native):
    d = EventStreamDecoder(DVS_EVENT_ARRAY, native=native)
    d.decode(dvs(346, 260))
    for _ in range(2):
        b = d.decode(dvs(346, 260, x=[5, 345, 346, 6], y=[259, 260, 3, 4]))
        assert b.x.tolist() == [5, 6] and b.y.tolist() == [259, 4]
    assert d.counters.dropped_events['outside_sensor'] == 4


def test_first_and_last_times_span_every_batch():
    d = EventStreamDecoder(DVS_EVENT_ARRAY)
    # Neither the earliest nor the latest batch comes last (a clock stepping back and forth).
    for t0 in (10**18, 10**18 - 10**9, 10**18 + 10**9, 10**18 + 10**6):
        d.decode(dvs(346, 260, t0=t0))
    assert d.counters.first_t_ns == 10**18 - 10**9
    assert d.counters.last_t_ns == 10**18 + 10**9 + 1000 * (N - 1)


def test_triggers_add_up_over_messages():
    words = np.array([0x8000, 0x6001, 0x0007, 0x2009, 0xA001, 0xA000, 0xA001], '<u2')
    d = EventStreamDecoder(EVENT_PACKET)
    for seq in range(3):
        d.decode(serialize_event_packet(0, 'c', 640, 480, seq, 0, 'evt3', words.view(np.uint8)))
    assert d.counters.triggers[1] == 6 and d.counters.triggers[0] == 3
