"""The feedback thrust law (docs/model.md §17): its feed-forward against a hand
calculation and a moment balance done by quadrature, its PD terms and limits, the
controller's thrust from the topic values equal to the batch's, and the deployments of
the issue (#12): Case D's parameters to 2,000 m with one element and to 1,000 m with
several, against the constant thrust that wraps at about 1,521 m.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from esail_ros.control.laws import (
    SampledPD,
    TetherReadings,
    feedback_thrust_law,
    sampled_commands,
)
from esail_ros.control.thrust import coriolis_feedforward_n, tip_thrust_n
from esail_ros.model.parameters import ParameterError, load_parameter_file
from esail_ros.simulation import Simulation

# Case D by hand (config/case_D.yaml): spin 0.48 deg/s, reel-out 0.2 m/s, 1.5 kg remote
# unit, tether 1440 kg/m³ of diameter 73.8 µm
OMEGA = math.radians(0.48)  # rad/s
V = 0.2  # m/s
M_RU = 1.5  # kg
RHO_A = 1440.0 * math.pi * 7.38e-5**2 / 4.0  # kg/m: 6.16e-6
LAW = feedback_thrust_law(load_parameter_file("D").replace(thrust_law="feedback"))


def test_feedforward_of_the_remote_unit_alone_is_its_coriolis_force():
    # 2 m ω v = 2 · 1.5 · 8.37758e-3 · 0.2 = 5.02655e-3 N: the force the case's 0.005 N
    # was chosen to cancel (docs/model.md §1)
    f = coriolis_feedforward_n(M_RU, RHO_A, OMEGA, V, 0.0)
    assert f == pytest.approx(5.02655e-3, rel=1e-5)


@pytest.mark.parametrize("length_m", [10.0, 1521.0, 2000.0, 20000.0])
def test_feedforward_balances_the_coriolis_moment_about_the_anchor(length_m):
    # the tether cut into 20,000 point masses moving out at v, each pushed back by its
    # Coriolis force 2 dm ω v at its distance s from the anchor; the tip's thrust F
    # balances their moment and the remote unit's: F L = Σ 2 dm ω v s + 2 m ω v L
    n = 20000
    ds = length_m / n
    s = (np.arange(n) + 0.5) * ds  # midpoints
    moment = np.sum(2.0 * RHO_A * ds * OMEGA * V * s) + 2.0 * M_RU * OMEGA * V * length_m
    f = coriolis_feedforward_n(M_RU, RHO_A, OMEGA, V, length_m)
    assert f == pytest.approx(moment / length_m, rel=1e-9)
    # the tether's share is half its own Coriolis force 2 ρA L ω v
    share = f - coriolis_feedforward_n(M_RU, RHO_A, OMEGA, V, 0.0)
    assert share == pytest.approx(RHO_A * length_m * OMEGA * V, rel=1e-12)


def test_at_2000_m_the_tether_adds_0_4_percent():
    # 2 ω v (m + ρA L/2) = 3.35103e-3 · (1.5 + 6.1598e-3) = 5.04719e-3 N
    assert LAW.thrust_n([0.0], [0.0], [2000.0], [V], OMEGA, [False])[0] == pytest.approx(
        5.04719e-3, rel=1e-5)


def test_pd_terms_push_a_lagging_tether_forward_and_hold_back_a_leading_one():
    L = 1000.0
    J = (M_RU + RHO_A * L / 3.0) * L  # kg m: chord inertia about the anchor / L
    wn, zeta = LAW.natural_frequency_rad_s, LAW.damping_ratio
    ff = coriolis_feedforward_n(M_RU, RHO_A, OMEGA, V, L)
    alpha = math.radians(-0.01)  # lagging
    lag = tip_thrust_n(LAW, alpha, 0.0, L, V, OMEGA)
    assert lag - ff == pytest.approx(-J * wn * wn * alpha, rel=1e-9)
    # J = (1.5 + 6.16e-6 · 1000/3) · 1000 = 1502.05 kg m: 1502.05 · 0.02² · 1.745e-4 rad
    assert lag - ff == pytest.approx(1.0486e-4, rel=1e-4)
    rate = 1e-6  # rad/s, the tether swinging forward
    lead = tip_thrust_n(LAW, 0.0, rate, L, V, OMEGA)
    assert lead - ff == pytest.approx(-2.0 * zeta * wn * J * rate, rel=1e-9)
    assert lead < ff < lag


@pytest.mark.parametrize("alpha_deg, rate, reel, expected", [
    (-30.0, 0.0, V, "max"),  # far behind: the full 0.01 N, no more
    (30.0, 0.0, V, 0.0),  # far ahead: no thrust, never a negative one (no braking)
    (0.0, 0.0, -V, 0.0),  # reeling in: Coriolis pushes forward, the thruster cannot brake
    (float("nan"), 0.0, V, 0.0),  # a broken reading gives no thrust
])
def test_thrust_stays_within_zero_and_the_limit(alpha_deg, rate, reel, expected):
    f = tip_thrust_n(LAW, math.radians(alpha_deg), rate, 1000.0, reel, OMEGA)
    assert LAW.max_thrust_n == 0.01  # Case H's level, the default
    assert f == (LAW.max_thrust_n if expected == "max" else expected)
    assert math.copysign(1.0, f) == 1.0  # +0.0, not −0.0


def test_a_jammed_tether_gets_no_thrust():
    f = LAW.thrust_n(np.zeros(4), np.zeros(4), np.full(4, 100.0), np.full(4, V), OMEGA,
                     [False, True, False, False])
    assert f[1] == 0.0 and (f[[0, 2, 3]] > 5e-3).all()


def test_a_bad_thrust_law_is_refused_naming_it():
    params = load_parameter_file("D")
    with pytest.raises(ParameterError, match="thrust_law"):
        params.replace(thrust_law="bang-bang")
    with pytest.raises(ParameterError, match="max_feedback_thrust_n"):
        params.replace(max_feedback_thrust_n=0.0)


def test_controller_thrust_from_the_topic_values_equals_the_batch_thrust_bit_for_bit():
    """What the controller computes from the messages (the snapshot's values) is what
    the batch run holds: the lockstep prediction depends on it."""
    params = load_parameter_file("E").replace(thrust_law="feedback", control="sampled",
                                              dt_s=0.01, desired_omega_deg_s=(0, 0, 0.6))
    sim = Simulation(params)
    sim.advance_periods(150)  # the hub spins up: the tethers lag, the PD acts
    s = sim.snapshot()
    tethers = TetherReadings(s.libration_in_plane_rad, s.libration_in_plane_rate_radps,
                             s.deployed_length_m, s.reel_rate_mps)
    _, thrust = sampled_commands(SampledPD(params), params, s.t_s, s.hub_quaternion_xyzw,
                                 s.hub_omega_radps, s.hub_position_m, s.jammed, tethers)
    held = sim.case_thrust_n()
    assert thrust.tobytes() == held.tobytes()
    ff = [coriolis_feedforward_n(M_RU, params.rho_a_kg_m, s.hub_omega_radps[2], V, L)
          for L in s.deployed_length_m]
    assert (held > np.array(ff) + 1e-4).all()  # the PD's share is there
    sim.advance()
    assert sim.last_thrust_n.tobytes() == held.tobytes()  # held over the period
    with pytest.raises(ValueError, match="libration"):
        sampled_commands(SampledPD(params), params, s.t_s, s.hub_quaternion_xyzw,
                         s.hub_omega_radps, s.hub_position_m, s.jammed)


# --------------------------------------------------------------------- deployments
#: Steps of 0.2 s (the control period with them) instead of 0.01 s: 20x cheaper, the
#: same deployment: the libration evolves over hundreds of seconds, and the wrap of the
#: constant law comes at 7,557.2 s with 1,521.44 m at 0.1 s and 0.2 s alike (sampled
#: attitude law), 1,521.16 m at 0.01 s and 0.05 s (continuous, `esail run D --duration
#: 9000 --dt 0.01`: 7,555.8 s); the feedback law's 2,000 m give max |alpha| 3.4e-4 deg at
#: 0.2 s as at 0.01 s (continuous, 117 s of wall time). The hub's
#: attitude is held by the sampled PD law (by the continuous one in config/case_D.yaml,
#: whose stiff 1e6 gains make large steps costly): both hold the 0.48 deg/s spin.
DEPLOY_DT_S = 0.2
SAMPLE_S = 10.0


def _deploy(case: str, length_m: float, **changes) -> dict:
    """Run `case` until every tether holds length_m (or a stop); the largest in-plane
    libration (deg) and the thrust range (N) over samples every SAMPLE_S."""
    p = load_parameter_file(case)
    end = (length_m - p.initial_length_m) / p.deploy_speed_m_s
    params = p.replace(dt_s=DEPLOY_DT_S, control_period_s=DEPLOY_DT_S, control="sampled",
                       end_time_s=end, **changes)
    sim = Simulation(params)
    every = int(round(SAMPLE_S / sim.control_period_s))
    lib_max, f_min, f_max = 0.0, np.inf, -np.inf
    wall = time.perf_counter()
    while not sim.finished:
        sim.advance_periods(every)
        s = sim.snapshot()
        lib_max = max(lib_max, float(np.degrees(np.abs(s.libration_in_plane_rad)).max()))
        f_min, f_max = min(f_min, float(s.thrust_n.min())), max(f_max, float(s.thrust_n.max()))
    wall = time.perf_counter() - wall
    steps = int(sim.stats[0]["steps"])
    print(f"{case} {changes}: {sim.stop_reason} at {sim.t_s:.1f} s, "
          f"L {s.deployed_length_m.min():.2f} m, elements {s.element_count}, max |alpha| "
          f"{lib_max:.5f} deg, thrust [{f_min:.6f}, {f_max:.6f}] N, wall {wall:.1f} s, "
          f"{1e6 * wall / max(steps, 1):.0f} us/step")
    return {"stop": sim.stop_reason, "t_s": sim.t_s, "length_m": s.deployed_length_m,
            "elements": s.element_count, "libration_max_deg": lib_max, "thrust_min_n": f_min,
            "thrust_max_n": f_max, "limit_n": params.max_feedback_thrust_n}


def test_constant_thrust_wraps_at_about_1521_m():
    # the figures: `esail run D --duration 9000 --dt 0.01` wraps at 7,556 s with
    # 1,521 m deployed (the paper extrapolates 7,515 m)
    run = _deploy("D", 2000.0)
    assert run["stop"] == "wrap"
    assert run["length_m"] == pytest.approx(np.full(4, 1521.0), abs=5.0)
    assert run["t_s"] == pytest.approx(7556.0, abs=25.0)
    assert run["libration_max_deg"] > 80.0


def test_feedback_thrust_deploys_one_element_tethers_to_2000_m():
    run = _deploy("D", 2000.0, thrust_law="feedback")
    assert run["stop"] == "end_time" and (run["elements"] == 1).all()
    assert (run["length_m"] >= 2000.0 - 1e-6).all()
    assert run["libration_max_deg"] <= 2.0
    assert 0.0 <= run["thrust_min_n"] and run["thrust_max_n"] <= run["limit_n"] == 0.01


def test_feedback_thrust_deploys_multi_element_tethers_to_1000_m():
    # Case E (Case D with element division): elements of 100 m rather than 20 m keep
    # the run at 10 elements per tether (5x cheaper); they still bend the tether between
    # the anchor and the tip (20 m elements, 50 per tether, at 0.1 s steps: max |alpha|
    # 0.0003 deg as well, in 62 s)
    run = _deploy("E", 1000.0, thrust_law="feedback", standard_element_length_m=100.0)
    assert run["stop"] == "end_time"
    assert (run["length_m"] >= 1000.0 - 1e-6).all() and (run["elements"] >= 9).all()
    assert run["libration_max_deg"] <= 2.0
    assert 0.0 <= run["thrust_min_n"] and run["thrust_max_n"] <= run["limit_n"] == 0.01
