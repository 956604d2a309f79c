"""rclpy message classes and conversions shared by the node and the player."""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import CameraInfo as CameraInfoMsg
from sensor_msgs.msg import Image

from .core.camera_info import CameraInfo
from .errors import ArgumentError
from .io.bag import IMAGE
from .io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET

__all__ = ['message_class', 'image_message', 'camera_info_message']


def message_class(type_name: str):
    """The rclpy class of a supported event message type (or sensor_msgs/Image, a frame
    camera's).

    Raises
    ------
    ImportError
        The interface package is not installed (see the README).
    ValueError
        Not an event message type.
    """
    if type_name == DVS_EVENT_ARRAY:
        from dvs_msgs.msg import EventArray
        return EventArray
    if type_name == EVENT_PACKET:
        from event_camera_msgs.msg import EventPacket
        return EventPacket
    if type_name == IMAGE:
        return Image
    raise ArgumentError(f'unsupported event type {type_name}')


def image_message(array: np.ndarray, encoding: str, stamp, frame_id: str) -> Image:
    """A sensor_msgs/Image from a uint8 array (mono8 or bgr8), without cv_bridge."""
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(array.shape[0]), int(array.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(array.strides[0])
    msg.data = np.ascontiguousarray(array).tobytes()
    return msg


def camera_info_message(info: CameraInfo, stamp, frame_id: str) -> CameraInfoMsg:
    """A sensor_msgs/CameraInfo of a calibration."""
    msg = CameraInfoMsg()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    cam = info.camera
    msg.width, msg.height = cam.width, cam.height
    msg.distortion_model = cam.model
    msg.d = [float(v) for v in cam.D]
    msg.k = [float(v) for v in cam.K.ravel()]
    msg.r = [float(v) for v in info.R.ravel()]
    msg.p = [float(v) for v in info.P.ravel()]
    return msg
