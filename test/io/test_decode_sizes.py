"""The stream decoder's bookkeeping at its edges: which declared sensor sizes are believed,
when a new one takes over, and how sequence numbers count lost packets and restarts."""

import numpy as np
import pytest

from ibec3_ros.config import MAX_SENSOR_SIDE
from ibec3_ros.io.cdr import EVENT_PACKET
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
    # Near 2**64 (no wrap in CDR's uint64): exact, not rounded through a float.
    top = 2**63 + 5
    assert seq_counts([top], [top + 1, top + 2]) == (0, 0)
    assert seq_counts([top], [top + 2]) == (1, 0)
