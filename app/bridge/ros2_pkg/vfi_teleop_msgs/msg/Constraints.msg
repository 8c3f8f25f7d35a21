# every constraint of the scene, this control period
std_msgs/Header header
ConstraintState[] constraints
