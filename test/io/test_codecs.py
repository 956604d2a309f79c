"""Decoders reproduce the reference counts of real recordings; every encoding round-trips."""

import numpy as np
import pytest

from ibec3_ros.io.bag import find_event_topic, open_bag, summarize_topic
from ibec3_ros.io.cdr import (parse_dvs_event_array, parse_event_packet,
                              serialize_dvs_event_array, serialize_event_packet)
from ibec3_ros.io.codecs import (encode_evt3, encode_libcaer, encode_libcaer_cmp, encode_mono,
                                 make_decoder)
from ibec3_ros.io.decode import EventStreamDecoder
from ibec3_ros.errors import DecodeError


def test_davis346_libcaer_cmp_reference_counts(shared_data):
    reader = open_bag(shared_data / 'real_davis346_libcaer_cmp')
    s = summarize_topic(reader, find_event_topic(reader))
    assert (s.off_events, s.on_events) == (360223, 211043)
    assert (s.packets, s.width, s.height, s.lost_packets, s.bad_messages) == (100, 346, 260, 0, 0)
    assert s.encodings == ['libcaer_cmp']


def test_prophesee_evt3_reference_counts(shared_data):
    from ibec3_ros.io.bag import iter_raw_messages
    reader = open_bag(shared_data / 'real_prophesee_evt3')
    topic = find_event_topic(reader)
    dec = make_decoder('evt3')
    on = off = 0
    edges = np.zeros(2, int)
    sum_t_us = 0
    for _, raw in iter_raw_messages(reader, topic.name):
        pkt = parse_event_packet(raw)
        out = dec.decode(pkt.events, time_base=pkt.time_base, width=pkt.width, height=pkt.height)
        on += int(out.polarity.sum())
        off += int((~out.polarity).sum())
        edges += np.bincount(out.trigger_edge, minlength=2)
        sum_t_us += int(out.t_ns.sum() // 1000) + int(out.trigger_t_ns.sum() // 1000)
    assert (off, on) == (218291, 125183)
    # The upstream test checks 2078 for one edge (it compares the other to the same
    # number by mistake); its checksum over all event and trigger times pins the rest.
    assert edges[0] == 2078 and edges.sum() == 4157
    assert sum_t_us == 2885601049874
    s = summarize_topic(open_bag(shared_data / 'real_prophesee_evt3'), topic)
    assert (s.off_events, s.on_events, s.width, s.height, s.packets) == (218291, 125183, 640,
                                                                         480, 517)


@pytest.fixture
def events():
    rng = np.random.default_rng(0)
    n = 5000
    t = np.sort(rng.integers(0, 20_000_000, n)) // 1000 * 1000 + 1_700_000_000_000_000_000
    return (rng.integers(0, 346, n).astype(np.uint16), rng.integers(0, 260, n).astype(np.uint16),
            t.astype(np.int64), rng.random(n) > 0.5)


@pytest.mark.parametrize('encoding', ['libcaer_cmp', 'libcaer', 'mono', 'evt3'])
def test_round_trip_every_encoding(events, encoding):
    x, y, t, p = events
    if encoding == 'evt3':
        payload = encode_evt3(x, y, t - t[0], p)
        base = 0
        expect_t = t - t[0]
    else:
        base = int(t[0])
        payload = {'libcaer_cmp': encode_libcaer_cmp, 'libcaer': encode_libcaer,
                   'mono': encode_mono}[encoding](x, y, t, p, time_base=base)
        expect_t = t
    dec = make_decoder(encoding)
    out = dec.decode(np.frombuffer(payload, np.uint8), time_base=base, width=346, height=260)
    assert np.array_equal(out.x, x) and np.array_equal(out.y, y)
    assert np.array_equal(out.polarity, p) and np.array_equal(out.t_ns, expect_t)


def test_libcaer_cmp_vectors_and_state_across_packets():
    # TIME_HIGH 0, TIME_LOW 5, ADDR_X 7, VECT_BASE_Y 10 (pol 1), VECT_8 0b101 -> y 10, 12
    # then in the next packet: ADDR_Y 3 without ADDR_X (x carries over), VECT_8 0b1 -> y 18
    words1 = [0x0000, 0x1005, 0x2007, 0x4000 | (1 << 11) | 10, 0x5005]
    words2 = [0x1001, 0x3003, 0x5001]
    dec = make_decoder('libcaer_cmp')
    a = dec.decode(np.array(words1, '<u2').view(np.uint8), time_base=1000, width=346, height=260)
    b = dec.decode(np.array(words2, '<u2').view(np.uint8), time_base=2000, width=346, height=260)
    assert a.x.tolist() == [7, 7] and a.y.tolist() == [10, 12] and a.polarity.all()
    assert a.t_ns.tolist() == [6000, 6000]
    assert b.x.tolist() == [7, 7] and b.y.tolist() == [3, 18]
    assert b.t_ns.tolist() == [3000, 3000]


def test_evt3_skips_until_time_is_valid_and_counts_triggers():
    words = [0x2005,            # ADDR_X before any time: skipped
             0x8001, 0x6002,    # TIME_HIGH 1, TIME_LOW 2 -> t = 4098 us
             0x0007,            # ADDR_Y 7
             0x2000 | 9,        # ADDR_X 9 (OFF)
             0x3000 | (1 << 11) | 20, 0x4000 | 0b11,  # VECT_BASE_X 20 ON, VECT_12 -> 20, 21
             0x5000 | 1,        # VECT_8 -> 32
             0xA000 | 1]        # external trigger, edge 1
    dec = make_decoder('evt3')
    out = dec.decode(np.array(words, '<u2').view(np.uint8), time_base=0, width=640, height=480)
    assert out.x.tolist() == [9, 20, 21, 32]
    assert out.y.tolist() == [7] * 4
    assert out.polarity.tolist() == [False, True, True, True]
    assert set(out.t_ns.tolist()) == {4098 * 1000}
    assert out.trigger_edge.tolist() == [1]


def test_unknown_encoding_and_garbage_are_counted_not_raised(events):
    x, y, t, p = events
    dec = EventStreamDecoder('event_camera_msgs/msg/EventPacket')
    payload = encode_libcaer_cmp(x, y, t, p, time_base=int(t[0]))
    good = serialize_event_packet(0, 'f', 346, 260, 1, int(t[0]), 'libcaer_cmp', payload)
    assert dec.decode(good) is not None
    assert dec.decode(good[:len(good) // 2]) is None                     # truncated
    assert dec.decode(b'\x00\x01\x00\x00' + bytes(range(7))) is None     # garbage
    weird = serialize_event_packet(0, 'f', 346, 260, 5, 0, 'wxyz', b'\x00' * 8)
    assert dec.decode(weird) is None                                     # unknown encoding
    assert dec.decode(good) is not None                                  # seq 1 again: fine
    c = dec.counters
    assert c.bad_messages == 2 and c.unknown_encoding == 1
    assert c.lost_packets == 3                                           # 1 -> 5
    with pytest.raises(DecodeError):
        make_decoder('wxyz')


def test_dvs_event_array_parse_matches_and_catches_truncation(events):
    x, y, t, p = events
    raw = serialize_dvs_event_array(123, 'cam', 346, 260, x, y, t, p)
    m = parse_dvs_event_array(raw)
    assert np.array_equal(m.x, x) and np.array_equal(m.t_ns, t) and m.header.frame_id == 'cam'
    with pytest.raises(DecodeError, match='truncated'):
        parse_dvs_event_array(raw[:-20])
    pkt = parse_event_packet(serialize_event_packet(5, 'f', 1, 2, 3, 4, 'mono', b'abc'))
    assert (pkt.seq, pkt.time_base, pkt.encoding, bytes(pkt.events)) == (3, 4, 'mono', b'abc')


def test_events_outside_the_sensor_are_dropped_and_counted():
    dec = EventStreamDecoder('dvs_msgs/msg/EventArray')
    x = np.arange(20, dtype=np.uint16)
    y = np.full(20, 5, np.uint16)
    x[3] = 400
    raw = serialize_dvs_event_array(0, 'c', 346, 260, x, y, np.arange(20), x % 2 == 0)
    batch = dec.decode(raw)
    assert len(batch) == 19 and dec.counters.outside_sensor == 1
    assert (dec.width, dec.height) == (346, 260)


def test_batched_evt3_decoding_equals_packet_by_packet(shared_data):
    from ibec3_ros.io.bag import iter_raw_messages
    reader = open_bag(shared_data / 'real_prophesee_evt3')
    topic = find_event_topic(reader)
    raws = [raw for _, raw in iter_raw_messages(reader, topic.name)]
    one = EventStreamDecoder(topic.msgtype)
    singles = [b for b in (one.decode(r) for r in raws) if b is not None]
    many = EventStreamDecoder(topic.msgtype)
    batches = [b for k in range(0, len(raws), 50) for b in many.decode_many(raws[k:k + 50])]

    def times(bs):
        return np.concatenate([b.t0_ns + np.round(b.t * 1e9).astype(np.int64) for b in bs])
    assert np.array_equal(times(singles), times(batches))
    assert np.array_equal(np.concatenate([b.x for b in singles]),
                          np.concatenate([b.x for b in batches]))
    assert many.counters.triggers == one.counters.triggers
    assert many.counters.messages == one.counters.messages == 517
