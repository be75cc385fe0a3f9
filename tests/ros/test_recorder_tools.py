"""The recorder and the live tools against real rclpy publishers (no physics core).

The recorder and the tools run as subprocesses on this test process's ROS domain;
the test's own node publishes real messages.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from msgs_util import conversions as conv
from msgs_util import names, qos, tf

from .conftest import rel, ros_env


def _wait_matched(peer, pubs, seconds=20.0) -> None:
    assert peer.spin(seconds, lambda: all(p.get_subscription_count() > 0 for p in pubs)), \
        "the recorder did not subscribe"


def _publishers(peer):
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String, UInt8MultiArray

    n = peer.node
    return {
        "odom": n.create_publisher(Odometry, names.HUB_ODOM, qos.STATE),
        "clock": n.create_publisher(Clock, names.CLOCK, qos.CLOCK),
        "status": n.create_publisher(UInt8MultiArray, names.FAULT_STATUS, qos.FAULT_STATUS),
        "extra": n.create_publisher(String, "/esail/extra", qos.STATE),
        "other": n.create_publisher(String, "/not_recorded", qos.STATE),
    }


def _odom(k: int):
    import numpy as np

    return conv.odometry(0.05 * k, np.array([1.5e11, float(k), 0.0]),
                         np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.array([0, 0, 0.01 * k]))


def _publish_run(peer, pubs, count: int) -> None:
    from std_msgs.msg import String

    for k in range(count):
        pubs["odom"].publish(_odom(k))
        pubs["clock"].publish(conv.clock_msg(0.05 * k))
        pubs["extra"].publish(String(data=f"x{k}"))
        pubs["other"].publish(String(data="no"))
        peer.spin(0.01)


@pytest.mark.timeout(90)
def test_recorder_sigterm_leaves_a_valid_file(tmp_path, procs, peer):
    pubs = _publishers(peer)
    pubs["status"].publish(conv.fault_status([False, True, False, False]))  # before it starts
    bag = tmp_path / "rec.mcap"
    procs.start("recorder", "esail_ros.nodes.recorder", "--ros-args", "-p", f"output:={bag}",
                "-p", "rescan_period_s:=0.2")
    _wait_matched(peer, [pubs["odom"], pubs["clock"], pubs["status"], pubs["extra"]])
    peer.spin(0.5)
    _publish_run(peer, pubs, 40)
    peer.spin(1.0)
    assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")

    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and reader.get_header().profile == "ros2"
        topics = {rel(c.topic): c for c in summary.channels.values()}
        # /diagnostics: the recorder's own status (recorder/recording)
        # /tf: made from the odometry (no tf2_msgs here, and no live /tf publisher)
        assert set(topics) == {names.HUB_ODOM, names.CLOCK, names.FAULT_STATUS, "extra",
                               names.DIAGNOSTICS, tf.TF_TOPIC}
        schemas_by_id = summary.schemas
        assert schemas_by_id[topics[names.HUB_ODOM].schema_id].name == "nav_msgs/msg/Odometry"
        assert all(s.encoding == "ros2msg" for s in schemas_by_id.values())
        assert all("offered_qos_profiles" in c.metadata for c in topics.values())
        got: dict[str, list] = {}
        for _, ch, msg, dec in reader.iter_decoded_messages():
            got.setdefault(rel(ch.topic), []).append((msg.log_time, msg.publish_time, dec))
    assert len(got[names.HUB_ODOM]) == 40 and len(got[names.CLOCK]) == 40
    assert len(got["extra"]) >= 30  # found by the graph scan, a little later
    assert [list(d.data) for _, _, d in got[names.FAULT_STATUS]] == [[0, 1, 0, 0]]  # latched
    odom = got[names.HUB_ODOM]
    assert [p for _, p, _ in odom] == [50_000_000 * k for k in range(40)]  # header stamps
    assert [d.pose.pose.position.y for _, _, d in odom] == [float(k) for k in range(40)]
    # log time: the simulation time of receipt, the latest /clock (sent right after)
    logs = [t for t, _, _ in odom]
    assert logs == sorted(logs) and 0 <= logs[0] and logs[-1] <= 50_000_000 * 39
    assert [(t, p) for t, p, _ in got[names.CLOCK]] == [(50_000_000 * k,) * 2 for k in range(40)]
    # one /tf per odometry, logged with it, stamped with it, its position the hub's
    assert [(t, p) for t, p, _ in got[tf.TF_TOPIC]] == [(t, p) for t, p, _ in odom]
    assert [d.transforms[0].transform.translation.y for _, _, d in got[tf.TF_TOPIC]] == [
        float(k) for k in range(40)]


@pytest.mark.timeout(90)
def test_recorder_sigkill_leaves_a_readable_prefix(tmp_path, procs, peer):
    pubs = _publishers(peer)
    bag = tmp_path / "killed.mcap"
    procs.start("recorder", "esail_ros.nodes.recorder", "--ros-args", "-p", f"output:={bag}",
                "-p", "flush_period_s:=0.2")
    _wait_matched(peer, [pubs["odom"], pubs["clock"]])
    _publish_run(peer, pubs, 30)
    peer.spin(1.5)  # at least one flush after the last message
    procs.stop("recorder", signal.SIGKILL)
    with bag.open("rb") as f:
        data = f.read()
    assert data[-8:] != b"\x89MCAP0\r\n"  # no footer: not finished
    import io

    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas_by_id, channels, odom = {}, {}, []
    factory = DecoderFactory()
    with pytest.raises(EndOfFile):  # the sequential read stops where the file was cut
        for rec in StreamReader(io.BytesIO(data)).records:
            if isinstance(rec, Schema):
                schemas_by_id[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message) and rel(channels[rec.channel_id].topic) == names.HUB_ODOM:
                ch = channels[rec.channel_id]
                decode = factory.decoder_for(ch.message_encoding, schemas_by_id[ch.schema_id])
                odom.append(decode(rec.data))
    assert [d.pose.pose.position.y for d in odom] == [float(k) for k in range(30)]


@pytest.mark.timeout(90)
def test_recorder_adapts_to_best_effort_publisher_and_keeps_one_time_base(tmp_path, procs,
                                                                           peer):
    """A best-effort third-party publisher of /esail/cmd/torque is recorded (the
    recorder re-subscribes best effort), its channel says what it offers, and a
    stamped (torque) and an unstamped (jam) topic share the /clock time base."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import UInt8

    def stamp(ns: int) -> Time:
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    n = peer.node
    t0_ns = 1_000 * 1_000_000_000  # sim time far from the wall clock (ns since 1970)
    clock = n.create_publisher(Clock, names.CLOCK, qos.CLOCK)
    jam = n.create_publisher(UInt8, names.FAULT_JAM, qos.FAULT_JAM)
    bag = tmp_path / "be.mcap"
    procs.start("recorder", "esail_ros.nodes.recorder", "--ros-args", "-p", f"output:={bag}",
                "-p", "rescan_period_s:=0.2")
    _wait_matched(peer, [clock, jam])
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    torque = n.create_publisher(WrenchStamped, names.CMD_TORQUE, best_effort)
    # the recorder's reliable subscription cannot match it: it must subscribe again
    _wait_matched(peer, [torque])
    peer.spin(0.5)
    count = 20
    for k in range(count):
        t_ns = t0_ns + 50_000_000 * k
        clock.publish(Clock(clock=stamp(t_ns)))
        peer.spin(0.05)  # /clock reaches the recorder first
        cmd = WrenchStamped()
        cmd.header.stamp = stamp(t_ns - 1_000_000)  # stamped 1 ms before this /clock
        cmd.wrench.torque.z = float(k)
        torque.publish(cmd)
        jam.publish(UInt8(data=k % 4 + 1))
        peer.spin(0.05)
    peer.spin(1.0)
    assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")
    assert "subscribing again" in procs.log("recorder")

    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        channels = {rel(c.topic): c for c in summary.channels.values()}
        got: dict[str, list] = {}
        for _, ch, msg, dec in reader.iter_decoded_messages():
            got.setdefault(rel(ch.topic), []).append((msg.log_time, msg.publish_time, dec))
        records = list(reader.iter_metadata())
    sent = [t0_ns + 50_000_000 * k for k in range(count)]
    # every best-effort torque message, in order
    assert [d.wrench.torque.z for _, _, d in got[names.CMD_TORQUE]] == [float(k)
                                                                       for k in range(count)]
    offered = yaml.safe_load(channels[names.CMD_TORQUE].metadata["offered_qos_profiles"])
    assert [p["reliability"] for p in offered] == ["best_effort"]
    assert channels[names.CMD_TORQUE].metadata["topic_type_hash"].startswith("RIHS01_")
    jam_offered = yaml.safe_load(channels[names.FAULT_JAM].metadata["offered_qos_profiles"])
    assert [p["reliability"] for p in jam_offered] == ["reliable"]
    # one time base, simulation time: log = latest /clock; publish = stamp, else log
    assert [(t, p) for t, p, _ in got[names.CLOCK]] == [(t, t) for t in sent]
    assert [(t, p) for t, p, _ in got[names.CMD_TORQUE]] == [(t, t - 1_000_000) for t in sent]
    assert [(t, p) for t, p, _ in got[names.FAULT_JAM]] == [(t, t) for t in sent]
    # the rosbag2 record says version 9 (string policies) and lists the topics
    bag_meta = [yaml.safe_load(r.metadata["serialized_metadata"])
                for r in records if r.name == "rosbag2"]
    assert len(bag_meta) == 2 and bag_meta[-1]["version"] == 9
    final = {rel(t["topic_metadata"]["name"]): t
             for t in bag_meta[-1]["topics_with_message_count"]}
    assert final[names.CMD_TORQUE]["message_count"] == count
    assert final[names.CMD_TORQUE]["topic_metadata"]["offered_qos_profiles"] == offered
    assert bag_meta[-1]["starting_time"]["nanoseconds_since_epoch"] == min(
        t for v in got.values() for t, _, _ in v)
    esail = next(r.metadata for r in records if r.name == "esail_ros")
    assert esail["time_base"] == "simulation"
    assert abs(int(esail["wall_last_message_ns"]) - time.time_ns()) < 120e9


