"""Step-size control (issue #13, docs/model.md §18): adaptive steps reproduce the
fine fixed-step results where dt = 0.01 s is wrong, the guards reject the non-physical
roots that make it wrong, the adaptive sequence is deterministic (one period at a time
equals the compiled loop, as the lockstep simulator needs), and a run that cannot meet
its tolerance stops with step_failed and the reason.

References: the golden results (tests/golden/, written before any of this code, at
dt 0.002 s for G, I and J and 0.01 s for the others, each checked against the paper's
step in issue #13) sampled every OUTPUT_INTERVAL_S.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from esail_ros.batch import run_case
from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation
from tests.golden.make_golden import OUTPUT_INTERVAL_S, SNAPSHOT_INTERVAL_S
from tests.model.test_compiled_loop import _both
from tests.model.test_lockstep import same_state

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"


def _golden(case: str):
    return (np.load(GOLDEN_DIR / f"golden_{case}.npz"),
            json.loads((GOLDEN_DIR / f"golden_{case}.json").read_text()))


def _adaptive(case: str, duration_s: float | None = None, **overrides):
    """Adaptive at the default tolerance, the largest step 0.01 s (the control period),
    sampled like the goldens."""
    return run_case(case, duration_s=duration_s, progress=False, step_control="adaptive",
                    dt_max_s=0.01, output_interval_s=OUTPUT_INTERVAL_S,
                    snapshot_interval_s=SNAPSHOT_INTERVAL_S, **overrides)


def _max_tension(arrays) -> float:
    return float(max(np.max(arrays["tension_hub"]), np.max(arrays["tension_remote_unit"])))


@pytest.mark.timeout(300)
def test_case_j_adaptive_matches_the_fine_fixed_step():
    # issue #13: at dt 0.01 s fixed, Case J once jumped to 300 N and wrapped at 226.7 s;
    # at 0.002 s tether 1 leads by +78.24° at 750 s and no tension exceeds 0.78 N
    golden, _ = _golden("J")
    result = _adaptive("J")
    assert result.summary["stop_reason"] == "end_time"
    lib_end = np.degrees(result["libration_in_plane"][-1, 0])
    lib_ref = np.degrees(golden["libration_in_plane"][-1, 0])
    assert abs(lib_end - lib_ref) <= 0.05, (lib_end, lib_ref)
    t_max, t_ref = _max_tension(result.arrays), _max_tension(golden)
    assert abs(t_max - t_ref) <= 0.005 * t_ref, (t_max, t_ref)
    assert t_max <= 1.0
    # it did take smaller steps where it had to, and not everywhere
    assert result.summary["steps"] < 0.5 * 750.0 / 0.002


@pytest.mark.timeout(300)
@pytest.mark.parametrize("case", ["G", "I"])
def test_cases_g_and_i_wrap_where_the_fine_step_wraps(case):
    # at dt 0.01 s fixed (no guards) G wrapped at 111 s with 640 N, I at 163 s with
    # 590 N; at 0.002 s they wrap at 369.7 s and 339.9 s with tensions of milli-newtons
    golden, want = _golden(case)
    result = _adaptive(case)
    assert result.summary["stop_reason"] == want["stop_reason"] == "wrap"
    assert abs(result.summary["stop_time_s"] - want["stop_time_s"]) <= 0.5
    # sane: the slack tethers snatch taut at random instants (tensions of 1e-5 N with
    # spikes of a few 1e-2 N, v·sqrt(k m) for a remote unit meeting its tether at cm/s),
    # which 1-s samples catch or miss; the non-physical roots reached hundreds of N
    assert _max_tension(result.arrays) <= 1.0
    # the slack tethers' snatches give the largest predictor distances of the ten cases
    # at their own (adaptive) settings: 77 error scales in G, 10 in I, against the bound
    # 1,000; the guard rejects no step (the first 50 s of every case:
    # tests/model/test_guards.py)
    bound = load_parameter_file(case).predictor_distance_max
    assert result.summary["rejected_predictor"] == 0
    assert result.summary["predictor_distance_max"] < 0.2 * bound


@pytest.mark.timeout(120)
def test_without_guards_dt_001_finds_the_non_physical_root():
    # the reproduction: the tension law max(strain, 0) is not smooth, and at 0.01 s
    # Newton converges to a root with strains of order 1 when Case G's slack tethers
    # snatch taut; that is what the guards and the error control exist for
    result = run_case("G", duration_s=200.0, dt_s=0.01, step_guards=False, progress=False,
                      output_interval_s=OUTPUT_INTERVAL_S)
    assert result.summary["stop_reason"] == "wrap"
    assert result.summary["stop_time_s"] < 150.0
    assert _max_tension(result.arrays) > 100.0


@pytest.mark.timeout(300)
def test_with_guards_dt_001_fixed_rejects_the_non_physical_root():
    # the same run with the guards on: the strain-jump guard rejects those steps, the
    # halved steps find the physical root, and Case G goes on past its wrong wrap
    result = run_case("G", duration_s=125.0, dt_s=0.01, progress=False,
                      output_interval_s=OUTPUT_INTERVAL_S)
    assert result.summary["stop_reason"] == "end_time"
    assert result.summary["step_halvings"] > 0
    golden, _ = _golden("G")
    n = result["t"].size
    assert np.array_equal(result["t"], golden["t"][:n])
    assert _max_tension(result.arrays) <= 1.0


PREFIX_S = 50.0


@pytest.mark.timeout(300)
@pytest.mark.parametrize("case", list("ABCDEFGHIJ"))
def test_every_case_adaptive_agrees_with_the_reference(case):
    # the first PREFIX_S seconds against the golden samples: librations within 1e-6 of
    # their own scale (the tolerance rtol is 1e-6 of the deployed length per step),
    # tensions within 1e-6 of their scale plus 1e-9 N; but Case G's tethers go slack
    # (tensions of 1e-5 N at 100 s, snatches at instants that move with the step
    # sequence, 0.002 s fixed no closer to the truth): its tensions within 1e-3
    tension_rtol = 1e-3 if case == "G" else 1e-6
    golden, _ = _golden(case)
    result = _adaptive(case, duration_s=PREFIX_S)
    n = result["t"].size
    assert np.allclose(result["t"], golden["t"][:n], rtol=0, atol=1e-9)
    for key, rtol in (("libration_in_plane", 1e-6), ("libration_out_of_plane", 1e-6),
                      ("tension_hub", tension_rtol), ("tension_remote_unit", tension_rtol)):
        want = golden[key][:n]
        err = float(np.max(np.abs(result[key] - want)))
        scale = float(np.max(np.abs(want)))
        assert err <= rtol * scale + 1e-9, f"{case}/{key}: {err:.3e} vs scale {scale:.3e}"


def test_adaptive_periods_one_at_a_time_equal_the_compiled_loop():
    # the lockstep simulator advances one period per tick; the batch run, the compiled
    # loop: the adaptive step sequence depends on the state alone, so both are equal
    # bit for bit, through divisions and a jam inside a period
    params = load_parameter_file("J").replace(
        step_control="adaptive", initial_length_m=30.0, jam_time_s=7.3456, end_time_s=20.0)
    python, compiled = _both(params, 2000, chunk=170)
    assert python.divisions == compiled.divisions >= 3
    assert python.jammed[0] and compiled.jammed[0]
    assert python.stop_reason == compiled.stop_reason == "end_time"
    assert same_state(python, compiled)
    assert np.array_equal(python.stats, compiled.stats)


def test_a_fork_continues_like_the_original():
    params = load_parameter_file("G").replace(step_control="adaptive", end_time_s=5.0)
    sim = Simulation(params)
    for _ in range(100):
        sim.advance()
    fork = sim.fork()
    for _ in range(200):
        sim.advance()
        fork.advance()
    assert same_state(sim, fork)


@pytest.mark.timeout(120)
def test_an_impossible_tolerance_stops_with_step_failed_and_the_reason():
    # a tether 1e8 times stiffer (axial periods of 0.1 ms) with the smallest step 1 ms:
    # the stage equations cannot be solved at any allowed step, and the run says so
    # instead of going on. (1e6 times stiffer is no longer such a configuration: since
    # the blended predictor of docs/model.md §7 the unresolved axial modes are not
    # excited in its first 60 s, and it passes the error estimate at 0.01 s steps.)
    params = load_parameter_file("J").replace(
        step_control="adaptive", youngs_modulus_pa=7.0e18, dt_min_s=1e-3, end_time_s=60.0)
    sim = Simulation(params)
    while not sim.finished:
        sim.advance_periods(500)
    assert sim.stop_reason == "step_failed"
    assert "dt_min_s = 0.001 s" in sim.stop_detail, sim.stop_detail
    assert sim.t_s < 60.0


# ---------------------------------------------------------- slack–taut event location
def _one_element_step(length0_m, speed_m_s, h_s=0.01):
    """Start and end states (x, v, p) of a straight 10-m element whose far node moves
    along it at a constant speed (the Hermite interpolant of the step is exact)."""
    x0 = np.array([[0.0, 0.0, 0.0], [length0_m, 0.0, 0.0]])
    v0 = np.array([[0.0, 0.0, 0.0], [speed_m_s, 0.0, 0.0]])
    x1 = x0 + h_s * v0
    p = np.array([0.0, 10.0])
    return x0, v0, p, x1, v0.copy(), p.copy()


@pytest.mark.parametrize("length0_m,speed_m_s,want", [
    (9.995, 2.0, 0.25),  # slack → taut a quarter into the step
    (10.015, -2.0, 0.75),  # taut → slack
    (9.9999, 2.0, None),  # within event_fraction_min of the start: not worth a step
    (9.9801, 2.0, None),  # within it of the end
    (9.97, 2.0, None),  # no transition in the step
])
def test_first_transition_finds_where_an_element_goes_taut_or_slack(length0_m, speed_m_s,
                                                                    want):
    from esail_ros.integrator.events import FRACTION_TOLERANCE, first_transition

    x0, v0, p0, x1, v1, p1 = _one_element_step(length0_m, speed_m_s)
    start, count = np.array([0]), np.array([2])
    kink = (300.0, 6e-6, 1e-6, 1e-6)  # EA, ρA, atol, rtol: every kink matters
    tau = first_transition(x0, v0, p0, x1, v1, p1, start, count, 0.01, 0.02, *kink)
    if want is None:
        assert tau == 1.0
    else:
        assert abs(tau - want) <= FRACTION_TOLERANCE
    # off: never
    assert first_transition(x0, v0, p0, x1, v1, p1, start, count, 0.01, 0.5, *kink) == 1.0
    # a kink too small to matter (EA ten million times smaller): not located
    assert first_transition(x0, v0, p0, x1, v1, p1, start, count, 0.01, 0.02, 3e-5,
                            *kink[1:]) == 1.0


def test_event_location_gives_guard_a_its_strain_jump_bit_for_bit():
    # adaptive steps with event location take guard (a)'s strain change from the event
    # scan (the Hermite interpolant is the start and end state at τ = 0 and 1), so it
    # must equal the guard's own evaluation from the two states exactly: random
    # perturbed tethers of two layouts, element strains from slack to taut
    from esail_ros.integrator import gauss
    from esail_ros.integrator.events import transition_and_strain_jump

    rng = np.random.default_rng(13)
    start, count = np.array([0, 5]), np.array([5, 4])
    for _ in range(20):
        p0 = np.concatenate([np.cumsum(rng.uniform(5.0, 20.0, 5)),
                             np.cumsum(rng.uniform(5.0, 20.0, 4))])
        p1 = p0 + rng.normal(scale=1e-3, size=p0.size)
        x0 = np.stack([p0 + rng.normal(scale=0.02, size=p0.size),
                       rng.normal(scale=0.5, size=p0.size), np.zeros(p0.size)], axis=1)
        x1 = x0 + rng.normal(scale=0.01, size=x0.shape)
        v0, v1 = rng.normal(size=x0.shape), rng.normal(size=x0.shape)
        jump = transition_and_strain_jump(x0, v0, p0, x1, v1, p1, start, count, 0.01,
                                          0.02, 300.0, 6e-6, 1e-6, 1e-6)[1]
        assert jump > 0.0
        # the guard's answer on either side of it, from its own strains
        assert gauss._strain_jump_exceeded(x0, p0, x1, p1, start, count,
                                           np.nextafter(jump, 0.0))
        assert not gauss._strain_jump_exceeded(x0, p0, x1, p1, start, count, jump)


@pytest.mark.timeout(300)
def test_event_location_keeps_the_energy_of_snatching_tethers():
    # conservative Case E (nothing does work) with the remote units kicked along and
    # across their 100-m tethers (2-4 mm/s): the tethers go slack and snatch taut again.
    # Gauss collocation keeps the energy to O(h^4) while the motion is smooth; a step
    # across an element's kink (T = EA max(ε, 0)) breaks that. With the steps shortened
    # to the transitions the energy stays closer to its start than without.
    from esail_ros.model.outputs import energy_j
    from tests.model.test_guards import CONSERVATIVE

    def drift(**changes):
        params = load_parameter_file("E").replace(
            initial_length_m=100.0, end_time_s=30.0, step_control="adaptive",
            **CONSERVATIVE, **changes)
        sim = Simulation(params)
        st = sim.state
        for j in range(st.tether_count):
            st.v[st.nodes_of(j).stop - 1] += np.array([0.002, -0.004, 0.001]) * (1 + 0.3 * j)
        E0, worst, slack = energy_j(params, st), 0.0, 0
        while not sim.finished:
            sim.advance_periods(100)
            worst = max(worst, abs(energy_j(params, sim.state) / E0 - 1.0))
            slack += int(np.any(sim.tether_outputs().tension_hub_n == 0.0))
        assert sim.stop_reason == "end_time"
        return worst, sim.stats[0], slack

    located, st_on, slack = drift()
    plain, st_off, _ = drift(event_fraction_min=0.0)
    assert slack > 0  # the tethers did go slack
    assert st_on["events_located"] > 10 and st_off["events_located"] == 0
    assert located < 0.5 * plain, (located, plain)
