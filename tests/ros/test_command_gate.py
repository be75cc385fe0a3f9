"""Bad commands at the simulator's door (issue #8): real simulator and controller over DDS,
the test's node injecting commands of every refused kind. Each is counted on
/diagnostics, none reaches the physics (the run equals the sampled batch run), and a
stall on future-stamped commands is reported naming them."""

from __future__ import annotations

import numpy as np
import pytest

from msgs_util import conversions as conv
from msgs_util import names, qos

from .conftest import needs_core, short_params

pytestmark = needs_core

TC_S = 0.01


class Door:
    """The test's side: odometry and /diagnostics in, commands out."""

    def __init__(self, peer) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import JointState

        self.peer = peer
        n = peer.node
        self.odom: list = []
        self.closed = False
        self.diag: list[dict] = []
        self.pub_torque = n.create_publisher(WrenchStamped, names.CMD_TORQUE, qos.COMMAND)
        self.pub_thrust = n.create_publisher(JointState, names.CMD_THRUST, qos.COMMAND)
        n.create_subscription(Odometry, names.HUB_ODOM, self.odom.append, qos.STATE)
        n.create_subscription(DiagnosticArray, names.DIAGNOSTICS,
                              lambda m: self.diag.append(conv.diagnostic_values(m)), qos.STATE)

    def close(self) -> None:
        """Withdraw the command publishers from the graph before the test's node goes, so
        that a later test on this domain does not see them."""
        self.closed = True
        for pub in (self.pub_torque, self.pub_thrust):
            self.peer.node.destroy_publisher(pub)
        self.peer.spin(0.5)

    @property
    def t_ns(self) -> int:
        return conv.stamp_ns(self.odom[-1].header.stamp) if self.odom else -1

    def commands_status(self) -> dict:
        found = [d[names.DIAG_COMMANDS] for d in self.diag
                 if names.DIAG_COMMANDS in d and "refused_not_finite" in d[names.DIAG_COMMANDS]]
        return found[-1] if found else {}

    def torque(self, stamp_ns: int, value, frame: str = names.FRAME_BODY) -> None:
        if self.closed:
            return
        msg = conv.torque_command(0.0, np.asarray(value, dtype=float), frame_id=frame)
        msg.header.stamp = conv.time_msg(stamp_ns * 1e-9)
        self.pub_torque.publish(msg)

    def thrust(self, stamp_ns: int, joint_names, value) -> None:
        from sensor_msgs.msg import JointState

        if self.closed:
            return
        msg = JointState()
        msg.header.stamp = conv.time_msg(stamp_ns * 1e-9)
        msg.name = list(joint_names)
        msg.effort = [float(v) for v in value]
        self.pub_thrust.publish(msg)


@pytest.fixture
def door(peer):
    d = Door(peer)
    try:
        yield d
    finally:
        d.close()


def _params(tmp_path):
    return short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 500.0})


