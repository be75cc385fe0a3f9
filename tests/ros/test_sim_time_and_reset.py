"""use_sim_time for every node ('/**') and a ~/reset while recording: the simulator
ignores use_sim_time for itself (with a note), the recorder's and its own timers run on
the wall clock before the first /clock, and a reset starts the next recording file."""

from __future__ import annotations

import signal

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from msgs_util import conversions as conv
from msgs_util import names, qos

from .conftest import needs_core, rel, short_params

pytestmark = needs_core


def _messages(path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, msg, dec in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(rel(ch.topic), []).append((msg.log_time, dec))
    return out


def _call(peer, client, request):
    assert peer.spin(30, client.service_is_ready), client.srv_name
    future = client.call_async(request)
    assert peer.spin(20, future.done)
    return future.result()


@pytest.mark.timeout(240)
def test_use_sim_time_everywhere_then_reset_starts_the_next_file(tmp_path, procs, peer):
    from rcl_interfaces.srv import GetParameters
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    case_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 500.0})
    sim_time = tmp_path / "sim_time.yaml"
    sim_time.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"use_sim_time": True}}}))
    files = ("--params-file", str(case_file), "--params-file", str(sim_time))
    bag = tmp_path / "run.mcap"
    reels: list = []
    peer.node.create_subscription(JointState, names.TETHER_REELS, reels.append, qos.STATE)
    procs.start("recorder", "esail_ros.nodes.recorder", "--ros-args", *files,
                "-p", f"{names.RECORDER_NODE}:output:={bag}")
    procs.start("controller", "esail_ros.nodes.controller", "--ros-args", *files)
    procs.start("simulator", "esail_ros.nodes.simulator", "--ros-args", *files,
                "-p", f"{names.SIMULATOR_NODE}:wait_for_subscribers:=true",
                "-p", f"{names.SIMULATOR_NODE}:publish_rate_hz:=100.0")

    def t_s() -> float:
        return conv.stamp_s(reels[-1].header.stamp) if reels else -1.0

    # the start gate passed and lockstep runs: every timer involved is a wall timer
    assert peer.spin(120, lambda: t_s() >= 0.2), procs.log("simulator") + procs.log("recorder")
    assert "use_sim_time ignored" in procs.log("simulator")
    got = _call(peer, peer.node.create_client(
        GetParameters, names.node_service(names.SIMULATOR_NODE, "get_parameters")),
        GetParameters.Request(names=["use_sim_time"])).values[0].bool_value
    assert got is False
    ctl = _call(peer, peer.node.create_client(
        GetParameters, names.node_service(names.CONTROLLER_NODE, "get_parameters")),
        GetParameters.Request(names=["use_sim_time"])).values[0].bool_value
    assert ctl is True

    t_before = t_s()
    reset = peer.node.create_client(Trigger, names.node_service(names.SIMULATOR_NODE, "reset"))
    assert _call(peer, reset, Trigger.Request()).success
    n_before = len(reels)
    assert peer.spin(60, lambda: len(reels) > n_before and 0.1 <= t_s() < t_before)
    procs.stop("simulator")
    procs.stop("controller")
    assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")

    second = tmp_path / "run_reset1.mcap"
    assert bag.exists() and second.exists(), sorted(p.name for p in tmp_path.iterdir())
    first_run, second_run = _messages(bag), _messages(second)
    for run in (first_run, second_run):
        clock = [conv.stamp_ns(d.clock) for _, d in run[names.CLOCK]]
        assert clock == sorted(clock), "one time base per file"
        odom = [conv.stamp_ns(d.header.stamp) for _, d in run[names.HUB_ODOM]]
        assert odom == sorted(odom), "a state of the other run in this file"
    # the second file is the new run from t = 0, its first state included
    assert conv.stamp_ns(second_run[names.CLOCK][0][1].clock) == 0
    odom = [conv.stamp_ns(d.header.stamp) for _, d in second_run[names.HUB_ODOM]]
    assert odom[0] == 0 and max(odom) >= int(0.1e9)
    assert conv.stamp_s(first_run[names.HUB_ODOM][-1][1].header.stamp) >= 0.2
    assert names.FAULT_STATUS in second_run  # the reset's status is in the new run's file
    assert f"-> {bag}, {second}" in procs.log("recorder")
