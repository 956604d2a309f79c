"""``ibec3 play``: publish recordings' event messages over ROS 2 with their recorded timing.

Where ``ros2 bag play`` is not available. Messages are sent as serialized bytes; by
default every time in them (header stamps, event times of dvs_msgs, ``time_base`` of
time-based EventPacket encodings) is shifted so that the recording looks live. A bag's
sensor_msgs/Image topics (a rig's frame cameras) play beside its event topics, their
header stamps shifted alike.
Recordings that are not bags (:mod:`ibec3_ros.io.recordings`) are sent as
dvs_msgs/EventArray messages of 1 / ``message_rate_hz`` seconds each. Several inputs play
one after the other, ``gap_s`` apart (as a person moving the camera between held poses).
"""

from __future__ import annotations

from pathlib import Path
import signal
import struct
import sys
import threading
import time

from typing import Iterator

import numpy as np

from .errors import ConfigError
from .io.bag import IMAGE, bag_topics, find_event_topic, iter_topics_messages, open_bag
from .io.cdr import (DVS_EVENT_ARRAY, parse_dvs_event_array, parse_event_packet,
                     serialize_dvs_event_array, serialize_event_packet)
from .io.recordings import iter_recording, recording_kind

__all__ = ['play_inputs', 'restamp', 'recording_messages']

# Encodings whose event times are relative to time_base (so shifting it shifts them).
_TIME_BASED = ('libcaer_cmp', 'libcaer', 'mono')


def restamp(msgtype: str, raw: bytes, offset_ns: int) -> bytes:
    """Shift every time in one serialized event message (or sensor_msgs/Image: its header
    stamp) by ``offset_ns``."""
    if offset_ns == 0:
        return raw
    if msgtype == IMAGE:
        return _restamp_header(raw, offset_ns)
    if msgtype == DVS_EVENT_ARRAY:
        m = parse_dvs_event_array(raw)
        return serialize_dvs_event_array(m.header.stamp_ns + offset_ns, m.header.frame_id,
                                         m.width, m.height, m.x, m.y, m.t_ns + offset_ns,
                                         m.polarity)
    p = parse_event_packet(raw)
    time_base = p.time_base + offset_ns if p.encoding in _TIME_BASED else p.time_base
    return serialize_event_packet(p.header.stamp_ns + offset_ns, p.header.frame_id, p.width,
                                  p.height, p.seq, time_base, p.encoding, p.events,
                                  p.is_bigendian)


