"""Call a std_srvs/Trigger service once and print its answer as JSON.

Usage: call_trigger.py SERVICE [TIMEOUT_S]
"""

import json
import sys

import rclpy
from std_srvs.srv import Trigger


def main() -> None:
    name = sys.argv[1]
    timeout = float(sys.argv[2]) if len(sys.argv) > 2 else 60.0
    rclpy.init()
    node = rclpy.create_node('test_trigger_client')
    client = node.create_client(Trigger, name)
    if not client.wait_for_service(timeout_sec=timeout):
        print(json.dumps({'error': f'{name} not available'}), flush=True)
        sys.exit(2)
    future = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        print(json.dumps({'error': 'no answer'}), flush=True)
        sys.exit(3)
    res = future.result()
    print('RESULT ' + json.dumps({'success': res.success, 'message': res.message}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
