"""Count the images on a few topics; print a JSON summary on SIGINT or after N seconds.

Usage: echo_images.py SECONDS TOPIC [TOPIC ...]
"""

import json
import sys
import time

import rclpy
from sensor_msgs.msg import Image


def main() -> None:
    seconds = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('test_image_echo')
    seen = {t: {'count': 0, 'encoding': None, 'size': None} for t in sys.argv[2:]}

    def make(topic):
        def on_image(msg):
            s = seen[topic]
            s['count'] += 1
            s['encoding'] = msg.encoding
            s['size'] = [msg.width, msg.height, msg.step, len(msg.data)]
        return on_image

    for topic in seen:
        node.create_subscription(Image, topic, make(topic), 10)
    print('ready', flush=True)
    deadline = time.monotonic() + seconds
    try:
        while rclpy.ok() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    print('IMAGES ' + json.dumps(seen), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
