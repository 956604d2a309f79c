"""A driver's sensor_msgs/srv/SetCameraInfo, as camera_info_manager offers it.

Usage: set_camera_info_server.py SERVICE. Prints each request as one JSON line.
"""

import json
import sys

import rclpy
from sensor_msgs.srv import SetCameraInfo


def main() -> None:
    rclpy.init()
    node = rclpy.create_node('test_camera_driver')

    def on_set(request, response):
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
