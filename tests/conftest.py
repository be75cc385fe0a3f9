import os

from esail_ros.ros_tools.domain import reserve_domain_id

# Every test process talks DDS on its own domain, on localhost only (ROS tests): a free
# ROS_DOMAIN_ID reserved (a lock file, see esail_ros.ros_tools.domain) for the life of
# this process, before any rclpy.init here or in a child, so that a concurrent test run,
# `esail launch` or benchmark never shares it. Children given ROS_DOMAIN.fd (pass_fds)
# keep it reserved while they live.
ROS_DOMAIN = reserve_domain_id()
os.environ["ROS_DOMAIN_ID"] = str(ROS_DOMAIN.domain_id)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("MPLBACKEND", "Agg")
