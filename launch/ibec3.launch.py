"""Launch ibec3_node: ``ros2 launch ibec3_ros ibec3.launch.py``.

Arguments (``name:=value``):

- ``params_file``: a ROS 2 params file (default: the installed ``config/ibec3.yaml``);
- ``event_topic``: the topic the camera driver publishes on; the node's event subscription
  (the params file's ``event_topic``) is remapped to it ('' = no remap);
- ``namespace``: the node's namespace, e.g. a camera's (its ``~/`` topics and services
  follow it).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _node(context):
    from ibec3_ros.config import load_config
    params_file = LaunchConfiguration('params_file').perform(context)
    target = LaunchConfiguration('event_topic').perform(context)
    # Remap from the name the node subscribes to, whatever the params file sets it to.
    configured = load_config(params_file).event_topic
    remappings = [(configured, target)] if target and target != configured else []
    return [Node(package='ibec3_ros', executable='ibec3_node', name='ibec3',
                 namespace=LaunchConfiguration('namespace'), parameters=[params_file],
                 remappings=remappings, output='screen', emulate_tty=True)]


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('ibec3_ros'), 'config',
                                  'ibec3.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS 2 params file of the node'),
        DeclareLaunchArgument('event_topic', default_value='',
                              description="event topic of the camera driver ('' = as in "
                                          'params_file)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the node'),
        OpaqueFunction(function=_node),
    ])
