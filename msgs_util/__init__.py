"""ROS-side helpers of esail_ros: numpy <-> message conversion, schemas, QoS, names.

Nothing in ``esail_ros.model`` or ``esail_ros.integrator`` imports this package;
the nodes in ``esail_ros.nodes`` and the tools in ``esail_ros.ros_tools`` do.
``names`` and ``schemas`` import no rclpy; ``qos`` and ``conversions`` do.
"""
