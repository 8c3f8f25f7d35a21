"""vfi_teleop_msgs for ROS 1 Python clients (see ../README.md)."""
