"""The stream decoder on any sequence of messages: it never raises, never passes on an
event outside the sensor, and accounts for every message and event it is given.

Besides random sequences (good packets, mutated packets, random bytes, hostile header
fields), each defect a fuzzing run found has a test of its own.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ibec3_ros.io.cdr import (DVS_EVENT_ARRAY, EVENT_PACKET, serialize_dvs_event_array,
                              serialize_event_packet)
from ibec3_ros.io.codecs import encode_evt3, encode_libcaer, encode_libcaer_cmp, encode_mono
from ibec3_ros.config import MAX_SENSOR_SIDE, check_sensor_size
from ibec3_ros.io.decode import MAX_SEQ_GAP, SIZE_CONFIRMATIONS, EventStreamDecoder
from ibec3_ros.errors import ConfigError

from ibec3_ros.io.native import available as native_available

from reference import REFERENCES, RefError

_NOT_BUILT = pytest.mark.skipif(not native_available(), reason='compiled decoders not built')
BACKENDS = pytest.mark.parametrize('native', [False, pytest.param(True, marks=_NOT_BUILT)])

# Fewer under make mutation (see conftest.py), where every mutant runs them.
EXAMPLES = 30 if os.environ.get('IBEC3_MUTATION') else 120
SETTINGS = settings(max_examples=EXAMPLES, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

_ENCODE = {'libcaer_cmp': encode_libcaer_cmp, 'libcaer': encode_libcaer, 'mono': encode_mono}


def _events(rng, n, width=346, height=260, t0=1_700_000_000_000_000_000):
    t = t0 + np.sort(rng.integers(0, 30_000_000, n)) // 1000 * 1000
    return (rng.integers(0, width, n).astype(np.uint16), rng.integers(0, height, n).astype(
        np.uint16), t.astype(np.int64), rng.random(n) < 0.4)


def _packet(rng, encoding, seq, n=200, width=346, height=260, declared=None):
    x, y, t, p = _events(rng, n, width, height)
    if encoding == 'evt3':
        payload, base = encode_evt3(x, y, t - 1_700_000_000_000_000_000, p), 0
    else:
        base = int(t[0]) // 1000 * 1000 if n else 0
        payload = _ENCODE[encoding](x, y, t, p, time_base=base)
    w, h = declared or (width, height)
    return serialize_event_packet(0, 'cam', w, h, seq, base, encoding, payload)


@st.composite
def message_sequences(draw):
    """Messages of one EventPacket stream: good, mutated, random, hostile headers."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    encoding = draw(st.sampled_from(['libcaer_cmp', 'evt3', 'libcaer', 'mono']))
    messages = []
    seq = 0
    for _ in range(draw(st.integers(1, 25))):
        kind = rng.choice(['good', 'good', 'good', 'mutate', 'truncate', 'random', 'header'])
        seq += [1, 1, 1, 2, 0, -3, 2**40][int(rng.integers(0, 7))]
        seq %= 2**64
        raw = _packet(rng, encoding, seq, n=int(rng.integers(0, 300)))
        if kind == 'mutate':
            buf = bytearray(raw)
            for _ in range(int(rng.integers(1, 8))):
                buf[int(rng.integers(0, len(buf)))] = int(rng.integers(0, 256))
            raw = bytes(buf)
        elif kind == 'truncate':
            raw = raw[:int(rng.integers(0, len(raw)))]
        elif kind == 'random':
            raw = b'\x00\x01\x00\x00' + rng.integers(0, 256, int(rng.integers(0, 200))).astype(
                np.uint8).tobytes()
        elif kind == 'header':
            x, y, t, p = _events(rng, 50)
            w = int(rng.choice([0, 1, 346, 640, 65535, 2**32 - 1]))
            h = int(rng.choice([0, 1, 260, 480, 65535]))
            bases = [0, 2**62, 2**63 - 1, 2**63, 2**64 - 1]
            base = bases[int(rng.integers(0, len(bases)))]
            enc = str(rng.choice([encoding, 'evt3', 'bogus', '']))
            payload = encode_mono(x, y, t, p, time_base=int(t[0]))
            if rng.random() < 0.5:
                payload = payload[:-1]
            raw = serialize_event_packet(0, 'cam', w, h, seq, base, enc or 'x', payload,
                                         is_bigendian=bool(rng.random() < 0.2))
        messages.append(raw)
    cuts = sorted(draw(st.lists(st.integers(0, len(messages)), max_size=4)))
    return messages, cuts


@BACKENDS
@SETTINGS
@given(sequence=message_sequences())
def test_any_sequence_is_accounted_for_and_never_raises(native, sequence):
    messages, cuts = sequence
    dec = EventStreamDecoder(EVENT_PACKET, native=native)
    batches = []
    bounds = [0, *cuts, len(messages)]
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        batches += dec.decode_many(messages[lo:hi])
    c = dec.counters
    assert c.messages == len(messages)
    assert c.bad_messages == sum(c.errors.values())
    assert c.events == sum(len(b) for b in batches) == c.on_events + c.off_events
    assert 0 <= c.lost_packets <= MAX_SEQ_GAP * len(messages)
    for b in batches:
        assert 1 <= b.width <= MAX_SENSOR_SIDE and 1 <= b.height <= MAX_SENSOR_SIDE
        assert len(b) and int(b.x.max()) < b.width and int(b.y.max()) < b.height
        assert set(np.unique(b.p).tolist()) <= {-1, 1}


