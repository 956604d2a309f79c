"""One chunk of packets of mixed encodings, with unknown encodings and bad payloads among
them: decoded at once, every message is judged as if it came alone, and counted."""

from __future__ import annotations

import os
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ibec3_ros.io.cdr import EVENT_PACKET, serialize_event_packet
from ibec3_ros.io.codecs import (INT64_MAX, PAYLOAD_REASONS, encode_evt3, encode_libcaer,
                                 encode_libcaer_cmp, encode_mono)
from ibec3_ros.io.decode import EventStreamDecoder
from ibec3_ros.io.native import available as native_available

_NOT_BUILT = pytest.mark.skipif(not native_available(), reason='compiled decoders not built')
BACKENDS = pytest.mark.parametrize('native', [False, pytest.param(True, marks=_NOT_BUILT)])
EXAMPLES = 30 if os.environ.get('IBEC3_MUTATION') else 100
SETTINGS = settings(max_examples=EXAMPLES, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

T0 = 1_700_000_000_000_000_000
GOOD = ('evt3', 'libcaer_cmp', 'libcaer', 'mono')
# Messages that parse but cannot be decoded, and the reason each is counted under.
BAD = {'big_endian': 'big-endian payloads are not supported',
       'odd_length': f'libcaer: {PAYLOAD_REASONS[1]}',
       'late_base': f'mono: {PAYLOAD_REASONS[2]}'}
KINDS = GOOD + ('unknown',) + tuple(BAD)


def message(kind: str, seq: int, n: int, rng) -> bytes:
    """One EventPacket of a kind (an encoding, 'unknown' or a BAD key), n events inside
    346 x 260."""
    x = rng.integers(0, 346, n).astype(np.uint16)
    y = rng.integers(0, 260, n).astype(np.uint16)
    t = T0 + np.sort(rng.integers(0, 10_000_000, n)) // 1000 * 1000
    p = rng.random(n) < 0.4
    base = int(t[0]) // 1000 * 1000
    if kind in ('evt3', 'big_endian'):
        payload, base, encoding = encode_evt3(x, y, t - T0, p), 0, 'evt3'
    elif kind == 'unknown':
        payload, encoding = b'\x00' * 8, 'wxyz'
    elif kind == 'odd_length':
        payload, encoding = encode_libcaer(x, y, t, p, time_base=base) + b'\x00\x00\x00', \
            'libcaer'
    elif kind == 'late_base':
        payload, base, encoding = encode_mono(x, y, t, p, time_base=base), INT64_MAX, 'mono'
    else:
        encode = {'libcaer_cmp': encode_libcaer_cmp, 'libcaer': encode_libcaer,
                  'mono': encode_mono}[kind]
        payload, encoding = encode(x, y, t, p, time_base=base), kind
    return serialize_event_packet(0, 'cam', 346, 260, seq, base, encoding, payload,
                                  is_bigendian=kind == 'big_endian')


def events_of(batches) -> np.ndarray:
    """(N, 4) int64 rows x, y, t, p of every batch, in order."""
    if not batches:
        return np.zeros((0, 4), np.int64)
    return np.concatenate([np.stack([b.x.astype(np.int64), b.y.astype(np.int64),
                                     b.t0_ns + np.round(b.t * 1e9).astype(np.int64),
                                     b.p.astype(np.int64)], 1) for b in batches])


@st.composite
def chunks(draw):
    """Kinds of a chunk's messages (every kind may come anywhere), and a seed."""
    kinds = draw(st.lists(st.sampled_from(KINDS), min_size=1, max_size=12))
    # A good message first: the stream's sensor size is then settled by its own claim.
    return ['libcaer_cmp'] + kinds, draw(st.integers(0, 2**32 - 1))


@BACKENDS
@SETTINGS
@given(chunk=chunks())
def test_a_mixed_chunk_equals_its_messages_one_by_one(native, chunk):
    kinds, seed = chunk
    rng = np.random.default_rng(seed)
    sizes = [int(rng.integers(1, 200)) for _ in kinds]
    messages = [message(kind, seq, n, rng) for seq, (kind, n) in enumerate(zip(kinds, sizes))]
    at_once = EventStreamDecoder(EVENT_PACKET, native=native)
    got = events_of(at_once.decode_many(messages))
    alone = EventStreamDecoder(EVENT_PACKET, native=native)
    expected = events_of([b for m in messages if (b := alone.decode(m)) is not None])
    assert np.array_equal(got, expected)
    # And both count what they were given.
    good_events = sum(n for kind, n in zip(kinds, sizes) if kind in GOOD)
    for dec in (at_once, alone):
        c = dec.counters
        assert c.messages == len(messages) and c.events == len(got) == good_events
        assert c.unknown_encoding == kinds.count('unknown')
        assert c.bad_messages == sum(kinds.count(k) for k in BAD)
        assert c.errors == Counter({reason: kinds.count(k) for k, reason in BAD.items()
                                    if k in kinds})
        parsed = Counter('evt3' if k == 'big_endian' else 'libcaer' if k == 'odd_length'
                         else 'mono' if k == 'late_base' else k
                         for k in kinds if k != 'unknown')
        assert c.encodings == parsed
        assert c.lost_packets == c.seq_resets == 0


def test_any_iterable_of_messages_decodes_like_a_list():
    rng = np.random.default_rng(5)
    messages = [message(kind, seq, 50, rng) for seq, kind in enumerate(GOOD * 2)]
    reference = events_of(EventStreamDecoder(EVENT_PACKET).decode_many(messages))
    for wrap in (tuple, iter, lambda m: (x for x in m)):
        got = events_of(EventStreamDecoder(EVENT_PACKET).decode_many(wrap(messages)))
        assert np.array_equal(got, reference) and len(got) == 400
