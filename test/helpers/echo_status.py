"""Print the ibec3 node's ~/status as one JSON line per message.

Usage: echo_status.py TOPIC [COUNT]
"""

import json
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import rclpy


def main() -> None:
    topic = sys.argv[1]
    count = int(sys.argv[2]) if len(sys.argv) > 2 else 10 ** 9
    rclpy.init()
    node = rclpy.create_node('test_status_echo')
    got = [0]

    def on_status(msg):
        for st in msg.status:
            print('STATUS ' + json.dumps({'level': int.from_bytes(st.level, 'little')
                                          if isinstance(st.level, bytes) else int(st.level),
                                          'message': st.message, 't': time.monotonic(),
                                          'values': {kv.key: kv.value for kv in st.values}}),
                  flush=True)
        got[0] += 1

    node.create_subscription(DiagnosticArray, topic, on_status, 10)
    try:
        while rclpy.ok() and got[0] < count:
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
