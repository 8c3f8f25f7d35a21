# A pinhole camera's calibration (sensor_msgs/CameraInfo, ROS 1: D, K, R, P upper case), published beside its images.
# Pixel coordinates: (0, 0) the centre of the top-left pixel, u to the right, v down; the camera
# frame: +x right, +y down, +z along the optical axis.
std_msgs/Header header     # the stamp and frame_id of the images it describes
uint32 height              # pixels
uint32 width               # pixels
string distortion_model    # "plumb_bob": D = (k1, k2, t1, t2, k3)
float64[] D                # distortion parameters
float64[9] K               # intrinsic matrix [fx 0 cx; 0 fy cy; 0 0 1], row major
float64[9] R               # rectification rotation, row major (identity for a mono camera)
float64[12] P              # projection matrix [fx' 0 cx' Tx; 0 fy' cy' Ty; 0 0 1 0]; a stereo pair's right: Tx = -fx' b
uint32 binning_x           # 0 or 1: no binning
uint32 binning_y
RegionOfInterest roi       # all zero: the full resolution
