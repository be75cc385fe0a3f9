"""Composed mode (`esail launch --composed`): the three nodes in one process record and
compute what three processes do."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from msgs_util import conversions as conv
from msgs_util import names

from .conftest import needs_core, rel, ros_env, short_params

pytestmark = needs_core


#: The topics of every control tick, and whether the last tick (the stop) has them.
TICK_TOPICS = {names.HUB_ODOM: True, names.CLOCK: True, names.CMD_TORQUE: False,
               names.CMD_THRUST: False}


def _reference(params_file) -> dict:
    """The batch ``--control sampled`` run's snapshot at every control tick, by stamp."""
    from esail_ros.model.parameters import load_parameter_file
    from esail_ros.simulation import Simulation

    sim = Simulation(load_parameter_file(params_file), control="sampled")
    ref = {conv.ns_from_s(sim.t_s): sim.snapshot()}
    while not sim.finished:
        sim.advance()
        ref[conv.ns_from_s(sim.t_s)] = sim.snapshot()
    return ref


def _recording(bag) -> dict[str, list]:
    rec: dict[str, list] = {}
    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, dec in reader.iter_decoded_messages():
            rec.setdefault(rel(ch.topic), []).append(dec)
    return rec


def _stamp(topic: str, msg) -> int:
    return conv.stamp_ns(msg.clock if topic == names.CLOCK else msg.header.stamp)


def _assert_every_tick_once(rec: dict[str, list], ref: dict) -> None:
    """Each per-tick topic holds one message per control tick, none twice (the
    in-process delivery and the DDS copy of a message are one message)."""
    for topic, at_stop in TICK_TOPICS.items():
        stamps = [_stamp(topic, d) for d in rec[topic]]
        want = set(ref) if at_stop else set(ref) - {max(ref)}
        assert set(stamps) == want or set(stamps) == set(ref), topic
        assert len(stamps) == len(set(stamps)), (topic, len(stamps), len(set(stamps)))


def _assert_equals_batch(rec: dict[str, list], ref: dict) -> None:
    odom = sorted(rec[names.HUB_ODOM], key=lambda d: conv.stamp_ns(d.header.stamp))
    w = np.array([[d.twist.twist.angular.x, d.twist.twist.angular.y, d.twist.twist.angular.z]
                  for d in odom])
    want = np.array([ref[conv.stamp_ns(d.header.stamp)].hub_omega_radps for d in odom])
    assert np.max(np.abs(w - want)) <= 1e-9 * np.max(np.abs(want))
    p = np.array([[d.pose.pose.position.x, d.pose.pose.position.y, d.pose.pose.position.z]
                  for d in odom])
    want_p = np.array([ref[conv.stamp_ns(d.header.stamp)].hub_position_m for d in odom])
    assert np.max(np.abs(p - want_p)) <= 1e-9 * np.max(np.abs(want_p))
    reels = rec[names.TETHER_REELS]
    got = np.array([d.position for d in reels])
    want = np.array([ref[conv.stamp_ns(d.header.stamp)].deployed_length_m for d in reels])
    assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want))


_INTRA = re.compile(r"(\d+) delivered in-process, (\d+) of the publishes also on DDS")


@pytest.mark.timeout(200)
@pytest.mark.parametrize("thrust_law,ahead", [("constant", False), ("feedback", False),
                                              ("constant", True), ("feedback", True)])
