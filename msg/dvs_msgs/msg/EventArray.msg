# A packet of DVS events (rpg_dvs_ros layout).
std_msgs/Header header
uint32 height
uint32 width
Event[] events
