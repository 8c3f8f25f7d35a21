# std_msgs/Empty: no fields in ROS 1