def test_composed_run_is_complete_and_equals_the_sampled_batch_run(tmp_path, thrust_law,
                                                                   ahead):
    """With the feedback thrust law the controller's libration and reels of every tick
    come in-process too (case D, whose tethers the law drives). ``ahead``: the composed
    process run directly with ``predict_commands:=true`` (esail launch --composed runs it
    false): every period integrated ahead is adopted."""
    from esail_ros.ros_tools.launch import composed_command

    duration_s = 0.2
    if thrust_law == "feedback":
        params_file = short_params(tmp_path, "case_D_feedback", case="D", shared={
            "thrust_law": "feedback", "dt_s": 0.002, "end_time_s": duration_s})
    else:
        params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": duration_s})
    bag = tmp_path / "composed.mcap"
    logs = tmp_path / "logs"
    if ahead:
        logs.mkdir()
        with (logs / "simulator.log").open("w") as out:
            proc = subprocess.run(composed_command(str(params_file), {
                "recorder": [f"output:={bag}"],
                "simulator": ["wait_for_subscribers:=true", "predict_commands:=true"]}),
                env=ros_env(), stdout=out, stderr=subprocess.STDOUT, timeout=180,
                cwd=tmp_path)
        assert proc.returncode == 0, (logs / "simulator.log").read_text()
    else:
        proc = subprocess.run(
            [sys.executable, "-m", "esail_ros.ros_tools.launch", str(params_file),
             "--composed", "--out", str(bag), "--quiet", "--log-dir", str(logs)],
            env=ros_env(), text=True, capture_output=True, timeout=180, cwd=tmp_path)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "end_time" in proc.stdout
    log = (logs / "simulator.log").read_text()
    for node in (names.SIMULATOR_NODE, names.CONTROLLER_NODE, names.RECORDER_NODE):
        assert f"[esail.{node}]" in log, log  # one process, three nodes
    assert not (logs / "controller.log").exists()
    ahead_counts = re.search(r"periods integrated ahead: (\d+) adopted, (\d+) redone", log)
    assert ahead_counts is not None, log
    # the per-tick messages went in-process: odometry to the controller and the recorder,
    # both commands to the simulator and the recorder, /clock to the recorder
    intra = _INTRA.search(log)
    assert intra is not None, log
    ref = _reference(params_file)
    assert int(intra[1]) >= 2 * len(ref) + 4 * (len(ref) - 1) + len(ref), intra[0]
    # integrated ahead: every period, on the right commands; else none
    assert ahead_counts.groups() == ((str(len(ref) - 1), "0") if ahead else ("0", "0")), \
        ahead_counts[0]

    rec = _recording(bag)
    # every tick's state and both commands, from t = 0 (the start gate held in one
    # process), each once
    _assert_every_tick_once(rec, ref)
    _assert_equals_batch(rec, ref)


@pytest.mark.timeout(240)
def test_composed_per_tick_topics_reach_an_outside_subscriber_and_are_recorded_once(
        tmp_path, peer):
    """A subscriber in another process gets every per-tick message of a composed run over
    DDS; the composed nodes, which got them in-process, drop the DDS copies (the
    recording has each message once and still equals the batch run)."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from msgs_util import qos
    from msgs_util.wire import cdr_stamp_ns

    types = {names.HUB_ODOM: (Odometry, qos.STATE), names.CLOCK: (Clock, qos.CLOCK),
             names.CMD_TORQUE: (WrenchStamped, qos.COMMAND),
             names.CMD_THRUST: (JointState, qos.COMMAND)}
    got: dict[str, list[int]] = {topic: [] for topic in types}
    for topic, (kind, profile) in types.items():
        peer.node.create_subscription(
            kind, topic, lambda data, t=topic: got[t].append(cdr_stamp_ns(data)), profile,
            raw=True)
    duration_s = 0.2
    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": duration_s})
    bag = tmp_path / "composed.mcap"
    logs = tmp_path / "logs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "esail_ros.ros_tools.launch", str(params_file), "--composed",
         "--out", str(bag), "--quiet", "--log-dir", str(logs)],
        env=ros_env(), text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        cwd=tmp_path)
    try:
        peer.spin(200.0, until=lambda: proc.poll() is not None)
        out = proc.communicate(timeout=30)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    peer.spin(1.0)  # the last messages in flight
    assert proc.returncode == 0, out
    ref = _reference(params_file)
    log = (logs / "simulator.log").read_text()
    intra = _INTRA.search(log)
    assert intra is not None, log
    # the outsider made the per-tick topics go to DDS as well (at least the odometry,
    # /clock and both commands of every tick)
    assert int(intra[2]) >= 4 * (len(ref) - 1), intra[0]
    rec = _recording(bag)
    _assert_every_tick_once(rec, ref)
    _assert_equals_batch(rec, ref)
    for topic in types:
        recorded = sorted(_stamp(topic, d) for d in rec[topic])
        assert sorted(got[topic]) == recorded, (topic, len(got[topic]), len(recorded))


def test_composed_refuses_what_it_cannot_run(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "esail_ros.ros_tools.launch", "E",
                           "--composed", "--no-record"], env=ros_env(), text=True,
                          capture_output=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2 and "--composed" in proc.stderr, proc.stderr
