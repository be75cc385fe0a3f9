"""`esail-controller`: the controller node `esail_controller`.

For every /esail/hub/odom it receives it computes the sampled PD torque and the thrust
per tether with the same pure functions as the batch run (`esail_ros.control.laws`) and
publishes them stamped with the state's stamp, which is what the simulator waits for in
lockstep. With ``thrust_law:
feedback`` it answers a tick once it has the odometry, /esail/tethers/libration and
/esail/tethers/reels of that stamp (the simulator then sends all three every tick). A
tether reported jammed on /esail/fault/status gets zero thrust. It reads no clock (every
command carries the stamp of the state it answers), so it keeps rclpy's default
``use_sim_time: false`` unless told otherwise (a file's ``/**``): under use_sim_time rclpy
subscribes it to /clock, a message and a Python callback at every tick for nothing
(60-140 us of CPU a tick, measured with bench/bench_rclpy_floor.py --controller-clock).

The odometry is taken serialized and read with `msgs_util.wire.odometry_from_cdr` (the
feedback law's libration and reels with `wire.joint_state_from_cdr`), and
the commands are published serialized (`wire.wrench_stamped_cdr`, `wire.joint_state_cdr`):
the same float64 values as typed messages, without rclpy building the odometry's two
36-element covariances or converting messages in Python at every tick (hundreds of us
on a busy machine, all on the lockstep's round trip).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np

from msgs_util import conversions as conv
from msgs_util import names, qos, wire

from . import (
    bare_name_overrides,
    declare_model_parameters,
    declare_node_parameters,
    log_bare_name_notes,
    ros_parameters,
    run_node,
)

NODE_PARAMETERS: dict[str, object] = {
    "executor": "events",
}

#: The model fields the controller uses (the sampled PD law and the thrust): declared as
#: its read-only parameters, the same way as the simulator declares them all.
MODEL_FIELDS: tuple[str, ...] = (
    "case", "hub_mass_kg", "hub_radius_m", "hub_height_m", "tether_count",
    "initial_euler_rad", "desired_omega_deg_s", "sun_gravity", "sun_mu_m3_s2",
    "control_period_s", "sampled_natural_frequency_rad_s", "sampled_damping_ratio",
    "thrust_n", "thrust_law", "tether_density_kg_m3", "tether_diameter_m",
    "remote_unit_mass_kg", "max_feedback_thrust_n", "feedback_natural_frequency_rad_s",
    "feedback_damping_ratio",
)

#: Ticks whose inputs are kept while incomplete (a feedback tick needs three messages).
PENDING_TICKS = 8


def make_node(argv: Sequence[str]):
    """Build the controller node (rclpy must be initialised). Raises ParameterError."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import UInt8MultiArray

    from esail_ros.control.laws import (
        SampledPD,
        TetherReadings,
        feedback_thrust_law,
        sampled_commands,
    )

    class ControllerNode(Node):
        def __init__(self) -> None:
            bare, notes = bare_name_overrides(argv, names.CONTROLLER_NODE,
                                              names.DEFAULT_NAMESPACE)
            super().__init__(names.CONTROLLER_NODE, namespace=names.DEFAULT_NAMESPACE,
                             parameter_overrides=ros_parameters(bare))
            log_bare_name_notes(self, notes)
            declare_node_parameters(self, NODE_PARAMETERS)
            self.params = declare_model_parameters(self, argv, MODEL_FIELDS)
            self.law = SampledPD(self.params)
            self.law.torque_body_nm(0.0, np.zeros(3), np.zeros(3), np.ones(3))  # JIT warm-up
            self.m = int(self.params.tether_count)
            self.jammed = np.zeros(self.m, dtype=bool)
            z = np.zeros(self.m)
            feedback_thrust_law(self.params).thrust_n(z, z, z, z, 0.0, self.jammed)  # warm-up
            self.pub_torque = self.create_publisher(WrenchStamped, names.CMD_TORQUE, qos.COMMAND)
            self.pub_thrust = self.create_publisher(JointState, names.CMD_THRUST, qos.COMMAND)
            self.feedback = self.params.thrust_law == "feedback"
            #: per stamp (ns), the messages of a tick received so far (feedback law)
            self.pending: dict[int, dict[str, object]] = {}
            self._joints = [names.tether_joint_name(j) for j in range(self.m)]
            self._in_plane = [names.libration_joint_names(j)[0] for j in range(self.m)]
            self.create_subscription(Odometry, names.HUB_ODOM, self._on_odom, qos.STATE,
                                     raw=True)
            if self.feedback:  # taken serialized too (in-process when composed)
                self.create_subscription(JointState, names.TETHER_LIBRATION,
                                         lambda data: self._offer("libration", data),
                                         qos.STATE, raw=True)
                self.create_subscription(JointState, names.TETHER_REELS,
                                         lambda data: self._offer("reels", data),
                                         qos.STATE, raw=True)
            self.create_subscription(UInt8MultiArray, names.FAULT_STATUS, self._on_status,
                                     qos.FAULT_STATUS)
            self.answered = 0
            self.joint_names = [names.tether_joint_name(j) for j in range(self.m)]
            self.get_logger().info(f"sampled PD for {self.m} tethers, period "
                                   f"{self.params.control_period_s} s, "
                                   f"{self.params.thrust_law} thrust")

        def _on_status(self, msg) -> None:
            jammed = conv.jammed_from_status(msg, self.m)
            for j in np.flatnonzero(jammed & ~self.jammed):
                self.get_logger().info(f"tether {j + 1} jammed: its thrust is off")
            self.jammed = jammed

        def _on_odom(self, data: bytes) -> None:
            odom = wire.odometry_from_cdr(data)
            if odom is None:  # not plain CDR (another encoding): rclpy reads it
                hub = conv.hub_state_from_odometry(deserialize_message(data, Odometry))
                odom = wire.OdometryFields(hub["t_ns"], *(tuple(hub[k].tolist()) for k in (
                    "position_m", "quaternion_xyzw", "velocity_body_mps", "omega_body_radps")))
            if self.feedback:
                self._offer("odom", odom)
            else:
                self._answer(odom, None)

        def _offer(self, kind: str, msg) -> None:
            """A message of the tick it is stamped with (the odometry's fields, or a
            serialized JointState): answer once all three are in."""
            if kind == "odom":
                t_ns = msg.stamp_ns
            else:
                t_ns, msg = _joint_state(msg)
            got = self.pending.setdefault(t_ns, {})
            got[kind] = msg
            if len(got) < 3:
                while len(self.pending) > PENDING_TICKS:  # ticks that never completed
                    self.pending.pop(next(iter(self.pending)))
                return
            del self.pending[t_ns]
            lib, reels = got["libration"], got["reels"]
            try:
                tethers = TetherReadings(
                    conv.joint_values(lib, "position", self._in_plane),
                    conv.joint_values(lib, "velocity", self._in_plane),
                    conv.joint_values(reels, "position", self._joints),
                    conv.joint_values(reels, "velocity", self._joints))
            except ValueError as exc:
                self.get_logger().error(f"tick at {t_ns} ns not answered: {exc}")
                return
            self._answer(got["odom"], tethers)

        def _answer(self, odom, tethers) -> None:
            # the arrays and t_s of conv.hub_state_from_odometry, so the law's input is
            # what the batch run and the simulator's prediction use, bit for bit
            torque, thrust = sampled_commands(
                self.law, self.params, odom.stamp_ns / wire.NS_PER_S,
                np.array(odom.quaternion_xyzw), np.array(odom.omega_radps),
                np.array(odom.position_m), self.jammed, tethers)
            # both stamped with the state's stamp, the torque in esail_body, force zero
            self.pub_thrust.publish(wire.joint_state_cdr(odom.stamp_ns, "", self.joint_names,
                                                         effort=thrust.tolist()))
            self.pub_torque.publish(wire.wrench_stamped_cdr(
                odom.stamp_ns, names.FRAME_BODY, (0.0, 0.0, 0.0), torque.tolist()))
            self.answered += 1

    def _joint_state(data: bytes):
        """(stamp ns, the message) of a serialized JointState: its fields as
        `msgs_util.wire` reads them (names, position, velocity: what
        `conversions.joint_values` takes), rclpy's deserialization if not plain CDR."""
        fields = wire.joint_state_from_cdr(data)
        if fields is None:
            msg = deserialize_message(data, JointState)
            return conv.stamp_ns(msg.header.stamp), msg
        stamp_ns, _frame, joint_names, position, velocity, effort = fields
        return stamp_ns, SimpleNamespace(name=joint_names, position=position,
                                         velocity=velocity, effort=effort)

    return ControllerNode()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `esail-controller` (exit 2 on a bad parameter)."""
    from esail_ros.model.parameters import ParameterError

    return run_node("esail-controller", argv, make_node, (ParameterError,))

if __name__ == "__main__":
    sys.exit(main())
