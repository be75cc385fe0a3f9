"""The stepping kernels: Gauss–Legendre collocation solved by simplified Newton with the
exact Jacobian of esail_ros.model.kernels (docs/model.md §7), compiled.

`advance_steps` takes many steps of one size; `advance_periods` runs whole control
periods (continuous, sampled or no control, the commands computed in compiled code) and
returns to Python only at an event (a division, a wrap, a failed step, the end time) or
after the periods asked for. Both release the GIL.

A step is a transaction: the state arrays are written only when Newton has converged
(RMS residual ≤ tolerance after at least one correction). The Jacobian is evaluated at
the predicted stage values and its factorization reused over the iterations and over up
to `jacobian_reuse_steps` steps, across calls and control periods (`NewtonMemory` keeps
it); it is re-evaluated at the current iterate when an iteration contracts the residual
by less than JACOBIAN_REFRESH_RATIO, for the step after one that needed more than two
iterations, and whenever the step size changes. The predictor of a step's stage values
is the linear extrapolation of the two previous steps' values.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..control.pd import PDLaw, pd_control_torque
from ..control.thrust import FeedbackThrust, feedback_thrust_from_state
from ..model.dense import cross3, mtv3, mv3, sub3
from ..model.frames import rotation_b2g
from ..model.kernels import (
    STATUS_DIVIDE,
    STATUS_FAILED,
    STATUS_OK,
    STATUS_WRAP,
    Controls,
    KernelState,
    Workspace,
    allocate_workspace,
    assemble,
)
from .block_solve import (
    Factorization,
    SolveScratch,
    allocate_factorization,
    allocate_solve_scratch,
    factor,
    solve,
)

JACOBIAN_REFRESH_RATIO = 0.1  # refresh the Jacobian when rms_new > ratio * rms_old
DIVERGENCE_RATIO = 1e6  # give up when the residual grows this much over its start
STATUS_END = 4  # advance_periods: the end time was reached

#: Newton statistics, accumulated by the kernels (one record).
STEP_STATS = np.dtype([
    ("steps", np.int64),
    ("newton_iterations", np.int64),  # sum over steps
    ("newton_iterations_max", np.int64),
    ("residual_max", np.float64),  # largest accepted final RMS residual
    ("jacobian_evaluations", np.int64),
])


def new_stats() -> np.ndarray:
    """A zeroed STEP_STATS record (array of one)."""
    return np.zeros(1, dtype=STEP_STATS)


class NewtonMemory(NamedTuple):
    """What a step leaves for the next one, across calls: the factored Jacobian, its age
    and step size, and the stage values of the previous step (for the predictor).
    Evolving state: a fork of the simulation copies it."""

    factorization: Factorization
    jacobian_age: np.ndarray  # (1,) int64; ≥ reuse limit: evaluate before the next step
    jacobian_dt_s: np.ndarray  # (1,) step size of the factorization
    has_previous: np.ndarray  # (1,) bool: Ua_prev/Uh_prev hold the previous step's values
    Ua_prev: np.ndarray  # (s, Nn, 3)
    Uh_prev: np.ndarray  # (s, 9)


class StepWork(NamedTuple):
    """Scratch of a step (no content survives a call)."""

    assembly: Workspace
    solve: SolveScratch
    Ua_save: np.ndarray
    Uh_save: np.ndarray
    du_a: np.ndarray
    du_h: np.ndarray


def allocate_memory(stages: int, node_total: int, tether_count: int,
                    reuse_limit: int) -> NewtonMemory:
    """A NewtonMemory that forces a Jacobian evaluation at the next step."""
    return NewtonMemory(allocate_factorization(stages, node_total, tether_count),
                        np.full(1, reuse_limit, dtype=np.int64), np.zeros(1),
                        np.zeros(1, dtype=np.bool_), np.zeros((stages, node_total, 3)),
                        np.zeros((stages, 9)))


def copy_memory(memory: NewtonMemory) -> NewtonMemory:
    """An independent copy (for Simulation.fork)."""
    f = memory.factorization
    return NewtonMemory(Factorization(*(a.copy() for a in f)),
                        memory.jacobian_age.copy(), memory.jacobian_dt_s.copy(),
                        memory.has_previous.copy(), memory.Ua_prev.copy(),
                        memory.Uh_prev.copy())


def allocate_step_work(stages: int, node_total: int, tether_count: int) -> StepWork:
    s, Nn = stages, node_total
    return StepWork(allocate_workspace(s, Nn, tether_count), allocate_solve_scratch(s, Nn),
                    np.zeros((s, Nn, 3)), np.zeros((s, 9)), np.zeros((s, Nn, 3)),
                    np.zeros((s, 9)))


@njit(cache=True)
def _rms(res_a, res_h, node_start, node_count):
    """RMS of the stage residuals of the free nodes and the hub (raw units, as the
    paper: N, rad/s and N m mixed)."""
    s = res_a.shape[0]
    acc = 0.0
    count = 0
    for i in range(s):
        for jt in range(node_start.shape[0]):
            n1 = node_start[jt]
            for n in range(n1 + 1, n1 + node_count[jt]):
                for k in range(3):
                    acc += res_a[i, n, k] * res_a[i, n, k]
                    count += 1
        for k in range(9):
            acc += res_h[i, k] * res_h[i, k]
            count += 1
    return np.sqrt(acc / count)


@njit(cache=True)
def libration_exceeds(model, hub, x, node_start, node_count):
    """True if any tether's in-plane or out-of-plane libration exceeds model.wrap_rad."""
    R = rotation_b2g(hub[6:9])
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        nt = n1 + node_count[jt] - 1
        Ra = mv3(model.anchor_frames[jt], mtv3(R, sub3(x[nt], x[n1])))
        alpha = np.arctan2(Ra[1], Ra[0])
        rho = Ra[0] * np.cos(alpha) + Ra[1] * np.sin(alpha)
        beta = np.arctan2(Ra[2], rho)
        if abs(alpha) > model.wrap_rad or abs(beta) > model.wrap_rad:
            return True
    return False


