"""Composed mode (`esail launch --composed`): the three nodes in one process record and
compute what three processes do."""

from __future__ import annotations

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


@pytest.mark.timeout(200)
def test_composed_run_is_complete_and_equals_the_sampled_batch_run(tmp_path):
    from esail_ros.model.parameters import load_parameter_file
    from esail_ros.simulation import Simulation

    duration_s = 0.2
    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": duration_s})
    bag = tmp_path / "composed.mcap"
    logs = tmp_path / "logs"
    proc = subprocess.run(
        [sys.executable, "-m", "esail_ros.ros_tools.launch", str(params_file), "--composed",
         "--out", str(bag), "--quiet", "--log-dir", str(logs)],
        env=ros_env(), text=True, capture_output=True, timeout=180, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "end_time" in proc.stdout
    log = (logs / "simulator.log").read_text()
    for node in (names.SIMULATOR_NODE, names.CONTROLLER_NODE, names.RECORDER_NODE):
        assert f"[esail.{node}]" in log, log  # one process, three nodes
    assert not (logs / "controller.log").exists()

    rec: dict[str, list] = {}
    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, dec in reader.iter_decoded_messages():
            rec.setdefault(rel(ch.topic), []).append(dec)
    sim = Simulation(load_parameter_file(params_file), control="sampled")
    ref = {conv.ns_from_s(sim.t_s): sim.snapshot()}
    while not sim.finished:
        sim.advance()
        ref[conv.ns_from_s(sim.t_s)] = sim.snapshot()
    # every tick's state and both commands, from t = 0 (the start gate held in one process)
    for topic in (names.HUB_ODOM, names.CMD_TORQUE, names.CMD_THRUST):
        stamps = {conv.stamp_ns(d.header.stamp) for d in rec[topic]}
        assert stamps == set(ref) or (topic != names.HUB_ODOM
                                      and stamps == set(ref) - {max(ref)}), topic
    odom = sorted(rec[names.HUB_ODOM], key=lambda d: conv.stamp_ns(d.header.stamp))
    w = np.array([[d.twist.twist.angular.x, d.twist.twist.angular.y, d.twist.twist.angular.z]
                  for d in odom])
    want = np.array([ref[conv.stamp_ns(d.header.stamp)].hub_omega_radps for d in odom])
    assert np.max(np.abs(w - want)) <= 1e-9 * np.max(np.abs(want))
    reels = rec[names.TETHER_REELS]
    got = np.array([d.position for d in reels])
    want = np.array([ref[conv.stamp_ns(d.header.stamp)].deployed_length_m for d in reels])
    assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want))


def test_composed_refuses_what_it_cannot_run(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "esail_ros.ros_tools.launch", "E",
                           "--composed", "--no-record"], env=ros_env(), text=True,
                          capture_output=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2 and "--composed" in proc.stderr, proc.stderr
