"""Physics of the hub and the tethers (no ROS)."""
