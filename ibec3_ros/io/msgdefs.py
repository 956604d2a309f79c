"""The event message definitions of ``msg/``, registered with rosbags.

The same ``.msg`` files build the rclpy interface packages (see the README); here they
teach a rosbags typestore the types, so bags can be written and read without a ROS
installation.
"""

from __future__ import annotations

from functools import lru_cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..resources import msg_dir

__all__ = ['EVENT_TYPES', 'typestore', 'message_definition']

# Full type name -> (package, file stem)
EVENT_TYPES = {
    'dvs_msgs/msg/Event': ('dvs_msgs', 'Event'),
    'dvs_msgs/msg/EventArray': ('dvs_msgs', 'EventArray'),
    'event_camera_msgs/msg/EventPacket': ('event_camera_msgs', 'EventPacket'),
}


def message_definition(type_name: str) -> str:
    """Text of the ``.msg`` file of one of :data:`EVENT_TYPES`."""
    package, stem = EVENT_TYPES[type_name]
    return (msg_dir() / package / 'msg' / f'{stem}.msg').read_text(encoding='utf-8')


@lru_cache(maxsize=1)
def typestore():
    """A ROS 2 Jazzy typestore with the event types of ``msg/`` added."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in EVENT_TYPES:
        types.update(get_types_from_msg(message_definition(name), name))
    store.register(types)
    return store
