"""Receive the messages of publish_events.py and print one JSON line per message.

Usage: receive_events.py COUNT. Subscribes to EventArray normally (rclpy objects) and to
EventPacket raw (CDR bytes parsed by ibec3_ros.io.cdr), as the node does.
"""

import json
import sys
import time

from dvs_msgs.msg import EventArray
from event_camera_msgs.msg import EventPacket
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from ibec3_ros.io.cdr import parse_event_packet


def main() -> None:
    count = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('test_event_receiver')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    seen = {'dvs': 0, 'packet': 0}

    def on_array(msg):
        seen['dvs'] += 1
        print(json.dumps({'type': 'dvs', 'stamp': msg.header.stamp.sec, 'width': msg.width,
                          'x': [e.x for e in msg.events], 'y': [e.y for e in msg.events],
                          'ns': [e.ts.nanosec for e in msg.events],
                          'pol': [bool(e.polarity) for e in msg.events]}), flush=True)

    def on_packet(data):
        pkt = parse_event_packet(data)
        seen['packet'] += 1
        print(json.dumps({'type': 'packet', 'seq': pkt.seq, 'time_base': pkt.time_base,
                          'encoding': pkt.encoding, 'payload': pkt.events.tolist()}), flush=True)

    node.create_subscription(EventArray, '/test/events_dvs', on_array, qos)
    node.create_subscription(EventPacket, '/test/events_packet', on_packet, qos, raw=True)
    print('ready', flush=True)
    deadline = time.monotonic() + 30
    while rclpy.ok() and time.monotonic() < deadline and min(seen.values()) < count:
        rclpy.spin_once(node, timeout_sec=0.1)
    print('done', json.dumps(seen), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
