"""ibec3_ros: event camera calibration from raw events and a waved checkerboard (IBEC3).

Layers, bottom up:

- :mod:`ibec3_ros.core`: ROS-free numerical pipeline (numpy, scipy, OpenCV).
- :mod:`ibec3_ros.io`: event message decoders and ROS 2 bag reading/writing (rosbags).
- :mod:`ibec3_ros.node` and :mod:`ibec3_ros.cli`: the rclpy node and the command line.
"""

import os as _os

# The pipeline works on one thread by design (the node's worker). OpenBLAS's own threads
# spin-wait after every small numpy dot product and took the machine's second core from
# DDS and the camera driver (measured: 100 % of a core, and windows dropped in the node).
# This takes effect when ibec3_ros is imported before numpy, as in every entry point.
_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

__version__ = '0.1.0'