@BACKENDS
@SETTINGS
@given(blobs=st.lists(st.binary(max_size=120), max_size=20))
def test_random_bytes_as_either_type(native, blobs):
    for msgtype in (DVS_EVENT_ARRAY, EVENT_PACKET):
        dec = EventStreamDecoder(msgtype, native=native)
        for raw in (blobs, [b'\x00\x01\x00\x00' + b for b in blobs]):
            for b in dec.decode_many(raw):
                assert int(b.x.max()) < b.width and int(b.y.max()) < b.height
        assert dec.counters.messages == 2 * len(blobs)


@BACKENDS
@pytest.mark.parametrize('encoding', ['libcaer_cmp', 'evt3', 'libcaer', 'mono'])
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), chunk=st.integers(1, 12))
def test_clean_stream_equals_the_reference(encoding, native, seed, chunk):
    """Good packets in any chunking: exactly the reference's events, in order."""
    rng = np.random.default_rng(seed)
    messages = [_packet(rng, encoding, k, n=int(rng.integers(0, 150))) for k in range(12)]
    dec = EventStreamDecoder(EVENT_PACKET, native=native)
    got = []
    for k in range(0, len(messages), chunk):
        for b in dec.decode_many(messages[k:k + chunk]):
            t = b.t0_ns + np.round(b.t * 1e9).astype(np.int64)
            got += list(zip(b.x.tolist(), b.y.tolist(), t.tolist(), (b.p > 0).tolist()))
    ref = REFERENCES[encoding]()
    from ibec3_ros.io.cdr import parse_event_packet
    expected = []
    for raw in messages:
        pkt = parse_event_packet(raw)
        events, _, _ = ref.decode(bytes(pkt.events), pkt.time_base, 346, 260)
        expected += [(x, y, t, bool(p)) for x, y, t, p in events]
    assert got == expected
    assert dec.counters.lost_packets == dec.counters.bad_messages == 0


@_NOT_BUILT
@SETTINGS
@given(sequence=message_sequences(), dvs=st.booleans())
def test_compiled_and_numpy_streams_agree_exactly(sequence, dvs):
    """The same messages through both: the same batches and the same counters."""
    messages, cuts = sequence
    if dvs:   # the same bytes read as the other type, and real dvs messages among them
        rng = np.random.default_rng(len(messages))
        x, y, t, p = _events(rng, 40)
        messages = messages + [serialize_dvs_event_array(0, 'c', 346, 260, x, y, t, p)] * 2
    msgtype = DVS_EVENT_ARRAY if dvs else EVENT_PACKET
    results = []
    for native in (False, True):
        dec = EventStreamDecoder(msgtype, native=native)
        bounds = [0, *cuts, len(messages)]
        batches = [b for lo, hi in zip(bounds[:-1], bounds[1:])
                   for b in dec.decode_many(messages[lo:hi])]
        results.append((dec, batches))
    (a, ba), (b, bb) = results
    assert a.counters == b.counters
    assert len(ba) == len(bb)
    for u, v in zip(ba, bb):
        assert (u.width, u.height, u.t0_ns) == (v.width, v.height, v.t0_ns)
        for name in ('x', 'y', 't', 'p'):
            assert np.array_equal(getattr(u, name), getattr(v, name))


def test_odd_packet_in_an_evt3_run_is_judged_alone():
    """Fuzzing found: one odd-length packet rejected the whole run; two shifted words."""
    rng = np.random.default_rng(1)
    good = [_packet(rng, 'evt3', k) for k in range(6)]
    # Two odd-length payloads (a byte short each): joined, their words would realign.
    bad = [serialize_event_packet(0, 'cam', 346, 260, k, 0, 'evt3', bytes(2 * k + 3))
           for k in (2, 3)]
    stream = [good[0], good[1], bad[0], bad[1], good[4], good[5]]
    dec = EventStreamDecoder(EVENT_PACKET)
    got = sum(len(b) for b in dec.decode_many(stream))
    ref = EventStreamDecoder(EVENT_PACKET)
    expected = sum(len(b) for b in ref.decode_many([good[0], good[1], good[4], good[5]]))
    assert dec.counters.bad_messages == 2
    assert got == expected


def test_time_base_beyond_int64_is_a_counted_bad_message():
    rng = np.random.default_rng(2)
    x, y, t, p = _events(rng, 10)
    payload = encode_mono(x, y, t, p, time_base=int(t[0]))
    dec = EventStreamDecoder(EVENT_PACKET)
    for k, base in enumerate((2**63, 2**64 - 1, 2**63 - 2)):
        assert dec.decode(serialize_event_packet(0, 'c', 346, 260, k, base, 'mono',
                                                 payload)) is None
    assert dec.counters.bad_messages == 3
    ok = dec.decode(serialize_event_packet(0, 'c', 346, 260, 3, int(t[0]), 'mono', payload))
    assert len(ok) == 10 and ok.t0_ns > 0


