"""Count the images on a few topics; print a JSON summary on SIGINT or after N seconds.

Usage: echo_images.py SECONDS TOPIC [TOPIC ...]
"""

import json
import sys
import time

import rclpy
import rclpy.executors
from sensor_msgs.msg import Image


def main() -> None:
    seconds = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('test_image_echo')
    seen = {t: {'count': 0, 'encoding': None, 'size': None, 'frame_id': None, 'stamp_s': None}
            for t in sys.argv[2:]}
    take_errors = []

    def make(topic):
        def on_image(msg):
            s = seen[topic]
            s['count'] += 1
            s['encoding'] = msg.encoding
            s['size'] = [msg.width, msg.height, msg.step, len(msg.data)]
            s['frame_id'] = msg.header.frame_id
            s['stamp_s'] = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        return on_image

    for topic in seen:
        node.create_subscription(Image, topic, make(topic), 10)
    print('ready', flush=True)
    deadline = time.monotonic() + seconds
    try:
        while rclpy.ok() and time.monotonic() < deadline:
            try:
                rclpy.spin_once(node, timeout_sec=0.1)
            except RuntimeError as err:   # rclpy failing to take one message: count, go on
                take_errors.append(str(err))
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass   # SIGINT: rclpy may shut the context down before Python raises
    print('IMAGES ' + json.dumps({**seen, 'take_errors': take_errors}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
