"""ROS-side helpers of esail_ros: numpy <-> message conversion, wire format, schemas, QoS,
names.

Nothing in ``esail_ros.model`` or ``esail_ros.integrator`` imports this package;
the nodes in ``esail_ros.nodes`` and the tools in ``esail_ros.ros_tools`` do, and the
offline analysis (``esail_ros.analysis``) uses its rclpy-free modules. ``names``,
``schemas``, ``wire`` (CDR stamps, PointCloud2 layouts, diagnostics key/values),
``bag_metadata``, ``mcap_writer`` and ``tf`` import no rclpy; ``qos`` and
``conversions`` do.
"""
