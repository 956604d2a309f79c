"""The bag read by a thread of its own (``read_ahead``): the same items in the same order
as read in line, the items before an error and then the error, and no thread left behind
by a consumer that stops early."""

import threading
import time

from hypothesis import given, settings, strategies as st
import pytest

from ibec3_ros.errors import BagError
from ibec3_ros.io.bag import find_event_topic, iter_event_batches, open_bag, read_ahead


def readers() -> set[threading.Thread]:
    """The reading threads alive (another test's may linger until its generator is
    collected: each test compares against those alive when it started)."""
    return {t for t in threading.enumerate() if t.name == 'ibec3-bag-reader'}


def flatten(parts):
    return [item for part in parts for item in part]


@settings(max_examples=60, deadline=None)
@given(items=st.lists(st.integers(0, 1000), max_size=300), chunk=st.integers(1, 40),
       depth=st.integers(1, 5), fail_at=st.none() | st.integers(0, 300),
       chunk_bytes=st.none() | st.integers(1, 5000))
def test_the_items_in_order_and_an_error_after_those_before_it(items, chunk, depth, fail_at,
                                                               chunk_bytes):
    class Damage(Exception):
        pass

    def source():
        for k, item in enumerate(items):
            if k == fail_at:
                raise Damage(k)
            yield item

    fails = fail_at is not None and fail_at < len(items)
    before = readers()
    got = []
    options = dict(chunk=chunk, depth=depth, chunk_bytes=chunk_bytes, size=lambda item: item)
    if fails:
        with pytest.raises(Damage):
            for part in read_ahead(source(), **options):
                got.append(part)
    else:
        got = list(read_ahead(source(), **options))
    expected = items[:fail_at] if fails else items
    assert flatten(got) == expected
    assert all(0 < len(part) <= chunk for part in got)
    # Every list but the last is full: ``chunk`` items, or (with a byte cap) items whose
    # sizes reach the cap, the last of them the one that reached it.
    for part in got[:-1]:
        if chunk_bytes is None or sum(part) < chunk_bytes:
            assert len(part) == chunk
        else:
            assert sum(part[:-1]) < chunk_bytes
    assert readers() <= before


def test_a_consumer_that_stops_early_stops_the_reader():
    closed = threading.Event()
    read = []

    def endless():
        try:
            k = 0
            while True:
                read.append(k)
                yield k
                k += 1
        finally:
            closed.set()

    before = readers()
    parts = read_ahead(endless(), chunk=10, depth=2)
    assert next(parts) == list(range(10))
    assert len(readers() - before) == 1
    parts.close()
    assert closed.wait(5.0) and readers() <= before
    # At most depth lists ahead, plus the one being filled: the thread did not run away.
    count = len(read)
    time.sleep(0.1)
    assert len(read) == count <= 10 * (1 + 2 + 1) + 1


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    """(events, bag of EventPacket libcaer_cmp messages at 100 Hz, mcap) of 0.5 s."""
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import EVENT_PACKET
    from ibec3_ros.sim import preset, simulate
    events = simulate(preset('davis346_paper', duration_s=0.5, seed=1)).events
    bag = write_event_bag(tmp_path_factory.mktemp('read_ahead') / 'b', events,
                          msgtype=EVENT_PACKET, topic='/e', storage='mcap', rate_hz=100)
    return events, bag


def test_the_batches_of_a_bag_are_those_of_reading_it_in_line(recording):
    """The real path: decoded batches equal those decoded from the messages read one by
    one without the thread (what iter_event_batches did before)."""
    import numpy as np
    from ibec3_ros.io.bag import iter_raw_messages
    from ibec3_ros.io.decode import EventStreamDecoder
    before = readers()
    reader = open_bag(recording[1])
    topic = find_event_topic(reader)
    threaded = list(iter_event_batches(reader, topic))
    dec = EventStreamDecoder(topic.msgtype)
    in_line = dec.decode_many([raw for _, raw in iter_raw_messages(reader, topic.name)])
    reader.close()
    assert readers() <= before
    a = np.concatenate([b.t + (b.t0_ns - threaded[0].t0_ns) * 1e-9 for b in threaded])
    b = np.concatenate([b.t + (b.t0_ns - threaded[0].t0_ns) * 1e-9 for b in in_line])
    assert sum(map(len, threaded)) == sum(map(len, in_line)) > 0
    assert np.allclose(a, b, rtol=0, atol=1e-9)
    for name in ('x', 'y', 'p'):
        assert np.array_equal(np.concatenate([getattr(x, name) for x in threaded]),
                              np.concatenate([getattr(x, name) for x in in_line]))


def test_a_corrupt_bag_still_raises_a_bag_error_after_its_good_messages(recording):
    """A declared message count the bag does not hold: the batches read, then BagError
    (raised in the consumer's thread, not lost in the reader's)."""
    from ibec3_ros.io.bag import TopicInfo
    events, bag = recording
    before = readers()
    reader = open_bag(bag)
    topic = find_event_topic(reader)
    lying = TopicInfo(topic.name, topic.msgtype, topic.count + 5)
    got = []
    with pytest.raises(BagError, match=f'{topic.count} of the {topic.count + 5}'):
        for batch in iter_event_batches(reader, lying):
            got.append(len(batch))
    reader.close()
    assert sum(got) == len(events)
    assert readers() <= before
