"""ibec3_ros: event camera calibration from raw events and a waved checkerboard (IBEC3).

Layers, bottom up:

- :mod:`ibec3_ros.core`: ROS-free numerical pipeline (numpy, scipy, OpenCV).
- :mod:`ibec3_ros.io`: event message decoders, bags and other recordings.
- :mod:`ibec3_ros.driver`: event batches to windows to a session, for every input.
- :mod:`ibec3_ros.live` and :mod:`ibec3_ros.offline`: a live stream's feeder, recordings.
- outputs: :mod:`ibec3_ros.results`, :mod:`ibec3_ros.report`, :mod:`ibec3_ros.draw`.
- :mod:`ibec3_ros.node` and :mod:`ibec3_ros.cli`: the rclpy node and the command line.
- :mod:`ibec3_ros.sim`: the event camera simulator (tests, benchmarks, the demo).
"""

__version__ = '0.1.0'