def _tool(*args: str, timeout: float = 30.0) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], env=ros_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _run_while_spinning(peer, proc: subprocess.Popen, seconds: float, tick=None) -> str:
    deadline = time.monotonic() + seconds
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if tick is not None:
                tick()
            peer.spin(0.02)
    finally:
        if proc.poll() is None:
            proc.kill()
    out, _ = proc.communicate(timeout=10)
    return out


@pytest.mark.timeout(120)
def test_topic_list_echo_hz(peer):
    pubs = _publishers(peer)
    pubs["status"].publish(conv.fault_status([True, False, False, False]))
    state = {"k": 0}

    def on_timer() -> None:  # odometry at 50 Hz wall
        pubs["odom"].publish(_odom(state["k"]))
        state["k"] += 1

    peer.node.create_timer(0.02, on_timer)
    tick = None

    out = _run_while_spinning(peer, _tool("esail_ros.ros_tools.topic", "list", "-t"), 30, tick)
    assert f"{names.HUB_ODOM} [nav_msgs/msg/Odometry]" in out, out
    assert f"{names.FAULT_STATUS} [std_msgs/msg/UInt8MultiArray]" in out, out

    out = _run_while_spinning(
        peer, _tool("esail_ros.ros_tools.topic", "echo", names.FAULT_STATUS, "--once"), 30, tick)
    assert "data:" in out and "[1, 0, 0, 0]" in out, out  # latched message seen late

    out = _run_while_spinning(
        peer, _tool("esail_ros.ros_tools.topic", "echo", names.HUB_ODOM, "--once"), 30, tick)
    assert "child_frame_id: esail_body" in out and "frame_id: heliocentric" in out, out

    proc = _tool("esail_ros.ros_tools.topic", "hz", names.HUB_ODOM, "--duration", "3")
    out = _run_while_spinning(peer, proc, 30, tick)
    rates = [float(line.split()[-1]) for line in out.splitlines()
             if line.startswith("average rate:")]
    assert proc.returncode == 0 and rates, out
    assert 25.0 < rates[-1] < 75.0, out

    proc = _tool("esail_ros.ros_tools.topic", "echo", "/esail/nothing", "--once", "--wait", "1")
    out = _run_while_spinning(peer, proc, 30)
    assert proc.returncode == 1 and "no publisher" in out


