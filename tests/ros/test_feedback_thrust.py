"""The feedback thrust law over DDS (docs/model.md §17): the simulator, the controller
and the recorder as processes, in lockstep; the run equals the batch `--control sampled`
run to 1e-9, and every period integrated ahead on the predicted commands is adopted
(the prediction, libration and reels included, is bit for bit the controller's answer).
"""

from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from msgs_util import conversions as conv
from msgs_util import names

from .conftest import needs_core, rel, short_params

pytestmark = needs_core

TC_S = 0.01


def _close(a, b, rtol=1e-9) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    err = float(np.max(np.abs(a - b))) / max(float(np.max(np.abs(b))), 1e-300)
    assert err <= rtol, f"normalised error {err:.3g} > {rtol}"


def _wait_exit(proc: subprocess.Popen, seconds: float) -> int:
    try:
        return proc.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        return -999


def _stamp(dec) -> int:
    return conv.stamp_ns(dec.header.stamp)


@pytest.mark.timeout(180)
def test_lockstep_feedback_thrust_equals_sampled_batch(tmp_path, procs):
    from esail_ros.model.parameters import load_parameter_file
    from esail_ros.simulation import Simulation

    duration_s = 0.3
    # Case D; the PD's desired spin above the initial one spins the hub up, so that the
    # tethers lag and the law's PD terms act (about 1e-3 N of 7e-3 N at the end)
    params_file = short_params(tmp_path, "case_D_feedback", case="D", shared={
        "thrust_law": "feedback", "dt_s": 0.002, "end_time_s": duration_s,
        "desired_omega_deg_s": [1.141e-5, 0.0, 0.6]})
    bag = tmp_path / "run.mcap"
    procs.node("recorder", "recorder", params_file, f"output:={bag}")
    procs.node("controller", "controller", params_file)
    sim = procs.node("simulator", "simulator", params_file, "wait_for_subscribers:=true",
                     "predict_commands:=true")
    assert _wait_exit(sim, 150) == 0, procs.log("simulator")
    time.sleep(1.0)
    procs.stop("controller")
    assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")

    # the reference: the batch path in-process, the thrust it holds over each period
    params = load_parameter_file(params_file)
    ref_sim = Simulation(params, control="sampled")
    ref, ref_thrust = {}, {}
    while True:
        t_ns = conv.ns_from_s(ref_sim.t_s)
        ref[t_ns] = ref_sim.snapshot()
        if ref_sim.finished:
            break
        ref_thrust[t_ns] = ref_sim.case_thrust_n()
        ref_sim.advance()
    ticks = len(ref) - 1
    assert ticks == round(duration_s / TC_S)

    rec: dict[str, list] = {}
    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, dec in reader.iter_decoded_messages():
            rec.setdefault(rel(ch.topic), []).append(dec)
    # libration and reels are the law's input: sent with the odometry, every tick
    for topic in (names.HUB_ODOM, names.TETHER_LIBRATION, names.TETHER_REELS):
        assert sorted({_stamp(d) for d in rec[topic]}) == sorted(ref), topic
    # the controller answered every tick but the last with the batch's thrust
    thrust = {_stamp(d): np.asarray(d.effort) for d in rec[names.CMD_THRUST]}
    assert set(ref_thrust) <= set(thrust) <= set(ref)  # the last state may be answered
    keys = sorted(ref_thrust)
    _close([thrust[k] for k in keys], [ref_thrust[k] for k in keys])
    ff = 2.0 * np.radians(0.6) * 0.2 * 1.5  # the feed-forward at the desired spin
    assert ref_thrust[keys[-1]].min() > ff + 5e-4  # the PD's share is in the comparison
    lib = [d for d in rec[names.TETHER_LIBRATION]]
    reels = [d for d in rec[names.TETHER_REELS]]
    _close([np.reshape(d.position, (-1, 2))[:, 0] for d in lib],
           [ref[_stamp(d)].libration_in_plane_rad for d in lib])
    _close([np.reshape(d.velocity, (-1, 2))[:, 0] for d in lib],
           [ref[_stamp(d)].libration_in_plane_rate_radps for d in lib])
    _close([d.position for d in reels], [ref[_stamp(d)].deployed_length_m for d in reels])
    odom = rec[names.HUB_ODOM]
    _close([[d.twist.twist.angular.x, d.twist.twist.angular.y, d.twist.twist.angular.z]
            for d in odom], [ref[_stamp(d)].hub_omega_radps for d in odom])
    # every period integrated ahead on the predicted commands was adopted: the
    # prediction from the messages sent was the controller's answer, bit for bit
    stops = [conv.diagnostic_values(d)[names.DIAG_RUN] for d in rec[names.DIAGNOSTICS]
             if names.DIAG_RUN in conv.diagnostic_values(d)]
    assert stops[-1]["stop_reason"] == "end_time"
    assert int(stops[-1]["periods_integrated_ahead_adopted"]) == ticks
    assert int(stops[-1]["periods_integrated_ahead_redone"]) == 0
