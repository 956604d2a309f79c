"""Publish bad event_camera_msgs/EventPacket messages on a topic, then exit.

Usage: publish_bad.py TOPIC. Sends, as raw bytes: garbage, a truncated packet, an
unknown encoding, events outside the sensor, time going backwards and a time jump.
"""

import sys
import time

import numpy as np
import rclpy
from event_camera_msgs.msg import EventPacket
from rclpy.qos import QoSProfile, ReliabilityPolicy

from ibec3_ros.io.cdr import serialize_event_packet
from ibec3_ros.io.codecs import encode_mono


def packet(seq, t0_ns, encoding='mono', x=None, n=2000):
    rng = np.random.default_rng(seq)
    x = rng.integers(0, 346, n) if x is None else x
    y = rng.integers(0, 260, len(x))
    t = t0_ns + np.sort(rng.integers(0, 30_000_000, len(x)))
    p = rng.random(len(x)) > 0.5
    payload = encode_mono(x, y, t, p, time_base=t0_ns)
    return serialize_event_packet(t0_ns, 'cam', 346, 260, seq, t0_ns, encoding, payload)


def main() -> None:
    topic = sys.argv[1]
    rclpy.init()
    node = rclpy.create_node('test_bad_publisher')
    pub = node.create_publisher(EventPacket, topic, QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    now = time.time_ns()
    good = packet(1, now)
    messages = [
        ('garbage', b'\x00\x01\x00\x00' + bytes(range(40))),
        ('good', good),
        ('truncated', good[:len(good) // 3]),
        ('unknown encoding', packet(2, now + 40_000_000, encoding='foo')),
        ('outside sensor', packet(3, now + 80_000_000, x=np.full(500, 1000))),
        ('good', packet(4, now + 120_000_000)),
        ('backwards', packet(5, now - 5_000_000_000)),
        ('jump', packet(6, now + 100_000_000_000)),
    ]
    for name, raw in messages:
        pub.publish(raw)
        print('sent', name, flush=True)
        time.sleep(0.1)
    time.sleep(1.0)
    print('done', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
