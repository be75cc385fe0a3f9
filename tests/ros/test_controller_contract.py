"""Writing a controller (docs/ros-integration.md): the example controller run by
`esail launch --controller CMD` equals the batch sampled run, and a controller that
breaks the contract (QoS, topic name, stamp) is named on /diagnostics within one
command timeout."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from msgs_util import conversions as conv
from msgs_util import names, qos

from .conftest import ROOT, needs_core, rel, ros_env, short_params

pytestmark = needs_core

EXAMPLE = ROOT / "examples" / "minimal_controller.py"


def _close(a, b, rtol=1e-9) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    err = float(np.max(np.abs(a - b))) / max(float(np.max(np.abs(b))), 1e-300)
    assert err <= rtol, f"normalised error {err:.3g} > {rtol}"


@pytest.mark.timeout(200)
def test_example_controller_in_lockstep_equals_the_sampled_batch_run(tmp_path):
    from esail_ros.model.parameters import load_parameter_file
    from esail_ros.simulation import Simulation

    duration_s = 0.2
    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": duration_s})
    bag = tmp_path / "own_controller.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "esail_ros.ros_tools.launch", str(params_file), "--out", str(bag),
         "--quiet", "--controller", f"{sys.executable} {EXAMPLE}"],
        env=ros_env(), text=True, capture_output=True, timeout=180, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "end_time" in proc.stdout

    rec: dict[str, list] = {}
    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, dec in reader.iter_decoded_messages():
            rec.setdefault(rel(ch.topic), []).append(dec)
    # the reference: the batch path, the sampled law in-process
    sim = Simulation(load_parameter_file(params_file), control="sampled")
    ref = {conv.ns_from_s(sim.t_s): sim.snapshot()}
    while not sim.finished:
        sim.advance()
        ref[conv.ns_from_s(sim.t_s)] = sim.snapshot()
    odom = {conv.stamp_ns(d.header.stamp): d for d in rec[names.HUB_ODOM]}
    assert set(odom) == set(ref) and len(ref) == round(duration_s / 0.01) + 1
    torque = {conv.stamp_ns(d.header.stamp) for d in rec[names.CMD_TORQUE]}
    assert torque >= set(ref) - {max(ref)}  # an answer to every state but the last
    w = [[d.twist.twist.angular.x, d.twist.twist.angular.y, d.twist.twist.angular.z]
         for d in (odom[k] for k in sorted(odom))]
    _close(w, [ref[k].hub_omega_radps for k in sorted(odom)])
    _close(w[-1][2], ref[max(ref)].hub_omega_radps[2], rtol=1e-12)
    reels = rec[names.TETHER_REELS]
    _close([d.position for d in reels],
           [ref[conv.stamp_ns(d.header.stamp)].deployed_length_m for d in reels])
    _close([d.effort for d in reels],
           [ref[conv.stamp_ns(d.header.stamp)].tension_hub_n for d in reels])


def test_a_controller_option_that_is_no_command_is_refused(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "esail_ros.ros_tools.launch", "E",
                           "--controller", "'unclosed"], env=ros_env(), text=True,
                          capture_output=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2 and "--controller" in proc.stderr, proc.stderr


@pytest.mark.timeout(200)
def test_contract_breaches_are_named_on_diagnostics_within_one_timeout(tmp_path, procs, peer):
    """One simulator waiting for commands; the test's node plays three bad controllers
    in turn. Each is named on simulator/commands within command_timeout_s of its
    appearance: a QoS the simulator cannot receive, a topic name it does not listen
    to, commands stamped for another state."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    timeout_s = 2.0
    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 500.0})
    statuses: list[tuple[float, dict]] = []
    odom: list = []
    n = peer.node
    n.create_subscription(
        DiagnosticArray, names.DIAGNOSTICS,
        lambda m: statuses.append((time.monotonic(), conv.diagnostic_values(m)
                                   .get(names.DIAG_COMMANDS, {}))), qos.STATE)
    procs.node("simulator", "simulator", params_file, f"command_timeout_s:={timeout_s}")
    assert peer.spin(120, lambda: any(s for _, s in statuses)), procs.log("simulator")

    def named_within(t0: float, *words: str) -> str:
        def found() -> str:
            for t, st in statuses:
                if t >= t0 and all(w in st.get("message", "") for w in words):
                    return st["message"]
            return ""
        peer.spin(timeout_s + 1.5, lambda: bool(found()))
        msg = found()
        assert msg, (words, [s.get("message") for _, s in statuses[-5:]])
        first = min(t for t, st in statuses if t >= t0 and st.get("message") == msg)
        assert first - t0 <= timeout_s + 0.5, f"named {first - t0:.2f} s after it appeared"
        return msg

    # 1. QoS: best-effort command publishers; the simulator subscribes reliable
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    sub = n.create_subscription(Odometry, names.HUB_ODOM, odom.append, qos.STATE)
    pubs = [n.create_publisher(WrenchStamped, names.CMD_TORQUE, best_effort),
            n.create_publisher(JointState, names.CMD_THRUST, best_effort)]
    msg = named_within(time.monotonic(), "QoS mismatch", "esail_test_peer",
                       names.resolve(names.CMD_TORQUE))
    assert "best_effort" in msg and "reliable" in msg
    for p in pubs:
        n.destroy_publisher(p)

    # 2. a name the simulator does not listen to
    pubs = [n.create_publisher(WrenchStamped, "cmd/torques", qos.COMMAND),
            n.create_publisher(JointState, names.CMD_THRUST, qos.COMMAND)]
    named_within(time.monotonic(), "name mismatch", "/esail/cmd/torques",
                 names.resolve(names.CMD_TORQUE))
    n.destroy_publisher(pubs[0])
    torque_pub = n.create_publisher(WrenchStamped, names.CMD_TORQUE, qos.COMMAND)

    # 3. the right topics, stamped 1 s after the state they answer
    tethers = [names.tether_joint_name(j) for j in range(4)]

    def answer_late(msg) -> None:
        stamp = conv.time_msg(conv.stamp_s(msg.header.stamp) + 1.0)
        t = conv.torque_command(0.0, np.zeros(3))
        t.header.stamp = stamp
        f = conv.thrust_command(0.0, np.full(4, 0.005))
        f.header.stamp, f.name = stamp, tethers
        pubs[1].publish(f)
        torque_pub.publish(t)

    n.destroy_subscription(sub)
    n.create_subscription(Odometry, names.HUB_ODOM, answer_late, qos.STATE)
    named_within(time.monotonic(), "stamp_future")
    assert procs.procs["simulator"].poll() is None
