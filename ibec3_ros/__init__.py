"""ibec3_ros: event camera calibration from raw events and a waved checkerboard (IBEC3).

Layers, bottom up:

- :mod:`ibec3_ros.core`: ROS-free numerical pipeline (numpy, scipy, OpenCV).
- :mod:`ibec3_ros.io`: event message decoders and ROS 2 bag reading/writing (rosbags).
- :mod:`ibec3_ros.node` and :mod:`ibec3_ros.cli`: the rclpy node and the command line.
"""

__version__ = '0.1.0'
