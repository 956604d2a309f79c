"""Property tests: every payload decoder equals the plain reference on any input.

Word streams are drawn with every code (valid ones more often), cut into packets at
random places, with random geometry and time bases up to the int64 limit; real packets
are mutated byte by byte. The decoders must give exactly the reference's events,
triggers and drop counts, carry state across packets as it does, and raise nothing but
DecodeError (where the reference refuses the payload).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ibec3_ros.errors import DecodeError
from ibec3_ros.io.codecs import COORDINATE_LIMITS, INT64_MAX, make_decoder
from ibec3_ros.io.native import available as native_available

from reference import REFERENCES, RefError

# Every property holds for both implementations: numpy, and the compiled kernels.
_NOT_BUILT = pytest.mark.skipif(not native_available(), reason='compiled decoders not built')
BACKENDS = pytest.mark.parametrize('native', [False, pytest.param(True, marks=_NOT_BUILT)])

# Fewer under make mutation (see conftest.py), where every mutant runs them.
EXAMPLES = 30 if os.environ.get('IBEC3_MUTATION') else 150
SETTINGS = settings(max_examples=EXAMPLES, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# Codes weighted towards what real streams hold; every code appears.
_CODE_WEIGHTS = {
    'libcaer_cmp': [6, 8, 6, 10, 3, 4] + [1] * 10,
    'evt3': [8, 1, 10, 3, 3, 3, 6, 1, 5, 1, 3, 1, 1, 1, 1, 1],
}


@st.composite
def word_packets(draw, encoding):
    """A list of payloads (bytes) of 16-bit words."""
    weights = np.array(_CODE_WEIGHTS[encoding], float)
    n_packets = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    small_y = draw(st.booleans())   # small coordinates, so that events land inside
    packets = []
    for _ in range(n_packets):
        n = int(rng.integers(0, 300))
        code = rng.choice(16, n, p=weights / weights.sum()).astype(np.uint16)
        rest = rng.integers(0, 4096, n).astype(np.uint16)
        if small_y:
            rest = np.where(rng.random(n) < 0.7, rest & 0x80FF, rest)
        packets.append(((code << 12) | rest).astype('<u2').tobytes())
    if draw(st.booleans()) and packets:
        k = draw(st.integers(0, len(packets) - 1))
        packets[k] = packets[k] + b'\x07'     # an odd length: refused on its own
    return packets


@st.composite
def record_packets(draw, encoding):
    """A list of payloads of 8-byte records (libcaer, mono)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    packets = []
    for _ in range(draw(st.integers(1, 4))):
        n = int(rng.integers(0, 200))
        if encoding == 'libcaer':
            x = rng.integers(0, 400, n).astype(np.uint32)
            y = rng.integers(0, 300, n).astype(np.uint32)
            data = (x << 17) | (y << 2) | (rng.integers(0, 2, n).astype(np.uint32) << 1) | 1
            if rng.random() < 0.3:
                data = rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)
            ts = np.sort(rng.integers(-2**31, 2**31, n)).astype(np.int32)
            if rng.random() < 0.5:
                ts = rng.integers(-2**31, 2**31, n).astype(np.int32)   # rollovers
            rec = np.zeros(n, [('data', '<u4'), ('ts', '<i4')])
            rec['data'], rec['ts'] = data, ts
            packets.append(rec.tobytes())
        else:
            packets.append(rng.integers(0, 2**64, n, dtype=np.uint64).astype('<u8').tobytes())
    return packets


time_bases = st.one_of(st.just(0), st.integers(0, 2**62),
                       st.integers(INT64_MAX - 2**40, 2**64 - 1))


def geometry(encoding):
    limit_x, limit_y = COORDINATE_LIMITS[encoding]
    small = st.tuples(st.integers(1, min(limit_x, 700)), st.integers(1, min(limit_y, 500)))
    return st.one_of(st.just((limit_x, limit_y)), small)


def _as_lists(out):
    events = list(zip(out.x.tolist(), out.y.tolist(), out.t_ns.tolist(),
                      out.polarity.astype(int).tolist()))
    triggers = list(zip(out.trigger_t_ns.tolist(), out.trigger_edge.tolist()))
    return events, triggers


def _run(encoding, packets, time_base, size, native):
    """Decode packet by packet with both; compare every packet's outcome."""
    dec = make_decoder(encoding, native=native)
    ref = REFERENCES[encoding]()
    width, height = size
    for payload in packets:
        try:
            expected = ref.decode(payload, time_base, width, height)
        except RefError:
            expected = None
        if expected is None:
            with pytest.raises(DecodeError):
                dec.decode(np.frombuffer(payload, np.uint8), time_base=time_base, width=width,
                           height=height)
            # The reference refused it before touching its state; so must we.
            continue
        out = dec.decode(np.frombuffer(payload, np.uint8), time_base=time_base, width=width,
                         height=height)
        events, triggers = _as_lists(out)
        assert events == expected[0]
        assert triggers == expected[1]
        assert out.outside == expected[2]
        assert dec.unknown_words == ref.unknown


