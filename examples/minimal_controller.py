"""A minimal lockstep controller for esail_ros, plain rclpy: the contract of
docs/ros-integration.md ("Writing a controller").

    esail launch E --controller "python examples/minimal_controller.py"

The launcher appends ``--ros-args -r __ns:=/esail --params-file CASE.yaml``. For every
state on ``hub/odom`` it answers, stamped with the *state's* stamp, a torque on
``cmd/torque`` (frame ``esail_body``) and one thrust per tether on ``cmd/thrust``
(names ``tether_1..m``); both reliable. The law here is the sampled PD law of the batch
run (``esail run --control sampled``), so the run equals it; put your own in
``commands``.
"""

from __future__ import annotations

import sys

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8MultiArray

from esail_ros.control.laws import SampledPD, sampled_commands
from esail_ros.model.parameters import load_parameter_file
from esail_ros.nodes import params_files_from_argv

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
#: the fault status is latched: subscribe transient-local to get the current one
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class MinimalController(Node):
    def __init__(self, params_file: str) -> None:
        super().__init__("minimal_controller")
        self.params = load_parameter_file(params_file)  # the '/**' section: the model
        self.law = SampledPD(self.params)
        self.jammed = np.zeros(self.params.tether_count, dtype=bool)
        self.torque_pub = self.create_publisher(WrenchStamped, "cmd/torque", RELIABLE)
        self.thrust_pub = self.create_publisher(JointState, "cmd/thrust", RELIABLE)
        self.create_subscription(Odometry, "hub/odom", self.on_state, RELIABLE)
        self.create_subscription(UInt8MultiArray, "fault/status", self.on_status, LATCHED)

    def on_status(self, msg: UInt8MultiArray) -> None:
        self.jammed = np.array([bool(v) for v in msg.data][:len(self.jammed)], dtype=bool)

    def commands(self, t_s: float, quaternion_xyzw, omega_body_radps, position_m):
        """(torque N m body (3,), thrust N per tether (m,)): the sampled PD law."""
        return sampled_commands(self.law, self.params, t_s, quaternion_xyzw,
                                omega_body_radps, position_m, self.jammed)

    def on_state(self, msg: Odometry) -> None:
        stamp = msg.header.stamp
        q, w = msg.pose.pose.orientation, msg.twist.twist.angular
        p = msg.pose.pose.position
        torque, thrust = self.commands(
            stamp.sec + stamp.nanosec * 1e-9, np.array([q.x, q.y, q.z, q.w]),
            np.array([w.x, w.y, w.z]), np.array([p.x, p.y, p.z]))
        wrench = WrenchStamped()
        wrench.header.stamp = stamp  # the state it answers: what lockstep waits for
        wrench.header.frame_id = "esail_body"
        wrench.wrench.torque.x, wrench.wrench.torque.y, wrench.wrench.torque.z = (
            float(v) for v in torque)
        joints = JointState()
        joints.header.stamp = stamp
        joints.name = [f"tether_{j + 1}" for j in range(len(thrust))]
        joints.effort = [float(v) for v in thrust]
        self.thrust_pub.publish(joints)
        self.torque_pub.publish(wrench)


def main() -> None:
    rclpy.init(args=sys.argv)
    files = params_files_from_argv(sys.argv)
    node = MinimalController(files[-1] if files else "E")
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