@njit(cache=True)
def _refresh_jacobian(setup, state, controls, t, dt, memory, work, stats):
    assemble(setup, state, controls, t, dt, True, work.assembly)
    ok = factor(work.assembly.jacobian, state.node_start, state.node_count,
                memory.factorization, work.solve)
    stats[0].jacobian_evaluations += 1
    memory.jacobian_dt_s[0] = dt
    return ok


@njit(cache=True)
def _accept(tab, state, dt):
    """Zⁿ⁺¹ = Zⁿ + Δt Σ b_i K_i, and the moving nodes back on their anchors (C1)."""
    s = tab.A.shape[0]
    b, bA = tab.b, tab.bA
    Ua, Uh, hub, x, v = state.Ua, state.Uh, state.hub, state.x, state.v
    node_start, node_count = state.node_start, state.node_count
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        for n in range(n1 + 1, n1 + node_count[jt]):
            for k in range(3):
                dx = dt * v[n, k]
                dv = 0.0
                for i in range(s):
                    dx += dt * dt * bA[i] * Ua[i, n, k]
                    dv += dt * b[i] * Ua[i, n, k]
                x[n, k] += dx
                v[n, k] += dv
    for k in range(3):
        dX = dt * hub[3 + k]
        dV = 0.0
        dth = 0.0
        dom = 0.0
        for i in range(s):
            dX += dt * dt * bA[i] * Uh[i, k]
            dV += dt * b[i] * Uh[i, k]
            dth += dt * b[i] * Uh[i, 3 + k]
            dom += dt * b[i] * Uh[i, 6 + k]
        hub[k] += dX
        hub[3 + k] += dV
        hub[6 + k] += dth
        hub[9 + k] += dom


@njit(cache=True)
def _place_moving_nodes(model, state, dt):
    R = rotation_b2g(state.hub[6:9])
    om = state.hub[9:12]
    x, v, p, pdot, node_start = state.x, state.v, state.p, state.pdot, state.node_start
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        p[n1] += pdot[jt] * dt
        r = model.anchor_body_m[jt]
        x1 = mv3(R, r)
        v1 = mv3(R, cross3(om, r))
        for k in range(3):
            x[n1, k] = x1[k]
            v[n1, k] = v1[k]