def test_a_wrong_first_size_loses_only_its_own_events_and_says_so():
    rng = np.random.default_rng(3)
    first = _packet(rng, 'libcaer_cmp', 0, n=500, declared=(1, 1))
    rest = [_packet(rng, 'libcaer_cmp', k, n=500) for k in range(1, 20)]
    dec = EventStreamDecoder(EVENT_PACKET)
    batches = dec.decode_many([first] + rest)
    assert sum(len(b) for b in batches) == 19 * 500
    assert dec.counters.dropped_events['no_sensor_size'] == 500
    assert (dec.width, dec.height) == (346, 260)


def test_a_size_change_is_confirmed_then_taken_and_every_event_counted():
    rng = np.random.default_rng(4)
    small = [_packet(rng, 'evt3', k, n=300) for k in range(5)]
    large = [_packet(rng, 'evt3', 5 + k, n=300, width=640, height=480) for k in range(20)]
    dec = EventStreamDecoder(EVENT_PACKET)
    batches = dec.decode_many(small + large)
    sizes = [(b.width, b.height) for b in batches]
    assert sizes[0] == (346, 260) and sizes[-1] == (640, 480)
    c = dec.counters
    assert c.size_changes == 1
    assert c.dropped_events['sensor_size_changed'] == (SIZE_CONFIRMATIONS - 1) * 300
    assert c.events + sum(c.dropped_events.values()) == 25 * 300


def test_an_impossible_size_claim_is_counted_and_allocates_nothing():
    rng = np.random.default_rng(5)
    hostile = _packet(rng, 'libcaer_cmp', 0, n=100, declared=(65535, 65535))
    dec = EventStreamDecoder(EVENT_PACKET)
    assert dec.decode(hostile) is None
    assert dec.counters.invalid_sizes == 1 and dec.width == 0
    assert dec.counters.dropped_events['no_sensor_size'] == 100
    with pytest.raises(ConfigError, match='both'):
        check_sensor_size(346, 0)
    with pytest.raises(ConfigError, match='at most'):
        EventStreamDecoder(EVENT_PACKET, width=70000, height=70000)


def test_a_sequence_jump_is_a_restart_not_lost_packets():
    rng = np.random.default_rng(6)
    msgs = [_packet(rng, 'mono', s) for s in (1, 2, 2**64 - 1, 5, 6, 9)]
    dec = EventStreamDecoder(EVENT_PACKET)
    dec.decode_many(msgs)
    assert dec.counters.lost_packets == 2          # 6 -> 9
    assert dec.counters.seq_resets == 2            # 2 -> 2^64-1, 2^64-1 -> 5


def test_an_event_packet_on_an_event_array_topic_is_refused():
    rng = np.random.default_rng(7)
    dec = EventStreamDecoder(DVS_EVENT_ARRAY)
    assert dec.decode(_packet(rng, 'libcaer_cmp', 3, n=400)) is None
    assert dec.counters.bad_messages == 1
    assert any('another type' in k for k in dec.counters.errors)
    x, y, t, p = _events(rng, 30)
    ok = dec.decode(serialize_dvs_event_array(0, 'c', 346, 260, x, y, t, p))
    assert len(ok) == 30


def test_configured_size_overrides_the_messages():
    rng = np.random.default_rng(8)
    dec = EventStreamDecoder(EVENT_PACKET, width=200, height=100)
    batches = dec.decode_many([_packet(rng, 'libcaer', k, declared=(1, 1)) for k in range(3)])
    assert all((b.width, b.height) == (200, 100) for b in batches)
    assert dec.counters.events + dec.counters.outside_sensor == 600


def test_reference_raises_only_its_documented_error():
    """The reference itself refuses only with RefError (keeps the comparisons honest)."""
    with pytest.raises(RefError):
        REFERENCES['evt3']().decode(b'\x00', 0, 10, 10)


@pytest.mark.parametrize('seqs,lost,resets', [
    ((1, 2, 4), 1, 0),                        # one packet lost: the smallest gap
    ((7, 8, 9, 10), 0, 0),                    # consecutive
    ((1, 1 + 100_001), 100_000, 0),           # the largest gap still counted as losses
    ((1, 1 + 100_002), 0, 1),                 # beyond it: the driver restarted
    ((5, 5), 0, 1),                           # the same seq again: a restart
    ((10, 11, 3), 0, 1),                      # back: a restart
])
def test_lost_packets_and_restarts_at_their_boundaries(seqs, lost, resets):
    rng = np.random.default_rng(8)
    for split in (1, len(seqs)):              # one call, and message by message
        dec = EventStreamDecoder(EVENT_PACKET)
        msgs = [_packet(rng, 'mono', s) for s in seqs]
        for k in range(0, len(msgs), split):
            dec.decode_many(msgs[k:k + split])
        assert (dec.counters.lost_packets, dec.counters.seq_resets) == (lost, resets), split
