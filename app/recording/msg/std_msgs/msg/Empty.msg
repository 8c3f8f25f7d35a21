# ROS 2 gives an empty message this one member (rosidl; its type hash includes it)
uint8 structure_needs_at_least_one_member