@njit(cache=True, nogil=True)  # nogil: the lockstep node integrates ahead in a thread
def advance_steps(setup, state, controls, t, dt, n_steps, memory, work, stats):
    """Advance up to n_steps steps of size dt (s) from time t (s), in place.

    Returns (status, steps_done). Stops early after a step that makes a variable-length
    element reach L_max (STATUS_DIVIDE), after a step that wraps a tether
    (STATUS_WRAP), or before a step that Newton cannot solve (STATUS_FAILED, state
    untouched). stats (a STEP_STATS record array) accumulates.
    """
    tab = setup.tableau
    newton = setup.newton
    model = setup.model
    s = tab.A.shape[0]
    Nn = state.x.shape[0]
    Ua, Uh = state.Ua, state.Uh
    Ua_save, Uh_save = work.Ua_save, work.Uh_save
    Ua_prev, Uh_prev = memory.Ua_prev, memory.Uh_prev
    du_a, du_h = work.du_a, work.du_h
    node_start, node_count = state.node_start, state.node_count
    res_a, res_h = work.assembly.res_a, work.assembly.res_h
    factorization, scratch = memory.factorization, work.solve
    steps = 0
    for _step in range(n_steps):
        Ua_save[:] = Ua
        Uh_save[:] = Uh
        if memory.has_previous[0]:
            # predictor: linear extrapolation of the stage values of the last two steps
            for i in range(s):
                for n in range(Nn):
                    for k in range(3):
                        Ua[i, n, k] = 2.0 * Ua_save[i, n, k] - Ua_prev[i, n, k]
                for k in range(9):
                    Uh[i, k] = 2.0 * Uh_save[i, k] - Uh_prev[i, k]
        if memory.jacobian_age[0] >= newton.jacobian_reuse_steps or memory.jacobian_dt_s[0] != dt:
            _refresh_jacobian(setup, state, controls, t, dt, memory, work, stats)  # + residual
            memory.jacobian_age[0] = 0
        else:
            assemble(setup, state, controls, t, dt, False, work.assembly)
        memory.jacobian_age[0] += 1
        rms0 = _rms(res_a, res_h, node_start, node_count)
        rms_prev = rms0
        converged = False
        it = 0
        rms = rms0
        while it < newton.max_iterations:
            solve(res_a, res_h, node_start, node_count, factorization, scratch, du_a, du_h)
            for jt in range(node_start.shape[0]):
                n1 = node_start[jt]
                for n in range(n1 + 1, n1 + node_count[jt]):
                    for i in range(s):
                        for k in range(3):
                            Ua[i, n, k] -= du_a[i, n, k]
            for i in range(s):
                for k in range(9):
                    Uh[i, k] -= du_h[i, k]
            it += 1
            assemble(setup, state, controls, t, dt, False, work.assembly)
            rms = _rms(res_a, res_h, node_start, node_count)
            if rms <= newton.tolerance:
                converged = True
                break
            if not np.isfinite(rms) or rms > DIVERGENCE_RATIO * max(rms0, newton.tolerance):
                break
            refresh = rms > JACOBIAN_REFRESH_RATIO * rms_prev
            rms_prev = rms
            if refresh:
                _refresh_jacobian(setup, state, controls, t, dt, memory, work, stats)
                memory.jacobian_age[0] = 1
        if not converged:
            Ua[:] = Ua_save
            Uh[:] = Uh_save
            memory.jacobian_age[0] = newton.jacobian_reuse_steps  # fresh for a retry
            return STATUS_FAILED, steps
        memory.Ua_prev[:] = Ua_save
        memory.Uh_prev[:] = Uh_save
        memory.has_previous[0] = True
        if it > 2:
            memory.jacobian_age[0] = newton.jacobian_reuse_steps  # slow: fresh next step
        _accept(tab, state, dt)
        _place_moving_nodes(model, state, dt)
        t += dt
        steps += 1
        st = stats[0]
        st.steps += 1
        st.newton_iterations += it
        st.newton_iterations_max = max(st.newton_iterations_max, it)
        st.residual_max = max(st.residual_max, rms)
        if libration_exceeds(model, state.hub, state.x, state.node_start, state.node_count):
            return STATUS_WRAP, steps
        for jt in range(state.node_start.shape[0]):
            n1 = state.node_start[jt]
            if state.p[n1 + 1] - state.p[n1] >= model.division_length_m[jt]:
                return STATUS_DIVIDE, steps
    return STATUS_OK, steps


