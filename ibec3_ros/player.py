"""``ibec3 play``: publish a bag's event messages over ROS 2 with their recorded timing.

Where ``ros2 bag play`` is not available. Messages are sent as serialized bytes; by
default every time in them (header stamps, event times of dvs_msgs, ``time_base`` of
time-based EventPacket encodings) is shifted so that the recording looks live.
"""

from __future__ import annotations

from pathlib import Path
import sys
import time

from .io.bag import find_event_topic, iter_raw_messages, open_bag
from .io.cdr import (DVS_EVENT_ARRAY, parse_dvs_event_array, parse_event_packet,
                     serialize_dvs_event_array, serialize_event_packet)

__all__ = ['play_bag', 'restamp']

# Encodings whose event times are relative to time_base (so shifting it shifts them).
_TIME_BASED = ('libcaer_cmp', 'libcaer', 'mono')


def restamp(msgtype: str, raw: bytes, offset_ns: int) -> bytes:
    """Shift every time in one serialized event message by ``offset_ns``."""
    if offset_ns == 0:
        return raw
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


def play_bag(path: str | Path, *, topic: str | None = None, remap: str | None = None,
             rate: float = 1.0, keep_stamps: bool = False, wait_subscriber_s: float = 10.0
             ) -> int:
    """Publish a bag's event topic in real time (times ``1 / rate``); return an exit code."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from .ros_messages import message_class

    if rate <= 0:
        raise ValueError('--rate must be positive')
    reader = open_bag(path)
    info = find_event_topic(reader, topic)
    rclpy.init()
    node = rclpy.create_node('ibec3_player')
    try:
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(message_class(info.msgtype), remap or info.name, qos)
        deadline = time.monotonic() + wait_subscriber_s
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        print(f'playing {info.count} messages of {info.name} [{info.msgtype}] on '
              f'{pub.topic_name} ({pub.get_subscription_count()} subscribers)', flush=True)
        start_wall = None
        start_bag = None
        offset = 0
        sent = 0
        for stamp, raw in iter_raw_messages(reader, info.name, expected=info.count):
            if start_wall is None:
                start_wall = time.monotonic()
                start_bag = stamp
                offset = 0 if keep_stamps else time.time_ns() - stamp
            due = start_wall + (stamp - start_bag) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pub.publish(restamp(info.msgtype, bytes(raw), offset))
            sent += 1
            if sent % 100 == 0:
                print(f'played {sent}/{info.count}', flush=True)
        elapsed = time.monotonic() - start_wall if start_wall is not None else 0.0
        print(f'done: {sent} messages in {elapsed:.1f} s', flush=True)
        time.sleep(0.3)  # let the last messages leave before the node goes away
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130
    finally:
        reader.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
