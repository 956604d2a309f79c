# A packet of encoded camera events (ros-event-camera layout).
# The payload in `events` is decoded according to `encoding`
# (libcaer_cmp, libcaer, evt3, mono, trigger).

std_msgs/Header header
uint32 height
uint32 width

uint64 seq        # sequence number; gaps mean lost packets
uint64 time_base  # ns; event ROS time = time_base + decoded event time
string encoding
bool is_bigendian

uint8[] events
