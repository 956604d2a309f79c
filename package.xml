<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ibec3_ros</name>
  <version>0.1.0</version>
  <description>
    Event camera calibration from raw events and a waved, printed checkerboard (IBEC3):
    contrast maximization per time window, Images of Warped Events, checkerboard corners
    on them, and OpenCV calibration. A live node and an offline command line.
  </description>
  <maintainer email="ibec3@example.com">ibec3_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- The decoders' C kernels (optional: without them numpy decodes, more slowly). -->
  <build_depend>python3-dev</build_depend>
  <build_depend>python3-numpy</build_depend>
  <depend>rclpy</depend>
  <depend>rcl_interfaces</depend>
  <depend>sensor_msgs</depend>
  <depend>std_srvs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- rosbags has no rosdep key in Jazzy's rosdistro: install it with pip. -->
  <exec_depend>rosbags</exec_depend>
  <!-- Recordings that are not bags: HDF5 event files (h5py), AEDAT4 (aedat: no rosdep
       key, install it with pip; only ibec3 calibrate/info/play of .aedat4 files need it). -->
  <exec_depend>python3-h5py</exec_depend>
  <exec_depend>aedat</exec_depend>
  <!-- mcap reads damaged (cut) MCAP bags record by record; no rosdep key in Jazzy
       (pip install mcap), only needed to salvage a damaged bag. -->
  <exec_depend>mcap</exec_depend>
  <!-- The event message types the node consumes; optional at run time
       (ros-jazzy-event-camera-msgs, or msg/ of this repository). -->
  <exec_depend>event_camera_msgs</exec_depend>
  <!-- dvs_msgs (the DAVIS driver's EventArray) has no Jazzy release: msg/dvs_msgs of this
       repository builds it (colcon finds it there). -->
  <!-- launch/ibec3.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- dv-processing (no rosdep key: pip install dv-processing) writes the AEDAT4 file
       the reader's test reads. -->
  <test_depend>dv_processing</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
