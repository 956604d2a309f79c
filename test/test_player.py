"""``ibec3 play``'s restamping of a bag's frames (sensor_msgs/Image), against the
message deserialized by rosbags."""

import numpy as np
from hypothesis import given, settings, strategies as st

from ibec3_ros.io.bag import IMAGE
from ibec3_ros.io.msgdefs import typestore
from ibec3_ros.player import restamp

STORE = typestore()
Image = STORE.types[IMAGE]
Header = STORE.types['std_msgs/msg/Header']
Time = STORE.types['builtin_interfaces/msg/Time']


@settings(max_examples=200, deadline=None)
@given(sec=st.integers(0, 2 ** 31 - 2), nanosec=st.integers(0, 10 ** 9 - 1),
       offset_ns=st.integers(-10 ** 9, 10 ** 12), frame_id=st.text(max_size=12),
       pixels=st.binary(max_size=64), little=st.booleans())
def test_a_frame_restamped_keeps_all_but_its_stamp(sec, nanosec, offset_ns, frame_id, pixels,
                                                   little):
    stamp = sec * 10 ** 9 + nanosec
    if stamp + offset_ns < 0 or stamp + offset_ns >= 2 ** 31 * 10 ** 9:
        return
    msg = Image(Header(Time(sec, nanosec), frame_id), 1, len(pixels), 'mono8', 0, len(pixels),
                np.frombuffer(pixels, np.uint8))
    raw = bytes(STORE.serialize_cdr(msg, IMAGE, little_endian=little))
    out = STORE.deserialize_cdr(restamp(IMAGE, raw, offset_ns), IMAGE)
    assert out.header.stamp.sec * 10 ** 9 + out.header.stamp.nanosec == stamp + offset_ns
    assert 0 <= out.header.stamp.nanosec < 10 ** 9
    assert out.header.frame_id == frame_id and out.encoding == 'mono8'
    assert bytes(out.data) == pixels and len(restamp(IMAGE, raw, offset_ns)) == len(raw)
