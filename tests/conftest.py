import os

from esail_ros.ros_tools import loopback_env
from esail_ros.ros_tools.domain import reserve_domain_id

# Every test process talks DDS on its own domain, on loopback only (ROS tests): a free
# ROS_DOMAIN_ID reserved (a lock file, see esail_ros.ros_tools.domain) for the life of
# this process, before any rclpy.init here or in a child, so that a concurrent test run,
# `esail launch` or benchmark never shares it. Children given ROS_DOMAIN.fd (pass_fds)
# keep it reserved while they live.
ROS_DOMAIN = reserve_domain_id()
os.environ["ROS_DOMAIN_ID"] = str(ROS_DOMAIN.domain_id)
# DDS on the loopback interface only, as `esail launch` runs the service (the Fast DDS
# profile shipped with the package, docs/network.md); children inherit it.
loopback_env(os.environ)
os.environ.setdefault("MPLBACKEND", "Agg")
