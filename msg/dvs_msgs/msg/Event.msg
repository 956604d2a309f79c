# A single DVS event (rpg_dvs_ros layout).
uint16 x
uint16 y
builtin_interfaces/Time ts
bool polarity
