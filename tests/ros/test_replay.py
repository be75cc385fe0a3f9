"""``esail replay``: a recording published again and recorded again is the same recording
(count and bytes of the messages by topic and stamp); pause; bad input."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from msgs_util import names, schemas

from .conftest import needs_core, rel, ros_env, short_params


def _by_topic_and_stamp(bag: Path) -> dict[str, Counter]:
    """topic -> Counter of (stamp, payload bytes).

    The stamp is the header stamp (or /clock's time), which the recorder writes as the
    publish time; an unstamped type (MarkerArray, UInt8MultiArray) has none (None): its
    publish time is the receipt time, which depends on the order two topics arrive in.
    """
    out: dict[str, Counter] = {}
    with bag.open("rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages():
            if rel(ch.topic) == names.DIAGNOSTICS and names.DIAG_RECORDER.encode() in msg.data:
                continue  # a recorder's own status: each recording has its recorder's
            stamped = schemas.header_stamp_offset(schema.name) is not None
            key = (msg.publish_time if stamped else None, msg.data)
            out.setdefault(rel(ch.topic), Counter())[key] += 1
    return out


def _replay(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "esail_ros.cli", "replay", *args],
                          env=ros_env(), capture_output=True, text=True, timeout=120)


@pytest.mark.timeout(900)
@needs_core
def test_replay_recorded_again_gives_the_same_messages(tmp_path, procs):
    params = short_params(tmp_path, shared={"dt_s": 0.002, "end_time_s": 0.5})
    original = tmp_path / "original.mcap"
    procs.node("recorder", "recorder", params, f"output:={original}")
    procs.node("controller", "controller", params)
    sim = procs.node("simulator", "simulator", params, "wait_for_subscribers:=true")
    assert sim.wait(timeout=800) == 0, procs.log("simulator")
    procs.stop("controller")
    assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")

    again = tmp_path / "again.mcap"
    procs.node("recorder2", "recorder", params, f"output:={again}")
    replay = procs.start("replay", "esail_ros.cli", "replay", str(original), "--rate", "2",
                         "--wait-for-subscribers", "60")
    assert replay.wait(timeout=120) == 0, procs.log("replay")
    assert procs.stop("recorder2", signal.SIGTERM) == 0, procs.log("recorder2")

    first, second = _by_topic_and_stamp(original), _by_topic_and_stamp(again)
    assert set(first) == set(second)
    assert names.CLOCK in first and names.TETHER_POINTS in first
    for topic in first:
        assert sum(second[topic].values()) == sum(first[topic].values()), topic
        assert second[topic] == first[topic], topic


@pytest.mark.timeout(120)
def test_replay_pauses_and_refuses_bad_input(tmp_path, peer):
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool

    from msgs_util.mcap_writer import Ros2McapWriter

    # a recording without /clock: the replay makes its own
    bag = tmp_path / "tiny.mcap"
    from rclpy.serialization import serialize_message
    from std_msgs.msg import UInt8

    with Ros2McapWriter(bag) as w:
        w.add_channel(names.FAULT_JAM, "std_msgs/msg/UInt8")
        for k in range(50):
            w.write(names.FAULT_JAM, serialize_message(UInt8(data=k % 4 + 1)),
                    k * 20_000_000, k * 20_000_000)
    clocks: list[int] = []
    peer.node.create_subscription(
        Clock, names.CLOCK, lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 10)
    pause = peer.node.create_client(SetBool, "/esail_replay/pause")
    proc = subprocess.Popen([sys.executable, "-m", "esail_ros.cli", "replay", str(bag),
                             "--start-paused"], env=ros_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert peer.spin(60, pause.service_is_ready), "no ~/pause service"
        peer.spin(1.0)
        assert clocks == [], "it played while paused"
        future = pause.call_async(SetBool.Request(data=False))
        assert peer.spin(30, future.done) and future.result().success
        assert peer.spin(30, lambda: proc.poll() is not None), "did not finish"
        assert proc.returncode == 0
        # its own /clock at the log times: messages 0.02 s apart, clock period 0.01 s
        assert clocks == [k * 20_000_000 for k in range(50)]
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=10)

    missing = _replay(str(tmp_path / "nope.mcap"))
    assert missing.returncode == 2 and "not a readable MCAP recording" in missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1
    bad_rate = _replay(str(bag), "--rate", "0")
    assert bad_rate.returncode == 2 and "--rate 0" in bad_rate.stderr
