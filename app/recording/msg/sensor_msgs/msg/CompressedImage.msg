# A compressed image (sensor_msgs/msg/CompressedImage, ROS 2): what image_transport's "compressed"
# plugin publishes under <image topic>/compressed.
std_msgs/Header header  # stamp: the time the image is of; frame_id: the camera's optical frame
string format           # "jpeg" or "png" (image_transport adds the raw encoding: "rgb8; jpeg compressed bgr8")
uint8[] data            # the compressed image's bytes
