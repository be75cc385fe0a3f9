"""The guards against non-physical roots beside the strain guard (issue #13 item 3,
docs/model.md §18): (b) the predictor–corrector distance, (c) the energy of a
conservative configuration; and the one compiled energy the guard and the outputs
share.

The non-physical roots: at fixed dt 0.01 s without the guards, Case G's tensions run
away to hundreds of newtons and it "wraps" at 112.06 s, Case I at 232.57 s with 979 N
(tests/model/test_step_control.py); the fine step wraps them at 369.7 s and 339.9 s with
milli-newton tensions. (Issue #13 had 111.18 s and 163.0 s: the run-away is chaotic, its
time moves with the last bits of the arithmetic.)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from esail_ros.model.kernels import model_constants, system_energy_j
from esail_ros.model.outputs import energy_j
from esail_ros.model.parameters import ModelParameters, load_parameter_file
from esail_ros.model.tether import anchor_frames, initial_state
from esail_ros.simulation import Simulation, conservative

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"

DEFAULTS = ModelParameters()


# ---------------------------------------------------------------------------- the energy
def _hand_energy(params, hub_omega, x, v, p, pdot, p1_initial):
    """Energy of two one-element tethers by the closed forms: consistent mass
    ½ ρA L (|u₁|² + u₁·u₂ + |u₂|²)/3 of the material velocities u about the CoM, remote
    units ½ m_RU |u₂|², the hub ½ m_s |v_cm|² + ½ ωᵀ H ω with H = H₀ − ρA Σ ΔL (|r|² I − r rᵀ),
    elastic ½ EA L max(ε, 0)²."""
    rhoA, ea, mru = params.rho_a_kg_m, params.ea_n, params.remote_unit_mass_kg
    anchors = params.anchor_positions_body_m
    dL = p1_initial - p[[0, 2]]
    ms = params.hub_mass_kg - rhoA * dL.sum()
    H = params.hub_inertia_kg_m2.copy()
    for j in range(2):
        r = anchors[j]
        H -= rhoA * dL[j] * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    u, L, mom, mass = [], [], np.zeros(3), ms
    for j in range(2):
        a, b = 2 * j, 2 * j + 1
        Lj = p[b] - p[a]
        u1 = v[a] - pdot[j] * (x[b] - x[a]) / Lj  # the material at the reel
        u.append((u1, v[b]))
        L.append(Lj)
        mom += rhoA * Lj * (u1 + v[b]) / 2 + mru * v[b]
        mass += rhoA * Lj + mru
    vc = mom / mass
    kinetic = 0.5 * ms * vc @ vc + 0.5 * hub_omega @ H @ hub_omega
    elastic = 0.0
    for j in range(2):
        w1, w2 = u[j][0] - vc, u[j][1] - vc
        kinetic += 0.5 * rhoA * L[j] * (w1 @ w1 + w1 @ w2 + w2 @ w2) / 3.0
        kinetic += 0.5 * mru * w2 @ w2
        eps = (np.linalg.norm(x[2 * j + 1] - x[2 * j]) - L[j]) / L[j]
        elastic += 0.5 * ea * L[j] * max(eps, 0.0) ** 2
    return kinetic + elastic


def test_compiled_energy_matches_an_independent_evaluation():
    # two tethers of one element each, one taut and one slack, reeling out (the material
    # velocity at the reel), some material already out of the hub, a tumbling hub
    params = DEFAULTS.replace(tether_count=2, initial_length_m=10.0, dt_s=0.001)
    st = initial_state(params)
    assert st.node_count.tolist() == [2, 2]
    rng = np.random.default_rng(7)
    st.hub[9:12] = [0.01, -0.02, 0.0084]
    st.x[:] = [[2.0, 0.0, 0.0], [14.5, 0.4, -0.2], [-2.0, 0.0, 0.0], [-11.0, 0.3, 0.1]]
    st.v[:] = rng.normal(scale=0.3, size=(4, 3))
    st.p[:] = [-1.5, 10.0, -0.7, 10.0]
    st.pdot[:] = [-0.2, -0.35]
    st.p1_initial[:] = [0.0, 0.0]
    want = _hand_energy(params, st.hub[9:12], st.x, st.v, st.p, st.pdot, st.p1_initial)
    # the first tether is stretched (ε ≈ 0.1: elastic energy dominates), the second slack
    eps0 = (np.linalg.norm(st.x[1] - st.x[0]) - 11.5) / 11.5
    assert eps0 > 0.05 and np.linalg.norm(st.x[3] - st.x[2]) < 10.7
    got = energy_j(params, st)
    assert got == pytest.approx(want, rel=1e-13)
    model = model_constants(params)
    assert system_energy_j(model, st.hub, st.x, st.v, st.p, st.pdot, st.node_start,
                           st.node_count, st.p1_initial) == got
    # and nothing but the elastic part when nothing moves
    st.v[:] = 0.0
    st.pdot[:] = 0.0
    st.hub[9:12] = 0.0
    assert energy_j(params, st) == pytest.approx(0.5 * params.ea_n * 11.5 * eps0**2, rel=1e-12)


# ---------------------------------------------------------------- conservative or not
CONSERVATIVE = dict(sun_gravity=False, control="off", thrust_n=0.0, deploy_speed_m_s=0.0)


@pytest.mark.parametrize("change,control", [
    ({}, None), ({"sun_gravity": True}, None), ({"control": "continuous"}, None),
    ({"control": "sampled"}, None), ({}, "external"), ({"thrust_n": 0.005}, None),
    ({"thrust_law": "feedback"}, None), ({"deploy_speed_m_s": 0.2}, None)])
def test_conservative_configuration_rule(change, control):
    params = load_parameter_file("E").replace(**{**CONSERVATIVE, **change})
    want = not change and control is None
    assert conservative(params, control or params.control) is want
    assert Simulation(params, control=control).setup.step_control.conservative is want


def _conservative_case(mode: str, **changes):
    """Case E with nothing doing work: no Sun, control, thrust or reeling; 100-m tethers
    of several elements, the remote units kicked in their anchor frames (in-plane and
    out-of-plane libration, a little axial: the tethers stay taut)."""
    params = load_parameter_file("E").replace(initial_length_m=100.0, end_time_s=30.0,
                                              **CONSERVATIVE)
    if mode == "fixed":
        params = params.replace(dt_s=0.01)
    sim = Simulation(params.replace(**changes))
    st = sim.state
    frames = anchor_frames(params)  # the body frame is the global one at t = 0
    for j in range(st.tether_count):
        kick = frames[j].T @ np.array([0.001, 0.05, 0.02]) * (1.0 + 0.3 * j)
        st.v[st.nodes_of(j).stop - 1] += kick
    return sim


@pytest.mark.parametrize("mode", ["adaptive", "fixed"])
def test_conservative_run_keeps_its_energy_far_inside_the_bound(mode):
    sim = _conservative_case(mode)
    assert sim.setup.step_control.conservative
    assert np.all(sim.state.node_count > 2)  # several elements per tether
    E0 = energy_j(sim.params, sim.state)
    energies = []
    while not sim.finished:
        sim.advance_periods(50)
        energies.append(energy_j(sim.params, sim.state))
    st = sim.stats[0]
    assert sim.stop_reason == "end_time" and st["rejected_energy"] == 0
    # the tethers librate (degrees), taut
    assert np.all(np.abs(sim.snapshot().libration_in_plane_rad) > np.radians(0.5))
    assert np.all(sim.snapshot().tension_hub_n > 0.0)
    # the guard saw every step's change (|ΔE| in units of rtol · E), far below the bound
    assert 0.0 < st["energy_change_max"] < 1e-6 * sim.params.energy_jump_max
    # bounded, without drift, over the run (measured: 2e-14)
    assert np.max(np.abs(np.array(energies) / E0 - 1.0)) < 1e-10


@pytest.mark.parametrize("mode", ["adaptive", "fixed"])
def test_a_tiny_energy_bound_stops_the_run_with_the_energy_reason(mode):
    # the smallest step cannot keep the energy to 1e-20 of rtol · E: the guard rejects
    # every step, the steps shrink (halvings, or to dt_min_s) and the run stops
    # (a step of 1e-5 s may leave the energy equal to the last bit and pass)
    sim = _conservative_case(mode, energy_jump_max=1e-20)
    sim.advance()
    assert sim.stop_reason == "step_failed"
    assert "energy" in sim.stop_detail and "energy_jump_max" in sim.stop_detail
    st = sim.stats[0]
    assert st["rejected_energy"] > 0 and st["rejected_strain"] == st["rejected_predictor"] == 0
    assert st["steps"] <= 10 and sim.t_s < 0.2 * sim.control_period_s


def test_the_energy_guard_is_inactive_where_forces_do_work():
    # Case E (Sun, control, thrust, reeling): never conservative, so even an impossible
    # bound changes nothing
    sim = Simulation(load_parameter_file("E").replace(end_time_s=2.0, energy_jump_max=1e-20))
    assert not sim.setup.step_control.conservative
    sim.advance_periods(200)
    assert sim.stop_reason == "end_time"
    assert sim.stats[0]["rejected_energy"] == 0 and sim.stats[0]["energy_change_max"] == 0.0
    # conservative at setup, but a period whose commands do work is not guarded
    sim = _conservative_case("fixed", energy_jump_max=1e-20)
    sim.advance(thrust_n=np.full(4, 1e-3))
    assert not sim.finished and sim.stats[0]["rejected_energy"] == 0
    sim.advance()  # no thrust: guarded again, and the bound cannot be met
    assert sim.stop_reason == "step_failed" and "energy" in sim.stop_detail


def test_the_energy_guard_alone_stops_a_conservative_run_away():
    # a conservative Case E whose remote units are kicked along and across the tethers
    # (2-4 mm/s): the 100-m tethers go slack and snatch. At 0.01 s fixed without guards
    # the energy runs away and a tether "wraps" within seconds; the energy guard alone
    # (the strain and predictor guards off) redoes the steps that break the balance and
    # the run goes on to its end with its energy within a few per cent
    def run(**changes):
        params = load_parameter_file("E").replace(initial_length_m=100.0, end_time_s=30.0,
                                                  dt_s=0.01, **CONSERVATIVE, **changes)
        sim = Simulation(params)
        st = sim.state
        for j in range(st.tether_count):
            st.v[st.nodes_of(j).stop - 1] += np.array([0.002, -0.004, 0.001]) * (1 + 0.3 * j)
        E0, drift = energy_j(params, st), 0.0
        while not sim.finished:
            sim.advance_periods(100)
            drift = max(drift, abs(energy_j(params, sim.state) / E0 - 1.0))
        return sim, drift

    free, drift = run(step_guards=False)
    assert free.stop_reason == "wrap" and free.t_s < 10.0 and drift > 10.0
    guarded, drift = run(strain_jump_max=0.0, predictor_distance_max=0.0)
    st = guarded.stats[0]
    assert guarded.stop_reason == "end_time"
    assert st["rejected_energy"] > 100 and st["rejected_strain"] == st["rejected_predictor"] == 0
    assert st["energy_change_max"] <= guarded.params.energy_jump_max
    assert drift < 0.1


# ------------------------------------------------------------ predictor–corrector guard
def _run_with_tension(params):
    """Run to the end; (simulation, largest tension, the largest tension before the
    first step the predictor guard rejected, the time of that step or None)."""
    sim = Simulation(params)
    tension, before, first = 0.0, None, None
    while not sim.finished:
        sim.advance()
        if first is None and sim._period_stats[0]["rejected_predictor"] > 0:
            first, before = sim.t_s, tension
        tension = max(tension, float(np.max(sim.tether_outputs().tension_hub_n)))
    return sim, tension, before, first


@pytest.mark.timeout(600)
@pytest.mark.parametrize("case", ["G", "I"])
def test_the_predictor_guard_alone_on_the_non_physical_roots(case):
    # The strain guard off. With the predictor guard out of reach (it still measures),
    # Newton's non-physical roots are accepted and the case "wraps" early, at distances
    # from the predictor far beyond the bound. (When exactly is
    # an artefact of round-off on a non-physical path: 112-113 s in G, 161-233 s in I
    # across two orders of the solve's sums; the fine step wraps G at 369.7 s and I at
    # 339.9 s, the golden results.)
    physical_wrap_s = json.loads((GOLDEN_DIR / f"golden_{case}.json").read_text())[
        "stop_time_s"]
    base = load_parameter_file(case).replace(dt_s=0.01, end_time_s=physical_wrap_s,
                                             strain_jump_max=0.0)
    free, _, _, _ = _run_with_tension(base.replace(predictor_distance_max=1e300))
    assert free.stop_reason == "wrap" and free.t_s < 0.75 * physical_wrap_s
    # (the hub tension shows it in G, 1,389 N; in I the wrong roots need not reach the
    # hub's element: 0.65 N there at its wrap, while the distance was 1e7 error scales)
    assert free.stats[0]["predictor_distance_max"] > 10.0 * base.predictor_distance_max
    # With the predictor guard alone at its default bound: it fires while the tensions
    # are still below 1 N, and the run never reports the false wrap; but it does not keep
    # the case physical (the tensions still grow, through steps each within the bound,
    # until a step fails at every halving): it stops with step_failed and the guard's
    # reason. The strain guard is what keeps G and I physical at 0.01 s
    # (test_step_control.py::test_with_guards_dt_001_fixed_rejects_the_non_physical_root).
    guarded, tension, before, first = _run_with_tension(base)
    st = guarded.stats[0]
    assert first is not None and first < free.t_s and before < 1.0
    assert st["rejected_predictor"] > 0 and st["rejected_strain"] == 0
    assert guarded.stop_reason == "step_failed", (guarded.stop_reason, guarded.t_s)
    assert "predictor_distance_max" in guarded.stop_detail


@pytest.mark.timeout(300)
@pytest.mark.parametrize("case", list("ABCDEFGHIJ"))
def test_the_predictor_guard_stays_silent_on_the_cases(case):
    # the first 50 s of every case, adaptive (its own settings) and fixed 0.01 s: no
    # step rejected by the predictor guard, the largest distance far inside the bound
    # (G and I to their wrap: tests/model/test_step_control.py; all ten over 750 s:
    # bench/bench_guards.py, docs/model.md §18)
    for params in (load_parameter_file(case).replace(end_time_s=50.0),
                   load_parameter_file(case).replace(end_time_s=50.0, dt_s=0.01)):
        sim = Simulation(params)
        while not sim.finished:
            sim.advance_periods(1000)
        st = sim.stats[0]
        assert sim.stop_reason == "end_time"
        assert st["rejected_predictor"] == 0 and st["rejected_energy"] == 0
        assert st["predictor_distance_max"] < 0.1 * params.predictor_distance_max
