"""Publish known dvs_msgs/EventArray and event_camera_msgs/EventPacket messages.

Usage: publish_events.py COUNT. Message k carries k + 1 events with x = 10 k + i,
y = 5 + i, times 1000 ns apart, alternating polarity, and an EventPacket with payload
bytes 0..(k + 3) and seq 100 + k. Publishes until the receiver has had time to match,
then exits.
"""

import sys
import time

from builtin_interfaces.msg import Time
from dvs_msgs.msg import Event, EventArray
from event_camera_msgs.msg import EventPacket
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy


def main() -> None:
    count = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('test_event_publisher')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub_a = node.create_publisher(EventArray, '/test/events_dvs', qos)
    pub_p = node.create_publisher(EventPacket, '/test/events_packet', qos)
    deadline = time.monotonic() + 20
    while (pub_a.get_subscription_count() == 0 or pub_p.get_subscription_count() == 0) and \
            time.monotonic() < deadline:
        time.sleep(0.05)
    print('matched', flush=True)
    time.sleep(0.5)
    for k in range(count):
        msg = EventArray(width=346, height=260)
        msg.header.frame_id = 'test'
        msg.header.stamp = Time(sec=100 + k, nanosec=0)
        msg.events = [Event(x=10 * k + i, y=5 + i, ts=Time(sec=100 + k, nanosec=1000 * i),
                            polarity=bool(i % 2)) for i in range(k + 1)]
        pub_a.publish(msg)
        pkt = EventPacket(width=346, height=260, seq=100 + k, time_base=123456789 + k,
                          encoding='libcaer_cmp', is_bigendian=False)
        pkt.events = bytes(range(k + 4))
        pub_p.publish(pkt)
        time.sleep(0.05)
    print('published', count, flush=True)
    time.sleep(2.0)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
