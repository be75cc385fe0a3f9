"""Two services in two namespaces on one domain: each simulator and controller talk only
to each other (relative names), the tools reach the one named, /diagnostics tells them
apart by hardware_id."""

from __future__ import annotations

import subprocess
import sys

import pytest

from msgs_util import conversions as conv
from msgs_util import names, qos, wire

from .conftest import needs_core, ros_env, short_params

pytestmark = needs_core


@pytest.mark.timeout(200)
def test_two_namespaced_services_on_one_domain_do_not_cross(tmp_path, procs, peer):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState
    from std_msgs.msg import UInt8MultiArray

    case_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 500.0})
    speeds = {"a": 0.2, "b": 0.4}  # b deploys twice as fast: whose state is whose
    seen: dict[str, dict[str, list]] = {ns: {"odom": [], "torque": [], "reels": [],
                                             "status": []} for ns in speeds}
    hardware_ids: set[str] = set()
    n = peer.node
    for ns in speeds:
        box = seen[ns]
        # the stamps only, taken serialized: this node must keep up with two services
        # stepping at full speed (a reader more than a history depth behind loses states)
        n.create_subscription(Odometry, f"/{ns}/{names.HUB_ODOM}",
                              lambda d, b=box: b["odom"].append(wire.cdr_stamp_ns(d)),
                              qos.STATE, raw=True)
        n.create_subscription(WrenchStamped, f"/{ns}/{names.CMD_TORQUE}",
                              lambda d, b=box: b["torque"].append(wire.cdr_stamp_ns(d)),
                              qos.COMMAND, raw=True)
        n.create_subscription(JointState, f"/{ns}/{names.TETHER_REELS}", box["reels"].append,
                              qos.STATE)
        n.create_subscription(UInt8MultiArray, f"/{ns}/{names.FAULT_STATUS}",
                              lambda m, b=box: b["status"].append(list(m.data)),
                              qos.FAULT_STATUS)
    n.create_subscription(DiagnosticArray, names.DIAGNOSTICS,
                          lambda m: hardware_ids.update(s.hardware_id for s in m.status),
                          qos.STATE)
    for ns, speed in speeds.items():
        common = ("--ros-args", "-r", f"__ns:=/{ns}", "--params-file", str(case_file),
                  "-p", f"deploy_speed_m_s:={speed}")
        procs.start(f"controller_{ns}", "esail_ros.nodes.controller", *common)
        # paced at 2x real time: at full speed two services outran this one reader by
        # more than the states' history depth (1000) on a loaded machine, and it lost
        # states whose answers it then saw (2026-12-17)
        procs.start(f"simulator_{ns}", "esail_ros.nodes.simulator", *common,
                    "-p", "real_time_factor:=2.0")

    def t_s(ns: str) -> float:
        odom = seen[ns]["odom"]
        return odom[-1] * 1e-9 if odom else -1.0

    assert peer.spin(150, lambda: min(t_s("a"), t_s("b")) >= 0.3), (
        procs.log("simulator_a") + procs.log("simulator_b"))
    # each runs its own case: the reel speed of its own parameters
    for ns, speed in speeds.items():
        assert list(seen[ns]["reels"][-1].velocity) == pytest.approx([speed] * 4, rel=1e-9)
    assert {"a", "b"} <= hardware_ids

    # the jam tool reaches the service it names, only it
    # (spinning meanwhile: a reader left unspun for seconds falls more than its history
    # depth behind two services stepping at full speed, and loses their oldest states)
    jam = subprocess.Popen([sys.executable, "-m", "esail_ros.ros_tools.jam", "1",
                            "--namespace", "b"], env=ros_env(), text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        peer.spin(60, lambda: jam.poll() is not None)
    finally:
        if jam.poll() is None:
            jam.kill()
        out = jam.communicate(timeout=10)[0]
    assert jam.returncode == 0, out
    assert peer.spin(10, lambda: seen["b"]["status"] and seen["b"]["status"][-1][0] == 1)
    peer.spin(1.0)
    assert seen["a"]["status"] and all(s == [0, 0, 0, 0] for s in seen["a"]["status"])

    # count: one torque per state of its own service, none from the other (a controller
    # answering both would double a service's commands and stamp some with the other's
    # ticks); states re-sent while waiting may add a few. The services stop first and what
    # is in flight is delivered (all reliable): a torque may reach this node before the
    # state it answers does, so while they run the last answer may have no state yet
    for ns in speeds:
        procs.stop(f"simulator_{ns}")
    peer.spin(1.0)
    for ns in speeds:
        states, answers = seen[ns]["odom"], seen[ns]["torque"]
        assert len(states) >= 60 and set(answers) <= set(states), ns
        assert abs(len(answers) - len(states)) <= 5, (ns, len(answers), len(states))
    # tether 2 (not jammed) has deployed at its own service's speed all along
    lengths = {ns: seen[ns]["reels"][-1].position[1] for ns in speeds}
    t_end = {ns: conv.stamp_s(seen[ns]["reels"][-1].header.stamp) for ns in speeds}
    for ns, speed in speeds.items():
        assert lengths[ns] == pytest.approx(10.0 + speed * t_end[ns], rel=1e-6), ns
