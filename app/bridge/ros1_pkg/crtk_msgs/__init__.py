"""crtk_msgs for ROS 1 Python clients without a catkin workspace (see ../README.md)."""
