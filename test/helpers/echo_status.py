"""Print the ibec3 node's ~/status as one JSON line per message.

Usage: echo_status.py TOPIC [COUNT]
"""

import json
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
import rclpy.executors


def main() -> None:
    topic = sys.argv[1]
    count = int(sys.argv[2]) if len(sys.argv) > 2 else 10 ** 9
    rclpy.init()
    node = rclpy.create_node('test_status_echo')
    got = [0]

    def on_status(msg):
        for st in msg.status:
            stamp = msg.header.stamp
            print('STATUS ' + json.dumps({'level': int.from_bytes(st.level, 'little')
                                          if isinstance(st.level, bytes) else int(st.level),
                                          'name': st.name, 'hardware_id': st.hardware_id,
                                          'frame_id': msg.header.frame_id,
                                          'stamp_s': stamp.sec + stamp.nanosec * 1e-9,
                                          'message': st.message, 't': time.monotonic(),
                                          'values': {kv.key: kv.value for kv in st.values}}),
                  flush=True)
        got[0] += 1

    node.create_subscription(DiagnosticArray, topic, on_status, 10)
    try:
        while rclpy.ok() and got[0] < count:
            try:
                rclpy.spin_once(node, timeout_sec=0.1)
            except RuntimeError as err:   # rclpy failing to take one message: say so, go on
                print(f'TAKE_ERROR {err}', flush=True)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass   # SIGINT: rclpy may shut the context down before Python raises
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