def _restamp_header(raw: bytes, offset_ns: int) -> bytes:
    """A CDR message that starts with a std_msgs/Header, its stamp shifted by
    ``offset_ns`` (the stamp is the first field after the 4-byte encapsulation: int32
    sec, uint32 nanosec, in the byte order the encapsulation names)."""
    fmt = '<iI' if raw[1] == 1 else '>iI'
    sec, nanosec = struct.unpack_from(fmt, raw, 4)
    stamp = sec * 10**9 + nanosec + offset_ns
    out = bytearray(raw)
    struct.pack_into(fmt, out, 4, stamp // 10**9, stamp % 10**9)
    return bytes(out)


def recording_messages(path: str | Path, *, rate_hz: float = 30.0, frame_id: str = 'camera'
                       ) -> Iterator[tuple[int, bytes]]:
    """(stamp ns, serialized dvs_msgs/EventArray) of a recording that is not a bag: one
    message per 1 / rate_hz seconds of events, stamped with its last event's time."""
    period_ns = int(1e9 / rate_hz)
    for batch in iter_recording(path):
        t_ns = batch.t0_ns + np.round(batch.t * 1e9).astype(np.int64)
        slot = (t_ns - t_ns[0]) // period_ns
        edges = np.flatnonzero(np.diff(slot)) + 1
        for lo, hi in zip(np.r_[0, edges], np.r_[edges, len(t_ns)]):
            yield int(t_ns[hi - 1]), serialize_dvs_event_array(
                int(t_ns[hi - 1]), frame_id, batch.width, batch.height, batch.x[lo:hi],
                batch.y[lo:hi], t_ns[lo:hi], batch.p[lo:hi] > 0)


def play_inputs(paths: list[str | Path], *, topics: list[str] | None, remap: str | None,
                rate: float, keep_stamps: bool, wait_subscriber_s: float, gap_s: float,
                message_rate_hz: float) -> int:
    """Publish recordings in real time (times ``1 / rate``), one after the other; return an
    exit code. Every choice is the caller's (``ibec3 play``'s options hold the defaults).

    Bags publish their event topic's messages as recorded, or those of several event
    topics (``topics``: a rig's cameras) in the order they were received, every time
    shifted by one offset; other recordings publish dvs_msgs/EventArray messages on
    ``remap`` (default ``/dvs/events``).
    """
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from .ros_messages import message_class

    if not (rate > 0 and message_rate_hz > 0 and gap_s >= 0):
        raise ConfigError('--rate and --message-rate must be positive, --gap not negative')
    if remap and topics and len(topics) > 1:
        raise ConfigError('--remap renames one topic: give one --topic with it')
    sources = []     # per input: {topic: type}, message count (None: not a bag), source
    for path in paths:   # every input opened (and checked) before anything is sent
        if recording_kind(path) == 'rosbag2':
            reader = open_bag(path)
            images = {t.name: t for t in bag_topics(reader) if t.msgtype == IMAGE}
            infos = [images[t] if t in images else find_event_topic(reader, t)
                     for t in (topics or [None])]
            types = {i.name: i.msgtype for i in infos}
            sources.append((types, sum(i.count for i in infos), reader))
        else:
            sources.append(({'/dvs/events': DVS_EVENT_ARRAY}, None, path))
    from rclpy.signals import SignalHandlerOptions
    # Python's own SIGINT handling only: rclpy's would shut the context down under a
    # publish in progress (an error, exit 1) before any KeyboardInterrupt, and none comes
    # at all where SIGINT was inherited ignored (a job started with & by a script).
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
    node = rclpy.create_node('ibec3_player')
    publishers = {}
    try:
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        for types, _, _ in sources:
            for name, msgtype in types.items():
                key = (remap or name, msgtype)
                if key not in publishers:
                    publishers[key] = node.create_publisher(message_class(msgtype), key[0],
                                                            qos)
        deadline = time.monotonic() + wait_subscriber_s
        while any(p.get_subscription_count() == 0 for p in publishers.values()) and \
                time.monotonic() < deadline:
            time.sleep(0.05)
        sent = 0
        wall_start = time.monotonic()
        next_start = None
        for (types, count, source), path in zip(sources, paths):
            pubs = {name: publishers[(remap or name, msgtype)] for name, msgtype in types.items()}
            print(f'playing {path}: {count if count is not None else "the"} messages of ' +
                  ', '.join(f'{name} [{types[name]}] on {pub.topic_name} '
                            f'({pub.get_subscription_count()} subscribers)'
                            for name, pub in pubs.items()), flush=True)
            if count is not None:
                messages = iter_topics_messages(source, list(types), expected=count)
            else:
                messages = (('/dvs/events', stamp, raw) for stamp, raw in
                            recording_messages(source, rate_hz=message_rate_hz))
            start_wall = start_stamp = None
            offset = 0
            for k, (name, stamp, raw) in enumerate(messages, 1):
                if start_wall is None:
                    start_wall = max(time.monotonic(), next_start or 0.0)
                    start_stamp = stamp
                    offset = 0 if keep_stamps else (
                        time.time_ns() + int((start_wall - time.monotonic()) * 1e9) - stamp)
                due = start_wall + (stamp - start_stamp) * 1e-9 / rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                pubs[name].publish(restamp(types[name], bytes(raw), offset))
                sent += 1
                if k % 100 == 0:
                    print(f'played {k}' + (f'/{count}' if count is not None else ''),
                          flush=True)
            next_start = time.monotonic() + gap_s / rate
        print(f'done: {sent} messages in {time.monotonic() - wall_start:.1f} s', flush=True)
        time.sleep(0.3)  # let the last messages leave before the node goes away
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130
    finally:
        for _, count, source in sources:
            if count is not None:
                source.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