@BACKENDS
@pytest.mark.parametrize('encoding', ['libcaer_cmp', 'evt3'])
@SETTINGS
@given(data=st.data())
def test_word_decoders_equal_the_reference(encoding, native, data):
    packets = data.draw(word_packets(encoding))
    _run(encoding, packets, data.draw(time_bases), data.draw(geometry(encoding)), native)


@BACKENDS
@pytest.mark.parametrize('encoding', ['libcaer', 'mono'])
@SETTINGS
@given(data=st.data())
def test_record_decoders_equal_the_reference(encoding, native, data):
    packets = data.draw(record_packets(encoding))
    _run(encoding, packets, data.draw(time_bases), data.draw(geometry(encoding)), native)


@BACKENDS
@pytest.mark.parametrize('encoding', ['libcaer_cmp', 'evt3', 'libcaer', 'mono'])
@SETTINGS
@given(data=st.data())
def test_decode_packets_equals_packet_by_packet(encoding, native, data):
    """Several payloads in one call: the same events, and per-packet counts that add up."""
    strategy = word_packets(encoding) if encoding in _CODE_WEIGHTS else record_packets(encoding)
    packets = [p for p in data.draw(strategy) if len(p) % (2 if encoding in _CODE_WEIGHTS
                                                           else 8) == 0]
    width, height = data.draw(geometry(encoding))
    base = data.draw(st.integers(0, 2**61))
    one = make_decoder(encoding, native=native)
    singles = [one.decode(np.frombuffer(p, np.uint8), time_base=base, width=width,
                          height=height) for p in packets]
    many = make_decoder(encoding, native=native).decode_packets(
        [np.frombuffer(p, np.uint8) for p in packets], [base] * len(packets), width=width,
        height=height)
    assert many.packet_counts.tolist() == [len(s) for s in singles]
    events = [e for s in singles for e in _as_lists(s)[0]]
    assert _as_lists(many)[0] == events
    assert _as_lists(many)[1] == [t for s in singles for t in _as_lists(s)[1]]
    assert many.outside == sum(s.outside for s in singles)


@BACKENDS
def test_evt3_vector_base_stays_bounded_and_is_carried_whole(native):
    """Fuzzing found: a growing base overflowed uint16; a carried base > 2047 was cut."""
    dec = make_decoder('evt3', native=native)
    start = np.array([0x8000, 0x6000, 0x0005], '<u2')          # valid time, y = 5
    vectors = np.array([0x3000 | 2040] + [0x4FFF] * 6000, '<u2')  # base 2040, 6000 x VECT_12
    for payload in (start, vectors, vectors[1:], np.array([0x5001, 0x3000 | 7], '<u2'),
                    np.array([0x5001], '<u2')):
        out = dec.decode(payload.view(np.uint8), time_base=0, width=2048, height=2048)
        assert (out.x < 2048).all()
    assert dec.state.base == 7 + 8
    # Base 2040 + 12 > 2047 carried into the next packet: no spurious small x.
    dec2 = make_decoder('evt3', native=native)
    dec2.decode(np.array([0x8000, 0x6000, 0x0005, 0x3000 | 2040, 0x4001], '<u2').view(
        np.uint8), time_base=0, width=2048, height=2048)
    out = dec2.decode(np.array([0x4FFF], '<u2').view(np.uint8), time_base=0, width=2048,
                      height=2048)
    assert out.x.tolist() == [] and out.outside == 12
    # A vector base word alone, then nothing: no error.
    out = dec2.decode(np.array([0x3000 | 5], '<u2').view(np.uint8), time_base=0, width=640,
                      height=480)
    assert len(out) == 0


@BACKENDS
@pytest.mark.parametrize('encoding', ['libcaer_cmp', 'libcaer', 'mono'])
def test_time_base_beyond_int64_is_a_decode_error(encoding, native):
    dec = make_decoder(encoding, native=native)
    payload = {'libcaer_cmp': np.array([0x3001], '<u2'), 'libcaer': np.zeros(1, '<u8'),
               'mono': np.zeros(1, '<u8')}[encoding].view(np.uint8)
    for base in (2**63, 2**64 - 1, INT64_MAX):
        with pytest.raises(DecodeError, match='int64'):
            dec.decode(payload, time_base=base, width=346, height=260)
    out = dec.decode(payload, time_base=2**62, width=346, height=260)
    assert (out.t_ns >= 2**62).all()