@pytest.mark.timeout(180)
def test_each_refused_kind_is_counted_and_never_reaches_the_physics(tmp_path, procs, peer,
                                                                    door):
    from esail_ros.model.parameters import load_parameter_file
    from esail_ros.simulation import Simulation

    params_file = _params(tmp_path)
    procs.node("controller", "controller", params_file)
    procs.node("simulator", "simulator", params_file)
    assert peer.spin(120, lambda: door.t_ns >= conv.ns_from_s(0.1)), procs.log("simulator")
    assert peer.spin(10, lambda: door.pub_torque.get_subscription_count() >= 1
                     and door.pub_thrust.get_subscription_count() >= 1)

    now = door.t_ns  # a stamp the run may still be at: only the gate stops these
    tethers = [names.tether_joint_name(j) for j in range(4)]
    door.torque(now, [np.nan, 0.0, 0.0])
    door.torque(now, [0.0, 0.0, np.inf])
    door.torque(now, [1e12, 0.0, 0.0])
    door.torque(now, [0.0, 0.0, 1.0], frame=names.FRAME_HELIOCENTRIC)
    door.torque(now + conv.ns_from_s(1000.0), [0.0, 0.0, 1.0])
    door.torque(0, [0.0, 0.0, 1.0])
    door.thrust(now, tethers + ["tether_5", "tether_6"], [0.005] * 6)
    door.thrust(now, ["tether_1", "tether_2", "tether_3", "rope"], [0.005] * 4)
    door.thrust(now, tethers, [0.005, np.nan, 0.005, 0.005])
    door.thrust(now, tethers, [0.005, 1e12, 0.005, 0.005])
    door.thrust(now + conv.ns_from_s(1000.0), tethers, [0.005] * 4)
    door.thrust(0, tethers, [0.005] * 4)
    expected = {"not_finite": 3, "torque_limit": 1, "thrust_limit": 1, "frame_id": 1,
                "joint_names": 1, "length": 1, "stamp_future": 2, "stamp_past": 2}

    def counted() -> bool:
        st = door.commands_status()
        return bool(st) and int(st["commands_refused"]) >= sum(expected.values())

    assert peer.spin(30, counted), door.commands_status()
    t_after = door.t_ns
    assert peer.spin(60, lambda: door.t_ns >= t_after + conv.ns_from_s(0.2))
    st = door.commands_status()
    for kind, n in expected.items():
        # a late copy of the controller's answer to a re-sent state is refused as past too
        got = int(st[f"refused_{kind}"])
        assert got == n if kind != "stamp_past" else got >= n, (kind, st)
    log = procs.log("simulator")
    for kind in expected:
        assert log.count(f"refused ({kind})") == 1, (kind, log)  # logged once per kind

    # the run is the batch run with the sampled law: no bad command got in
    ref_sim = Simulation(load_parameter_file(params_file), control="sampled")
    ref = {conv.ns_from_s(ref_sim.t_s): ref_sim.snapshot()}
    while conv.ns_from_s(ref_sim.t_s) < door.t_ns:
        ref_sim.advance()
        ref[conv.ns_from_s(ref_sim.t_s)] = ref_sim.snapshot()
    seen = {conv.stamp_ns(m.header.stamp): m for m in door.odom}
    # the states after the bad commands are among those compared (the first ones may
    # go by before this node's subscription is matched)
    assert len(seen) >= 20 and max(seen) >= t_after + conv.ns_from_s(0.2)
    for stamp, msg in seen.items():
        w = msg.twist.twist.angular
        got = np.array([w.x, w.y, w.z])
        assert np.all(np.isfinite(got))
        want = ref[stamp].hub_omega_radps
        assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want)), stamp


@pytest.mark.timeout(180)
def test_a_stall_on_future_stamps_is_reported_naming_them(tmp_path, procs, peer, door):
    """A 'controller' whose clock runs 1 s ahead: the run cannot advance, and says why."""
    params_file = _params(tmp_path)
    tethers = [names.tether_joint_name(j) for j in range(4)]

    def answer_ahead(msg) -> None:
        ahead = conv.stamp_ns(msg.header.stamp) + conv.ns_from_s(1.0)
        door.torque(ahead, [0.0, 0.0, 0.0])
        door.thrust(ahead, tethers, [0.005] * 4)

    from nav_msgs.msg import Odometry

    peer.node.create_subscription(Odometry, names.HUB_ODOM, answer_ahead, qos.STATE)
    procs.node("simulator", "simulator", params_file, "command_timeout_s:=1.0")

    def stall_reported() -> bool:
        st = door.commands_status()
        # both commands of the tick refused (the first refusal is reported at once, the
        # count of the second with the next status)
        return (bool(st) and st["level"] == "1" and "stamp_future" in st["message"]
                and int(st["refused_stamp_future"]) >= 2)

    assert peer.spin(120, stall_reported), (door.commands_status(), procs.log("simulator"))
    st = door.commands_status()
    assert int(st["refused_stamp_future"]) >= 2 and int(st["commands_accepted"]) == 0
    assert door.t_ns == 0  # stalled at the first state, nothing integrated
    # after command_timeout_s the watchdog's warning names the refusals too
    assert peer.spin(30, lambda: "waiting for a controller (waiting at t = 0 s" in
                     procs.log("simulator")), procs.log("simulator")
    assert door.t_ns == 0
