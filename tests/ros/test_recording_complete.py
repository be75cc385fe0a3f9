"""Strangers on the service's domain (issue #8): a node that is not the service, joining
while the service starts, must cost the recording nothing.

Real processes (simulator, controller, recorder) on this test process's private domain;
the stranger is the test's own rclpy node (another DDS participant), created at the racy
moment: once the simulator's node is in the graph, before the controller starts and
before the run starts (the simulator is still loading its kernels, the recorder still
discovering). The MCAP is read back with
mcap_ros2 and every per-tick message of the service (odometry, /clock, both commands) is
counted by stamp.
"""

from __future__ import annotations

import signal
import time
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from msgs_util import conversions as conv
from msgs_util import names

from .conftest import needs_core, rel, short_params

pytestmark = needs_core

#: frame_id the stranger stamps on its commands, so that the test tells them apart.
STRANGER_FRAME = "stranger_frame"


def _make_stranger(peer, kind: str) -> None:
    """The stranger of one kind, on the test's peer node."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    n = peer.node
    if kind == "silent_publisher":
        # as reported: a reliable depth-1000 publisher that never publishes, plus odometry
        n.create_publisher(WrenchStamped, names.CMD_TORQUE, QoSProfile(depth=1000))
        n.create_subscription(Odometry, names.HUB_ODOM, lambda _m: None, QoSProfile(depth=10))
    elif kind == "second_commander":
        pub_t = n.create_publisher(WrenchStamped, names.CMD_TORQUE, QoSProfile(depth=1000))
        pub_f = n.create_publisher(JointState, names.CMD_THRUST, QoSProfile(depth=1000))

        def answer(msg) -> None:  # commands of its own for every state, another frame
            t = conv.torque_command(conv.stamp_s(msg.header.stamp), np.zeros(3),
                                    frame_id=STRANGER_FRAME)
            t.header.stamp = msg.header.stamp
            f = conv.thrust_command(0.0, np.zeros(4))
            f.header.stamp, f.header.frame_id = msg.header.stamp, STRANGER_FRAME
            pub_f.publish(f)
            pub_t.publish(t)

        n.create_subscription(Odometry, names.HUB_ODOM, answer, QoSProfile(depth=1000))
    elif kind == "lagging_subscriber":
        # reliable, keeps up with nothing: 20 ms per message on a 5 ms tick
        n.create_subscription(Odometry, names.HUB_ODOM, lambda _m: time.sleep(0.02),
                              QoSProfile(depth=1000))
        n.create_subscription(WrenchStamped, names.CMD_TORQUE, lambda _m: time.sleep(0.02),
                              QoSProfile(depth=1000))
    else:
        raise ValueError(kind)


def _per_tick_messages(bag) -> dict[str, list[tuple[int, bytes]]]:
    """(stamp ns, payload) of the service's per-tick messages in the recording, by topic."""
    out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in
                                               names.TICK_TOPICS + (names.CMD_TORQUE,
                                                                    names.CMD_THRUST)}
    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, ch, msg, dec in reader.iter_decoded_messages(
                topics=[names.resolve(t) for t in out]):
            if rel(ch.topic) == names.CLOCK:
                out[rel(ch.topic)].append((conv.stamp_ns(dec.clock), msg.data))
            elif dec.header.frame_id != STRANGER_FRAME:
                out[rel(ch.topic)].append((conv.stamp_ns(dec.header.stamp), msg.data))
    return out


@pytest.mark.timeout(240)
@pytest.mark.parametrize("kind", ["silent_publisher", "second_commander",
                                  "lagging_subscriber"])
def test_a_stranger_at_start_up_costs_the_recording_nothing(tmp_path, procs, peer, kind):
    duration_s, tc_s = 1.0, 0.01
    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": duration_s})
    bag = tmp_path / "run.mcap"
    procs.node("recorder", "recorder", params_file, f"output:={bag}")
    sim = procs.node("simulator", "simulator", params_file, "wait_for_subscribers:=true")
    assert peer.spin(120, lambda: names.SIMULATOR_NODE in peer.node.get_node_names()), \
        procs.log("simulator")
    # the racy moment: the stranger is on the domain before the controller (which, in a
    # launch under load, is seconds late), while the recorder still discovers both
    _make_stranger(peer, kind)
    procs.node("controller", "controller", params_file)
    assert peer.spin(180, lambda: sim.poll() is not None), procs.log("simulator")
    assert sim.returncode == 0, procs.log("simulator")
    peer.spin(1.0)  # the last messages reach the recorder
    procs.stop("controller")
    assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")

    ticks = {conv.ns_from_s(k * tc_s) for k in range(round(duration_s / tc_s) + 1)}
    for topic, items in _per_tick_messages(bag).items():
        stamps = Counter(s for s, _ in items)
        missing = sorted(ticks - set(stamps))
        assert not missing, (f"{topic}: {len(missing)} of {len(ticks)} ticks missing, first "
                             f"{[m * 1e-9 for m in missing[:5]]}")
        assert set(stamps) == ticks, f"{topic}: stamps that are no tick"
        # once each: a second copy may only be a re-send (the state sent again while
        # waiting, the controller's answer to it), never a second recording of one message
        copies = {s: Counter(p for t, p in items if t == s) for s, n in stamps.items() if n > 1}
        assert all(len(c) == 1 for c in copies.values()), f"{topic}: two messages, one stamp"
        assert len(items) - len(ticks) <= 3, f"{topic}: {len(items) - len(ticks)} repeats"


@pytest.mark.timeout(240)
@pytest.mark.parametrize("mode", ["separate", "composed"])
def test_the_first_jam_sent_with_the_tool_is_in_the_recording(tmp_path, procs, peer, mode):
    """Composed too: the jams come over DDS from the tool while the per-tick messages go
    in-process (and to DDS for this test's odometry subscriber)."""
    import subprocess
    import sys

    from nav_msgs.msg import Odometry

    from .conftest import ros_env

    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 500.0})
    bag = tmp_path / "run.mcap"
    odom: list = []
    peer.node.create_subscription(Odometry, names.HUB_ODOM, odom.append, 10)
    if mode == "composed":
        procs.start("composed", "esail_ros.nodes.composed", "--ros-args", "--params-file",
                    str(params_file), "-p", f"esail_recorder:output:={bag}",
                    "-p", "esail_simulator:wait_for_subscribers:=true")
        main = "composed"
    else:
        procs.node("recorder", "recorder", params_file, f"output:={bag}")
        procs.node("controller", "controller", params_file)
        procs.node("simulator", "simulator", params_file, "wait_for_subscribers:=true")
        main = "simulator"
    assert peer.spin(150, lambda: odom and odom[-1].header.stamp.nanosec >= 100_000_000), \
        procs.log(main)
    sent = []
    for tether in ("1", "2"):
        tool = subprocess.Popen([sys.executable, "-m", "esail_ros.ros_tools.jam", tether],
                                env=ros_env(), text=True, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT)
        assert peer.spin(60, lambda t=tool: t.poll() is not None)
        out, _ = tool.communicate(timeout=10)
        assert tool.returncode == 0, out
        sent.append(int(tether))
    if mode == "composed":
        assert procs.stop("composed", signal.SIGTERM) == 0, procs.log("composed")
    else:
        procs.stop("simulator")
        procs.stop("controller")
        assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")
    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        jams = [dec.data for _s, _c, _m, dec in
                reader.iter_decoded_messages(topics=[names.resolve(names.FAULT_JAM)])]
    assert jams == sent
