"""esail_ros: E-sail radial deployment simulator and ROS 2 service."""