CONTROL_HELD = 0  # the caller's torque, held over each period (external, off)
CONTROL_SAMPLED = 1  # the sampled PD law at each period's start, held over the period
CONTROL_CONTINUOUS = 2  # the PD law inside the stage equations


class PeriodPlan(NamedTuple):
    """How advance_periods splits time: whole control periods of steps_per_period steps
    of dt_s, period k ending exactly at k · control_period_s; the run ends at
    end_time_s. With thrust_law.feedback the thrust is that law's, sampled at each
    period's start."""

    control_mode: int
    sampled_law: PDLaw
    thrust_law: FeedbackThrust
    steps_per_period: int
    dt_s: float
    control_period_s: float
    end_time_s: float


@njit(cache=True, nogil=True)
def advance_periods(setup, plan, state, thrust_n, jammed, t, period_index, n_periods,
                    memory, work, stats, period_stats):
    """Run up to n_periods whole control periods from time t (s), the end of period
    `period_index` (periods counted from 1). thrust_n (m,) is held; with the feedback
    thrust law it is overwritten at each period's start by the law's thrust (zero for
    the tethers `jammed`), so it holds the last period's on return.

    Returns (status, periods_done, steps_into_the_last_period, t, torque of the last
    period). status STATUS_OK: all periods done; STATUS_END: the end time reached;
    otherwise the advance_steps status of an event inside period periods_done + 1, after
    steps_into_the_last_period of its steps (the caller finishes that period).
    period_stats holds the statistics of the last period begun.
    """
    torque = np.zeros(3)
    for k in range(n_periods):
        if plan.control_mode == CONTROL_SAMPLED:
            torque = pd_control_torque(plan.sampled_law, t, state.hub[6:9], state.hub[9:12],
                                       state.hub[0:3])
        if plan.thrust_law.feedback:
            thrust_n[:] = feedback_thrust_from_state(
                plan.thrust_law, setup.model, state.hub, state.x, state.v, state.p,
                state.pdot, state.node_start, state.node_count, jammed)
        period_stats[0].steps = 0
        period_stats[0].newton_iterations = 0
        period_stats[0].newton_iterations_max = 0
        period_stats[0].residual_max = 0.0
        period_stats[0].jacobian_evaluations = 0
        status, done = advance_steps(setup, state, Controls(thrust_n, torque), t, plan.dt_s,
                                     plan.steps_per_period, memory, work, period_stats)
        add_stats(stats, period_stats)
        if status != STATUS_OK:
            return status, k, done, t + done * plan.dt_s, torque
        # land exactly on the period boundary (no accumulation of dt round-off)
        t = (period_index + k + 1) * plan.control_period_s
        if t >= plan.end_time_s - 0.5 * plan.dt_s:
            return STATUS_END, k + 1, 0, t, torque
    return STATUS_OK, n_periods, 0, t, torque


@njit(cache=True)
def add_stats(total, part):
    """Accumulate the STEP_STATS record `part` into `total`."""
    a = total[0]
    b = part[0]
    a.steps += b.steps
    a.newton_iterations += b.newton_iterations
    a.newton_iterations_max = max(a.newton_iterations_max, b.newton_iterations_max)
    a.residual_max = max(a.residual_max, b.residual_max)
    a.jacobian_evaluations += b.jacobian_evaluations


def kernel_state(state) -> KernelState:
    """The KernelState view of a tether.SystemState (same arrays, no copies)."""
    return KernelState(state.hub, state.x, state.v, state.p, state.pdot, state.node_start,
                       state.node_count, state.p1_initial, state.Ua, state.Uh)
