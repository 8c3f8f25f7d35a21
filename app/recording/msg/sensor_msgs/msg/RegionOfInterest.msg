# A rectangle of an image (sensor_msgs/msg/RegionOfInterest, ROS 2), in pixels; all zero: the whole image.
uint32 x_offset  # leftmost pixel of the region (0 if it includes the left edge)
uint32 y_offset  # topmost pixel of the region (0 if it includes the top edge)
uint32 height
uint32 width
bool do_rectify  # whether a rectified image is wanted of the region
