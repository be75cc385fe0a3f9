"""The Newton iteration of adaptive steps (issue #13, docs/model.md §7 and §18): the
predictor after a change of step size extrapolates the last step's stage polynomial, at
equal sizes it blends that with the linear extrapolation across two steps,
and an iteration stopped on its increment (`gauss.NEWTON_INCREMENT_TOLERANCE`) is
within that many error scales of the fully converged stage values."""

from __future__ import annotations

import numpy as np
import pytest

from esail_ros.integrator import gauss
from esail_ros.integrator.block_solve import factor, solve
from esail_ros.integrator.tableaux import gauss_legendre
from esail_ros.model.kernels import Controls, assemble
from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation


@pytest.mark.parametrize("stages", [1, 2, 3])
@pytest.mark.parametrize("ratio", [0.5, 1.0, 2.0, 0.3125])
def test_the_predictor_after_a_size_change_is_exact_for_the_stage_polynomial(stages,
                                                                              ratio):
    # stage values of a polynomial of degree s − 1 in time (what the collocation
    # polynomial of s stages is) extrapolate exactly to the next step's stage times
    c = gauss_legendre(stages).c
    rng = np.random.default_rng(stages)
    coef_a = rng.normal(size=(stages, 4, 3))  # a(t) = Σ_q coef[q] t^q, per node
    coef_h = rng.normal(size=(stages, 9))
    h_last, t_last = 0.01, 3.0

    def at(t):
        a = sum(coef_a[q] * t**q for q in range(stages))
        u = sum(coef_h[q] * t**q for q in range(stages))
        return a, u

    Ua_last = np.array([at(t_last + ci * h_last)[0] for ci in c])
    Uh_last = np.array([at(t_last + ci * h_last)[1] for ci in c])
    Ua, Uh = np.zeros_like(Ua_last), np.zeros_like(Uh_last)
    gauss._extrapolate_stages(c, ratio, Ua_last, Uh_last, Ua, Uh)
    t_next = t_last + h_last
    for j, cj in enumerate(c):
        want_a, want_h = at(t_next + cj * ratio * h_last)
        np.testing.assert_allclose(Ua[j], want_a, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(Uh[j], want_h, rtol=1e-9, atol=1e-9)


def _stage_values(f, c, t0, h):
    """Stage values (s, 4, 3) and (s, 9) of the per-component trajectory f(t) at the
    stage times t0 + c_i h of a step of size h."""
    return (np.array([f(t0 + ci * h, (4, 3)) for ci in c]),
            np.array([f(t0 + ci * h, (9,)) for ci in c]))


def _blend_predicted(f, c, t_last, h):
    """The blend predictor's stage values for the step after the one that began at
    t_last (the step before it began at t_last − h) on the trajectory f, and the exact
    ones: (Ua, Uh, want_a, want_h)."""
    Ua_before, Uh_before = _stage_values(f, c, t_last - h, h)
    Ua_last, Uh_last = _stage_values(f, c, t_last, h)
    Ua, Uh = np.zeros_like(Ua_last), np.zeros_like(Uh_last)
    gauss._blend_predictor(c, Ua_last, Uh_last, Ua_before, Uh_before, Ua, Uh)
    return (Ua, Uh) + _stage_values(f, c, t_last + h, h)


@pytest.mark.parametrize("stages", [2, 3])
@pytest.mark.parametrize("h", [0.01, 0.0025])
def test_the_blend_predictor_is_exact_for_stage_values_linear_in_time(stages, h):
    # both of its parts reproduce a linear trajectory: the stage polynomial (degree
    # s − 1 ≥ 1) and the linear extrapolation across two equal steps
    c = gauss_legendre(stages).c
    rng = np.random.default_rng(10 + stages)
    a0_a, a1_a = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    a0_h, a1_h = rng.normal(size=9), rng.normal(size=9)

    def f(t, shape):
        return a0_a + a1_a * t if shape == (4, 3) else a0_h + a1_h * t

    t_last = 7.0
    Ua, Uh, want_a, want_h = _blend_predicted(f, c, t_last, h)
    np.testing.assert_allclose(Ua, want_a, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Uh, want_h, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("h", [0.01, 0.005, 0.0025])
def test_the_blend_predictor_error_for_a_quadratic_is_second_order(h):
    # a(t) = q t²: the linear extrapolation 2a(t) − a(t − h) errs by −2 q h², the
    # stage polynomial of two stages (the line through c_1, c_2) at τ = 1 + c_j by
    # −q h² (τ − c_1)(τ − c_2); the predictor errs by the blend of the two, O(h²)
    c = gauss_legendre(2).c
    q_a = np.random.default_rng(3).normal(size=(4, 3))
    q_h = np.random.default_rng(4).normal(size=9)

    def f(t, shape):
        return (q_a if shape == (4, 3) else q_h) * t * t

    t_last = 2.0
    Ua, Uh, want_a, want_h = _blend_predicted(f, c, t_last, h)
    w = gauss.PREDICTOR_BLEND
    for j in range(2):
        tau = 1.0 + c[j]
        factor_j = -h * h * (w * (tau - c[0]) * (tau - c[1]) + (1.0 - w) * 2.0)
        np.testing.assert_allclose(Ua[j] - want_a[j], factor_j * q_a, rtol=1e-6,
                                   atol=1e-13)
        np.testing.assert_allclose(Uh[j] - want_h[j], factor_j * q_h, rtol=1e-6,
                                   atol=1e-13)


def _converged(sim, h):
    """Newton from the fork's current stage values to a residual of 1e-12 with a fresh
    Jacobian at each iteration (Python-level), in place."""
    st = gauss.kernel_state(sim.state)
    memory, work = sim._memory, sim._work
    controls = Controls(sim.last_thrust_n, sim.last_torque_body_nm)
    for _ in range(20):
        assemble(sim.setup, st, controls, sim.t_s, h, True, work.assembly)
        rms = gauss._rms(work.assembly.res_a, work.assembly.res_h, st.node_start,
                         st.node_count)
        if rms <= 1e-12:  # (the round-off floor is ~2e-13)
            return
        factor(work.assembly.jacobian, st.node_start, st.node_count, memory.factorization,
               work.solve)
        solve(work.assembly.res_a, work.assembly.res_h, st.node_start, st.node_count,
              memory.factorization, work.solve, work.du_a, work.du_h)
        for jt in range(len(st.node_start)):
            n1, n = st.node_start[jt], st.node_count[jt]
            st.Ua[:, n1 + 1:n1 + n] -= work.du_a[:, n1 + 1:n1 + n]
        st.Uh[:] -= work.du_h
    raise AssertionError(f"reference Newton did not converge (rms {rms:.1e})")


#: η‖Δ‖ estimates the iterate's remaining error (Hairer & Wanner IV.8); measured, the
#: largest true distance of 40 steps: Case E at 150 s 1.23e-6 (1.21e-6 with the code
#: before the blended predictor and the age-scaled first-iteration η), J at 150 s 2.5e-7
ESTIMATE_MARGIN = 2.0


@pytest.mark.timeout(300)
@pytest.mark.parametrize("case, start_s", [("E", 150.0), ("J", 150.0)])
def test_a_step_stopped_on_its_increment_is_within_the_tolerance(case, start_s):
    # taut tethers after the first divisions (before them, at a few seconds, the first
    # correction already meets the residual tolerance and no step stops on its
    # increment): most adaptive steps stop on the increment; each such step's stage
    # values lie within NEWTON_INCREMENT_TOLERANCE error scales of the converged ones,
    # up to the estimate's margin
    params = load_parameter_file(case).replace(step_control="adaptive", dt_max_s=0.01)
    sim = Simulation(params)
    sim.advance_periods(int(round(start_s / params.control_period_s)))
    h = 0.01
    stopped = 0
    for _ in range(40):
        fork = sim.fork()
        st = gauss.kernel_state(fork.state)
        controls = Controls(fork.last_thrust_n, fork.last_torque_body_nm)
        converged, iterations, rms = gauss._solve_stages(
            fork.setup, st, controls, fork.t_s, h, fork._memory, fork._work, gauss.new_stats())
        assert converged
        if rms < 0.0:  # stopped on the increment
            stopped += 1
            Ua, Uh = st.Ua.copy(), st.Uh.copy()
            _converged(fork, h)
            distance = gauss._increment_size(
                fork.setup.tableau.A, fork.setup.tableau.A2, Ua - st.Ua, Uh - st.Uh,
                st.p, st.node_start, st.node_count, fork.setup.step_control, h)
            assert distance <= ESTIMATE_MARGIN * gauss.NEWTON_INCREMENT_TOLERANCE, (
                iterations, distance, -rms)
        sim.advance_periods(1)
    assert stopped >= 20


@pytest.mark.timeout(300)
def test_steps_keep_stopping_on_their_first_increment():
    # The first iteration may stop on its increment with the last measured contraction
    # θ scaled by the Jacobian's age, for at most FIRST_ITERATION_STOPS_MAX steps in a
    # row; then a step measures θ again and the count restarts. Case E's taut tethers
    # need one correction a step, so in a stretch between divisions at most one step in
    # FIRST_ITERATION_STOPS_MAX + 1 evaluates the residual after its correction; each
    # division starts a new memory with no θ measured. Reproduces the defect of a
    # measuring step that passed the residual test after one correction, kept no θ and
    # left the count at its maximum: every later step evaluated that residual (measured,
    # 750 s: 64,304 of 75,000 steps) and no more stopped on their first increment.
    params = load_parameter_file("E").replace(step_control="adaptive", dt_max_s=0.01)
    sim = Simulation(params)
    sim.advance_periods(int(round(50.0 / params.control_period_s)))
    before = sim.stats.copy()
    divisions = sim.divisions
    sim.advance_periods(int(round(50.0 / params.control_period_s)))
    steps = int(sim.stats[0]["steps"] - before[0]["steps"])
    stops = int(sim.stats[0]["increment_stops"] - before[0]["increment_stops"])
    iterations = int(sim.stats[0]["newton_iterations"] - before[0]["newton_iterations"])
    assert iterations <= 1.1 * steps  # one correction a step (the premise)
    share = gauss.FIRST_ITERATION_STOPS_MAX / (gauss.FIRST_ITERATION_STOPS_MAX + 1.0)
    # less what the divisions cost: each restarts θ's measurement (a few steps)
    assert stops >= share * steps - 10 * (sim.divisions - divisions + 1), (stops, steps)
