"""A driver's sensor_msgs/srv/SetCameraInfo, as camera_info_manager offers it.

Usage: set_camera_info_server.py SERVICE [DELAY_S]. Prints each request as one JSON
line; with DELAY_S, answers that much later (a slow driver).
"""

import json
import sys
import time

import rclpy
from sensor_msgs.srv import SetCameraInfo


def main() -> None:
    rclpy.init()
    node = rclpy.create_node('test_camera_driver')

    delay = float(sys.argv[2]) if len(sys.argv) > 2 else 0.0

    def on_set(request, response):
        time.sleep(delay)
        info = request.camera_info
        print('CAMERA_INFO ' + json.dumps({'k': list(info.k), 'd': list(info.d),
                                           'model': info.distortion_model,
                                           'width': info.width}), flush=True)
        response.success = True
        response.status_message = 'stored'
        return response

    node.create_service(SetCameraInfo, sys.argv[1], on_set)
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