@pytest.mark.timeout(60)
def test_jam_tool_without_simulator_fails_fast(peer):
    proc = _tool("esail_ros.ros_tools.jam", "2", "--wait", "1")
    out = _run_while_spinning(peer, proc, 30)
    assert proc.returncode == 1 and "nothing subscribes" in out, out
    proc = _tool("esail_ros.ros_tools.jam", "300")
    out = _run_while_spinning(peer, proc, 30)
    assert proc.returncode == 2 and "UInt8" in out, out


@pytest.mark.timeout(120)
def test_resubscribing_loses_and_repeats_nothing_of_a_running_stream(tmp_path, procs, peer):
    """A reliable torque stream runs while a best-effort publisher joins, then leaves: the
    recorder switches its subscription to best effort and back, keeping the old one until
    the new one is matched, and the recording has every message of the stream exactly
    once, in order."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    n = peer.node
    reliable = n.create_publisher(WrenchStamped, names.CMD_TORQUE, qos.COMMAND)
    bag = tmp_path / "switch.mcap"
    procs.start("recorder", "esail_ros.nodes.recorder", "--ros-args", "-p", f"output:={bag}",
                "-p", "rescan_period_s:=0.2")
    _wait_matched(peer, [reliable])
    switched = "cannot match appeared: subscribing again best_effort"
    joined_at, after_switch = 60, 100
    late, k, k_switched = None, 0, None
    # the stream runs on (100 Hz) until the recorder has switched and 100 messages more,
    # so that the switch happens while it runs, however late the recorder sees the joiner
    deadline = time.monotonic() + 60.0
    while k_switched is None or k < k_switched + after_switch:
        assert time.monotonic() < deadline, procs.log("recorder")
        if k == joined_at:  # a third party joins best effort: the recorder must switch
            late = n.create_publisher(WrenchStamped, names.CMD_TORQUE,
                                      QoSProfile(depth=10,
                                                 reliability=ReliabilityPolicy.BEST_EFFORT))
        if late is not None and k_switched is None and switched in procs.log("recorder"):
            k_switched = k
        cmd = WrenchStamped()
        cmd.header.stamp.sec = k
        cmd.wrench.torque.z = float(k)
        reliable.publish(cmd)
        peer.spin(0.01)
        k += 1
    count = k
    peer.spin(1.0)
    # the best-effort publisher leaves: the recorder goes back to reliable, losing nothing
    n.destroy_publisher(late)
    assert peer.spin(20, lambda: "reliable again" in procs.log("recorder")), \
        procs.log("recorder")
    for k in range(count, count + 100):
        cmd = WrenchStamped()
        cmd.header.stamp.sec = k
        cmd.wrench.torque.z = float(k)
        reliable.publish(cmd)
        peer.spin(0.01)
    peer.spin(1.5)
    assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")
    assert switched in procs.log("recorder")
    assert "reliable again: subscribing again reliable" in procs.log("recorder")
    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        got = [dec.wrench.torque.z for _, ch, _, dec in reader.iter_decoded_messages()
               if rel(ch.topic) == names.CMD_TORQUE]
    assert got == [float(k) for k in range(count + 100)]
