"""The stepping kernels: Gauss–Legendre collocation solved by simplified Newton with the
exact Jacobian of esail_ros.model.kernels (docs/model.md §7), compiled.

`advance_steps` takes many steps of one size; `advance_periods` runs whole control
periods (continuous, sampled or no control, the commands computed in compiled code) and
returns to Python only at an event (a division, a wrap, a failed step, the end time) or
after the periods asked for. Both release the GIL.

A step is a transaction: the state arrays are written only when Newton has converged
(RMS residual ≤ tolerance after at least one correction; fixed steps skip that check
where the residual predicted from the last measured contraction lies far below it,
RESIDUAL_CHECK_MARGIN), and a written step that fails
a guard against non-physical roots (strain jump, predictor–corrector distance, energy
of a conservative configuration: docs/model.md §18) is undone. The Jacobian is evaluated at
the predicted stage values and its factorization reused over the iterations and over up
to `jacobian_reuse_steps` steps, across calls and control periods (`NewtonMemory` keeps
it); it is re-evaluated at the current iterate when an iteration contracts the residual
by less than JACOBIAN_REFRESH_RATIO, for the step after one that needed more than two
iterations, and whenever the step size changes. The predictor of a step's stage values
is the linear extrapolation of the two previous steps' values (adaptive steps: after a
change of size, the last step's stage polynomial extrapolated; at equal sizes where the
tension law is smooth, a blend of the two, PREDICTOR_BLEND).

Adaptive steps also stop Newton on its increment (Hairer & Wanner, Solving ODEs II,
IV.8): when η‖Δ‖ ≤ NEWTON_INCREMENT_TOLERANCE error scales, θ the contraction of the
increments and η = θ/(1 − θ) (for the first iteration: the last measured η scaled by the
Jacobian's age), where the tension law is smooth over the step (`_tension_regime`;
docs/model.md §7).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..control.pd import PDLaw, pd_control_torque
from ..control.thrust import FeedbackThrust, feedback_thrust_from_state
from ..model.dense import copy1_into, copy2_into, copy3_into, cross3, mtv3_rows, mv3, mv3_rows, sub3
from ..model.frames import rotation_b2g_rows
from ..model.kernels import (
    STATUS_DIVIDE,
    STATUS_FAILED,
    STATUS_OK,
    STATUS_WRAP,
    Controls,
    KernelSetup,
    KernelState,
    Workspace,
    allocate_workspace,
    assemble,
    borrowed,
    element_strain,
    system_energy_j,
)
from .block_solve import (
    Factorization,
    SolveScratch,
    allocate_factorization,
    allocate_solve_scratch,
    factor,
    solve,
)
from .events import transition_and_strain_jump
from .sampling import sample_outputs

JACOBIAN_REFRESH_RATIO = 0.1  # refresh the Jacobian when rms_new > ratio * rms_old
#: adaptive steps: the Newton iteration also stops when its estimated remaining error
#: η‖Δ‖ is at most this many error scales (‖·‖ the position effect of the increment Δ
#: in units of atol_m + rtol · L, as the error estimate; η = θ/(1 − θ), θ the
#: contraction; Hairer & Wanner IV.8, RADAU5's test). Far below RADAU5's √rtol: the
#: iteration error has one sign step after step and adds up over the ~1e5 steps of a
#: run (measured, Case J at 1e-3: tether 1's libration 3.6e-4° off the fine reference,
#: 917 steps rejected by the estimate; at the residual test alone 5.4e-5°)
NEWTON_INCREMENT_TOLERANCE = 1e-6
#: The first iteration's η: θ grows with the Jacobian's age (measured, Cases E and J
#: at 0.01 s: θ ≈ 4e-4 to 5e-4 per step since the factorization), so the last measured
#: η is scaled by the steps since the factorization, now over then (docs/model.md §7).
#: After this many steps in a row stopped on their first increment, a step measures θ
#: again before the next may stop on its first: from its second increment, which a
#: step whose residual test passes after one correction solves for the measurement
#: alone (docs/model.md §7).
FIRST_ITERATION_STOPS_MAX = 4
#: adaptive steps of equal size where the tension law is smooth: the predictor is this
#: share of the last step's stage polynomial extrapolated, the rest the linear
#: extrapolation of the last two steps (measured: the blend that leaves the smallest
#: first increment in Cases E and J, docs/step_control.md)
PREDICTOR_BLEND = 0.3
DIVERGENCE_RATIO = 1e6  # give up when the residual grows this much over its start
#: fixed steps: an iteration's residual check (a residual evaluation) is skipped when the
#: residual predicted for its iterate, κ̂ times the residual its correction came from, is
#: at most this share of newton_tolerance (κ̂: the last measured contraction
#: rms_k / rms_(k−1) of the Jacobian in use, scaled by its age, `_predicted_residual`)
RESIDUAL_CHECK_MARGIN = 0.1
#: fixed steps: after this many skipped checks in a row a step checks (and measures κ)
RESIDUAL_CHECK_SKIPS_MAX = 4
STATUS_END = 4  # advance_periods: the end time was reached
#: an element "reached" L_max within this (m): adaptive steps land on the division time,
#: where the reeled length is L_max up to rounding
DIVISION_TOLERANCE_M = 1e-9
#: libration_exceeds answers without arctangents inside a cone of half-angle
#: atan(1/2) = 0.4636 rad about the anchor's X' axis, for wrap angles at least this
LIBRATION_CONE_RAD = 0.47

#: assemble's want_jac as a run-time bool: a constant True/False would be typed as a
#: literal and compile assemble twice, once per value (numba specialises on literals)
WITH_JACOBIAN = np.bool_(True)
RESIDUAL_ONLY = np.bool_(False)

#: Newton statistics, accumulated by the kernels (one record).
STEP_STATS = np.dtype([
    ("steps", np.int64),
    ("newton_iterations", np.int64),  # sum over steps
    ("newton_iterations_max", np.int64),
    ("residual_max", np.float64),  # largest accepted final RMS residual (where evaluated)
    ("jacobian_evaluations", np.int64),
    ("steps_rejected", np.int64),  # adaptive steps and guard failures redone smaller
    ("dt_smallest_s", np.float64),  # smallest accepted step (0: none yet)
    ("error_max", np.float64),  # largest accepted scaled error estimate (adaptive)
    # steps rejected, by reason (fixed steps: each one is redone as two halves)
    ("rejected_newton", np.int64),  # Newton did not converge
    ("rejected_error", np.int64),  # adaptive: the error estimate exceeded 1
    ("rejected_strain", np.int64),  # guard (a): strain jump
    ("rejected_predictor", np.int64),  # guard (b): predictor–corrector distance
    ("rejected_energy", np.int64),  # guard (c): energy of a conservative configuration
    # the largest values the guards (b) and (c) saw in accepted steps, in units of their
    # bounds' scales (predictor_distance_max, energy_jump_max)
    ("predictor_distance_max", np.float64),
    ("energy_change_max", np.float64),
    # adaptive: steps shortened to end on a slack–taut transition found inside them
    # (each costs the step that found it, solved and thrown away)
    ("events_located", np.int64),
    # adaptive: the largest estimated iteration error η‖Δ‖ (error scales) of a step
    # whose Newton iteration stopped on its increment (NEWTON_INCREMENT_TOLERANCE)
    ("newton_increment_max", np.float64),
    # adaptive: steps whose Newton iteration stopped on its increment (the others
    # stopped on the residual test)
    ("increment_stops", np.int64),
    # fixed steps: iterations accepted without their residual check (RESIDUAL_CHECK_*),
    # and the largest residual, in units of newton_tolerance, of the checks made where
    # the prediction allowed the skip (the one in RESIDUAL_CHECK_SKIPS_MAX + 1 that
    # checks): ≤ 1 means every such check passed, i.e. a skip there was harmless
    ("residual_checks_skipped", np.int64),
    ("residual_check_max", np.float64),
])

#: Why a step failed (NewtonMemory.fail_reason), for the stop reason's detail.
FAIL_NONE = 0
FAIL_NEWTON = 1  # the stage equations did not converge
FAIL_STRAIN_JUMP = 2  # guard: an element's strain jumped more than strain_jump_max
FAIL_MIN_STEP = 3  # adaptive: the step needed is below dt_min_s
FAIL_PREDICTOR = 4  # guard: the converged stages lie far from the predictor (another root)
FAIL_ENERGY = 5  # guard: the energy of a conservative configuration jumped
FAIL_REASONS = ("", "Newton did not converge",
                "an element's strain jumped beyond strain_jump_max in one step",
                "the error estimate needs a step below dt_min_s",
                "the converged stage positions lie beyond predictor_distance_max from the "
                "predictor (a jump to another root)",
                "the energy of the conservative configuration changed beyond "
                "energy_jump_max in one step")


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
    previous_dt_s: np.ndarray  # (1,) size of the previous step (the predictor needs equal)
    dt_next_s: np.ndarray  # (1,) adaptive: the step the error estimate proposes (0: dt_max)
    fail_reason: np.ndarray  # (1,) int64 FAIL_* of the last failed step
    start_factorization: Factorization  # the mass matrix (equations at τ = 0), 1 stage
    start_age: np.ndarray  # (1,) int64 steps since start_factorization was evaluated
    #: adaptive: η = θ/(1 − θ) of the last Newton iteration (θ its contraction of the
    #: increments), for the increment test of the next step's first iteration; ≥ 1:
    #: none measured since the tension regime last changed (the next step measures θ)
    contraction: np.ndarray  # (1,)
    #: adaptive: the Jacobian's age (jacobian_age, ≥ 2) when `contraction` was measured
    contraction_age: np.ndarray  # (1,)
    #: adaptive: steps in a row that stopped on their first increment
    first_iteration_stops: np.ndarray  # (1,) int64
    #: adaptive: which elements (n → n + 1, at n) were taut at the start of the step at
    #: whose predictor the factorization was evaluated, and whether none was about to
    #: change (`_tension_regime`); the increment test needs the same regime
    jacobian_taut: np.ndarray  # (Nn,) bool
    jacobian_regime_ok: np.ndarray  # (1,) bool
    #: adaptive: steps in a row that skipped the error estimate, and the last estimate
    #: made (inf when it was not made at the largest step); see ESTIMATE_SKIP_ERROR
    estimate_skips: np.ndarray  # (1,) int64
    error_last: np.ndarray  # (1,)
    #: fixed steps: the residual contraction κ = rms_k / rms_(k−1) last measured and the
    #: Jacobian's age then (≥ 2; 0: none yet), for `_predicted_residual`
    residual_contraction: np.ndarray  # (2,)
    #: fixed steps: residual checks skipped in a row (RESIDUAL_CHECK_SKIPS_MAX)
    residual_checks_skipped: np.ndarray  # (1,) int64


class StepWork(NamedTuple):
    """Scratch of a step (no content survives a call)."""

    assembly: Workspace
    solve: SolveScratch
    Ua_save: np.ndarray
    Uh_save: np.ndarray
    du_a: np.ndarray
    du_h: np.ndarray
    start_assembly: Workspace  # one stage: the equations at the step start
    start_solve: SolveScratch
    Ua0: np.ndarray  # (1, Nn, 3) the stage polynomial's acceleration at τ = 0
    Uh0: np.ndarray  # (1, 9)
    defect_a: np.ndarray  # (1, Nn, 3) M⁻¹ R₀: its acceleration defect
    defect_h: np.ndarray  # (1, 9)
    x_save: np.ndarray  # the state before a step, to undo it when a guard fails
    v_save: np.ndarray
    p_save: np.ndarray
    hub_save: np.ndarray
    Ua_pred: np.ndarray  # (s, Nn, 3) the predictor of the step's stage accelerations
    taut: np.ndarray  # (Nn,) bool: element n → n + 1 taut at the step's start


def allocate_memory(stages: int, node_total: int, tether_count: int,
                    reuse_limit: int) -> NewtonMemory:
    """A NewtonMemory that forces a Jacobian evaluation at the next step."""
    return NewtonMemory(allocate_factorization(stages, node_total, tether_count),
                        np.full(1, reuse_limit, dtype=np.int64), np.zeros(1),
                        np.zeros(1, dtype=np.bool_), np.zeros((stages, node_total, 3)),
                        np.zeros((stages, 9)), np.zeros(1), np.zeros(1),
                        np.zeros(1, dtype=np.int64),
                        allocate_factorization(1, node_total, tether_count),
                        np.full(1, reuse_limit, dtype=np.int64), np.ones(1),
                        np.full(1, 2.0), np.zeros(1, dtype=np.int64),
                        np.zeros(node_total, dtype=np.bool_), np.zeros(1, dtype=np.bool_),
                        np.zeros(1, dtype=np.int64), np.full(1, np.inf), np.zeros(2),
                        np.zeros(1, dtype=np.int64))


def copy_memory(memory: NewtonMemory, into: NewtonMemory | None = None) -> NewtonMemory:
    """An independent copy (for Simulation.fork). ``into``: a NewtonMemory of the same
    simulation whose arrays take the copy when its node layout is the same (then it is
    returned): keeping the same object keeps its binding in `integrator.held`
    (`HeldBinder` binds the setup, memory and work by identity; a new object costs a new
    binding). Both come from `allocate_memory` or `copy_memory` of one simulation, so the
    node count decides."""
    if into is None or into.Ua_prev.shape != memory.Ua_prev.shape:
        return NewtonMemory(*(Factorization(*(a.copy() for a in value))
                              if isinstance(value, Factorization) else value.copy()
                              for value in memory))
    for value, target in zip(memory, into, strict=True):
        if isinstance(value, Factorization):
            for a, b in zip(value, target, strict=True):
                np.copyto(b, a)
        else:
            np.copyto(target, value)
    return into


def allocate_step_work(stages: int, node_total: int, tether_count: int) -> StepWork:
    s, Nn = stages, node_total
    z = np.zeros
    return StepWork(allocate_workspace(s, Nn, tether_count), allocate_solve_scratch(s, Nn),
                    z((s, Nn, 3)), z((s, 9)), z((s, Nn, 3)), z((s, 9)),
                    allocate_workspace(1, Nn, tether_count), allocate_solve_scratch(1, Nn),
                    z((1, Nn, 3)), z((1, 9)), z((1, Nn, 3)), z((1, 9)),
                    z((Nn, 3)), z((Nn, 3)), z(Nn), z(12), z((s, Nn, 3)),
                    np.zeros(Nn, dtype=np.bool_))


@njit(cache=True, error_model="numpy")  # IEEE division, no zero test (kernels.assemble)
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
    R = rotation_b2g_rows(hub[6:9])  # tuples: no allocation
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        nt = n1 + node_count[jt] - 1
        Ra = mv3(model.anchor_frames[jt], mtv3_rows(R, sub3(x[nt], x[n1])))
        # a tether inside the cone |Ra₁|, |Ra₂| ≤ Ra₀ / 2 has both angles below
        # atan(1/2) < 0.47 rad (ρ ≥ Ra₀): the same answer without the arctangents,
        # which are a per-step cost of every tether
        if (model.wrap_rad >= LIBRATION_CONE_RAD and Ra[0] > 0.0
                and 2.0 * abs(Ra[1]) <= Ra[0] and 2.0 * abs(Ra[2]) <= Ra[0]):
            continue
        alpha = np.arctan2(Ra[1], Ra[0])
        rho = Ra[0] * np.cos(alpha) + Ra[1] * np.sin(alpha)
        beta = np.arctan2(Ra[2], rho)
        if abs(alpha) > model.wrap_rad or abs(beta) > model.wrap_rad:
            return True
    return False


@njit(cache=True, inline="always")
def _refresh_jacobian(setup, state, controls, t, dt, memory, work, stats):
    assemble(setup, state, controls, t, dt, WITH_JACOBIAN, work.assembly)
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
    R = rotation_b2g_rows(state.hub[6:9])  # tuples: no allocation
    om = state.hub[9:12]
    x, v, p, pdot, node_start = state.x, state.v, state.p, state.pdot, state.node_start
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        p[n1] += pdot[jt] * dt
        r = model.anchor_body_m[jt]
        x1 = mv3_rows(R, r)
        v1 = mv3_rows(R, cross3(om, r))
        for k in range(3):
            x[n1, k] = x1[k]
            v[n1, k] = v1[k]


@njit(cache=True, inline="always")
def _same_step(a, b):
    """Steps equal up to round-off (an adaptive interval's length is a difference of
    times)."""
    return abs(a - b) <= 1e-9 * abs(b)


@njit(cache=True, inline="always")
def _extrapolate_stages(c, ratio, Ua_last, Uh_last, Ua, Uh):
    """Ua, Uh at τ = 1 + ratio · c_j of the polynomial through (c_i, Ua_last[i]):
    the stage predictor after a change of step size (ratio = new / last step).
    Element by element: an array expression (w * Ua_last[i]) would allocate a temporary
    at each term (measured: 8 allocations a step, s = 2)."""
    s = c.shape[0]
    Nn = Ua.shape[1]
    for j in range(s):
        tau = 1.0 + ratio * c[j]
        for n in range(Nn):
            for k in range(3):
                Ua[j, n, k] = 0.0
        for k in range(9):
            Uh[j, k] = 0.0
        for i in range(s):
            w = 1.0
            for m in range(s):
                if m != i:
                    w *= (tau - c[m]) / (c[i] - c[m])
            for n in range(Nn):
                for k in range(3):
                    Ua[j, n, k] += w * Ua_last[i, n, k]
            for k in range(9):
                Uh[j, k] += w * Uh_last[i, k]


@njit(cache=True, inline="always")
def _blend_predictor(c, Ua_last, Uh_last, Ua_before, Uh_before, Ua, Uh):
    """The predictor of adaptive steps of equal size where the tension law is smooth:
    PREDICTOR_BLEND of the last step's stage polynomial extrapolated (from its stage
    values Ua_last at c) plus the rest of the linear extrapolation across the last two
    steps (Ua_before the stage values of the step before), into Ua, Uh. Both parts are
    exact for stage values linear in time when s ≥ 2; their errors, dominated by the
    light first free node's unresolved axial oscillation, partly cancel (docs/model.md
    §7)."""
    _extrapolate_stages(c, 1.0, Ua_last, Uh_last, Ua, Uh)
    s, Nn = Ua.shape[0], Ua.shape[1]
    for i in range(s):
        for n in range(Nn):
            for k in range(3):
                Ua[i, n, k] = (PREDICTOR_BLEND * Ua[i, n, k] + (1.0 - PREDICTOR_BLEND)
                               * (2.0 * Ua_last[i, n, k] - Ua_before[i, n, k]))
        for k in range(9):
            Uh[i, k] = (PREDICTOR_BLEND * Uh[i, k] + (1.0 - PREDICTOR_BLEND)
                        * (2.0 * Uh_last[i, k] - Uh_before[i, k]))


#: an element is "about to change" between taut and slack when its strain, extrapolated
#: linearly over this many steps, changes sign
REGIME_HORIZON_STEPS = 2.0


@njit(cache=True, error_model="numpy")  # IEEE division, no zero test (kernels.assemble)
def _tension_regime(x, v, p, pdot, node_start, node_count, dt, taut):
    """Each element's state at the start of a step, taut (ε > 0) or slack, into taut
    (element n → n + 1 at n); True if none is about to change: ε + REGIME_HORIZON_STEPS ·
    dt · ε̇ has the sign of ε (ε̇ from the node velocities and, for the variable-length
    element, the reel rate)."""
    smooth = True
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        for n in range(n1, n1 + node_count[jt] - 1):
            length_p = p[n + 1] - p[n]
            eps, length, e0, e1, e2 = element_strain(x[n, 0], x[n, 1], x[n, 2], x[n + 1, 0],
                                                     x[n + 1, 1], x[n + 1, 2], length_p)
            length_rate = (e0 * (v[n + 1, 0] - v[n, 0]) + e1 * (v[n + 1, 1] - v[n, 1])
                           + e2 * (v[n + 1, 2] - v[n, 2]))
            length_p_rate = -pdot[jt] if n == n1 else 0.0
            rate = (length_rate - (1.0 + eps) * length_p_rate) / length_p
            is_taut = eps > 0.0
            taut[n] = is_taut
            if (eps + REGIME_HORIZON_STEPS * dt * rate > 0.0) != is_taut:
                smooth = False
    return smooth


@njit(cache=True, inline="always")
def _same_regime(taut, taut_then, node_start, node_count):
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        for n in range(n1, n1 + node_count[jt] - 1):
            if taut[n] != taut_then[n]:
                return False
    return True


@njit(cache=True, inline="always")
def _largest_node_shift(A2, a, a_ref, has_ref, p, node_start, node_count, atol_m, rtol,
                        dt):
    """The largest change of a free node's stage position that the stage accelerations
    a (less a_ref, if has_ref) make, Δx_i = Δt² Σ_k (A²)_ik (a_k − a_ref,k), over
    atol_m + rtol · L_j (L_j tether j's deployed length from p); and the longest L_j.
    The one measure of the Newton increment test and of guard (b)."""
    s = A2.shape[0]
    h2 = dt * dt
    dmax = 0.0
    deployed_max = 0.0
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        last = n1 + node_count[jt] - 1
        deployed = p[last] - p[n1]
        deployed_max = max(deployed_max, deployed)
        scale = atol_m + rtol * deployed
        for n in range(n1 + 1, last + 1):
            for i in range(s):
                d0 = 0.0
                d1 = 0.0
                d2 = 0.0
                for k in range(s):
                    w = h2 * A2[i, k]
                    if has_ref:
                        d0 += w * (a[k, n, 0] - a_ref[k, n, 0])
                        d1 += w * (a[k, n, 1] - a_ref[k, n, 1])
                        d2 += w * (a[k, n, 2] - a_ref[k, n, 2])
                    else:
                        d0 += w * a[k, n, 0]
                        d1 += w * a[k, n, 1]
                        d2 += w * a[k, n, 2]
                dmax = max(dmax, np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / scale)
    return dmax, deployed_max


@njit(cache=True, error_model="numpy")  # IEEE division, no zero test (kernels.assemble)
def _increment_size(A, A2, du_a, du_h, p, node_start, node_count, sc, dt):
    """The size of a Newton increment (du_a, du_h) in error scales, like the error
    estimate's: the largest change of a stage position it makes, Δx_i = Δt² Σ_k (A²)_ik
    Δa_k, over atol_m + rtol · L_j (nodes of tether j; the hub's position against the
    longest tether), and of the hub's stage attitude, Δt Σ_k A_ik ΔΘ̇_k +
    Δt² Σ_k (A²)_ik Δω̇_k, over atol_rad."""
    s = A.shape[0]
    h2 = dt * dt
    size, deployed_max = _largest_node_shift(A2, du_a, du_a, False, p, node_start,
                                             node_count, sc.atol_m, sc.rtol, dt)
    scale_hub = sc.atol_m + sc.rtol * deployed_max
    for i in range(s):
        x0 = 0.0
        x1 = 0.0
        x2 = 0.0
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        for k in range(s):
            w2 = h2 * A2[i, k]
            w1 = dt * A[i, k]
            x0 += w2 * du_h[k, 0]
            x1 += w2 * du_h[k, 1]
            x2 += w2 * du_h[k, 2]
            a0 += w1 * du_h[k, 3] + w2 * du_h[k, 6]
            a1 += w1 * du_h[k, 4] + w2 * du_h[k, 7]
            a2 += w1 * du_h[k, 5] + w2 * du_h[k, 8]
        size = max(size, np.sqrt(x0 * x0 + x1 * x1 + x2 * x2) / scale_hub,
                   np.sqrt(a0 * a0 + a1 * a1 + a2 * a2) / sc.atol_rad)
    return size


@njit(cache=True, inline="always")
def _keep_contraction(memory, eta):
    """Keep η measured in a step (from its second increment) with the Jacobian's age,
    for the first-iteration test of the next steps, which may then stop on their first
    increment again (the count of such stops restarts); not at the factorization's own
    step (age 1), where θ is that of Newton with a fresh Jacobian."""
    if memory.jacobian_age[0] >= 2:
        memory.contraction[0] = eta
        memory.contraction_age[0] = memory.jacobian_age[0]
        memory.first_iteration_stops[0] = 0


@njit(cache=True, inline="always")
def _predicted_residual(memory, rms_from):
    """Fixed steps: the RMS residual expected after a correction computed from a residual
    of RMS rms_from, κ_m (a − 1)/(a_m − 1) · rms_from, with κ_m the contraction last
    measured (at the Jacobian's age a_m) and a the age now: the mismatch J − J̃ of
    simplified Newton, hence κ, grows with the steps since the factorization, as θ
    does (docs/model.md §7). inf with a Jacobian evaluated in this step (age 1: there
    the contraction is Newton's, quadratic, not this model's) or none measured."""
    age = memory.jacobian_age[0]
    kappa, age_m = memory.residual_contraction[0], memory.residual_contraction[1]
    if age < 2 or age_m < 2.0:
        return np.inf
    return kappa * (age - 1.0) / (age_m - 1.0) * rms_from


@njit(cache=True, inline="always")
def _keep_residual_contraction(memory, rms, rms_from, tolerance, stats):
    """Fixed steps, after a residual check: κ = rms / rms_from measured with a Jacobian
    from an earlier step (age ≥ 2), for `_predicted_residual`; where the prediction
    allowed the skip, rms / tolerance into stats.residual_check_max (the sample that
    tests the skips). Restarts the count of skips in a row."""
    if _predicted_residual(memory, rms_from) <= RESIDUAL_CHECK_MARGIN * tolerance:
        st = stats[0]
        st.residual_check_max = max(st.residual_check_max, rms / tolerance)
    if memory.jacobian_age[0] >= 2 and rms_from > 0.0:
        memory.residual_contraction[0] = rms / rms_from
        memory.residual_contraction[1] = memory.jacobian_age[0]
    memory.residual_checks_skipped[0] = 0


# inlined: a call passes every array of its records as separate arguments, ~150 arrays
# here (measured, perf on Case E at dt 0.0005 s: 1.6 µs a step in advance_steps, 13 %)
@njit(cache=True, inline="always")
def _solve_stages(setup, state, controls, t, dt, memory, work, stats):
    """Predict and solve one step's stage equations by simplified Newton.

    Returns (converged, iterations, final RMS residual, or minus the estimated
    iteration error η‖Δ‖ when an adaptive step stopped on its increment, or the
    predicted residual when a fixed step skipped its check, RESIDUAL_CHECK_MARGIN). The stage
    values before the step are kept in work.Ua_save/Uh_save; on failure they are
    restored.
    """
    newton = setup.newton
    s = setup.tableau.A.shape[0]
    Nn = state.x.shape[0]
    Ua, Uh = state.Ua, state.Uh
    Ua_save, Uh_save = work.Ua_save, work.Uh_save
    Ua_prev, Uh_prev = memory.Ua_prev, memory.Uh_prev
    du_a, du_h = work.du_a, work.du_h
    node_start, node_count = state.node_start, state.node_count
    res_a, res_h = work.assembly.res_a, work.assembly.res_h
    factorization, scratch = memory.factorization, work.solve
    copy3_into(Ua_save, Ua)
    copy2_into(Uh_save, Uh)
    adaptive = setup.step_control.adaptive
    # the tension regime of the step (a function of the start state): where it is smooth
    # the predictor may extrapolate the last step's stage polynomial, and Newton may stop
    # on its increment
    smooth = False
    if adaptive:
        smooth = _tension_regime(state.x, state.v, state.p, state.pdot, node_start,
                                 node_count, dt, work.taut)
    if (smooth and memory.has_previous[0]
            and _same_step(memory.previous_dt_s[0], dt)):
        # adaptive, equal steps, smooth: the blend of the stage polynomial and the
        # linear extrapolation (_blend_predictor)
        _blend_predictor(setup.tableau.c, Ua_save, Uh_save, Ua_prev, Uh_prev, Ua, Uh)
    elif memory.has_previous[0] and (not adaptive
                                     or _same_step(memory.previous_dt_s[0], dt)):
        # predictor: linear extrapolation of the stage values of the last two steps (of
        # equal size when adaptive; fixed steps keep it across a halving, as before)
        for i in range(s):
            for n in range(Nn):
                for k in range(3):
                    Ua[i, n, k] = 2.0 * Ua_save[i, n, k] - Ua_prev[i, n, k]
            for k in range(9):
                Uh[i, k] = 2.0 * Uh_save[i, k] - Uh_prev[i, k]
    elif adaptive and memory.has_previous[0]:
        # after a change of size (adaptive): the last step's stage polynomial (the
        # Lagrange interpolant of its stage values at c), extrapolated to this step's
        # stage times t + c_j dt, i.e. τ = 1 + c_j dt / dt_prev of the last step
        _extrapolate_stages(setup.tableau.c, dt / memory.previous_dt_s[0], Ua_save,
                            Uh_save, Ua, Uh)
    if setup.step_control.guards and setup.step_control.predictor_distance_max > 0.0:
        copy3_into(work.Ua_pred, Ua)  # for the predictor–corrector guard
    # adaptive: the increment test only where the tension law is smooth over the step,
    # every element as taut or slack as at the factorization's step and none about to
    # change (a Jacobian with the stiffness of an element that the iterate has slack
    # makes the increments small while the iterate is not converged: measured, Case J's
    # snatches)
    increment_test = smooth
    if (memory.jacobian_age[0] >= newton.jacobian_reuse_steps
            or not _same_step(memory.jacobian_dt_s[0], dt)):
        _refresh_jacobian(setup, state, controls, t, dt, memory, work, stats)  # + residual
        memory.jacobian_age[0] = 0
        if adaptive:
            memory.jacobian_taut[:] = work.taut
            memory.jacobian_regime_ok[0] = increment_test
    else:
        assemble(setup, state, controls, t, dt, RESIDUAL_ONLY, work.assembly)
    memory.jacobian_age[0] += 1
    rms0 = _rms(res_a, res_h, node_start, node_count)
    rms_prev = rms0
    it = 0
    rms = rms0
    if increment_test:
        increment_test = memory.jacobian_regime_ok[0] and _same_regime(
            work.taut, memory.jacobian_taut, node_start, node_count)
    if adaptive and not increment_test:
        memory.contraction[0] = 1.0  # measure θ again before a first-iteration stop
        memory.contraction_age[0] = 2.0
    eta = 1.0
    size_prev = 0.0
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
        if increment_test:
            # the increment test: the remaining error of the iterate is about
            # η‖Δ‖, the contraction θ measured from the second iteration on and, for
            # the first, the last measured one scaled by the Jacobian's age
            size = _increment_size(setup.tableau.A, setup.tableau.A2, du_a, du_h,
                                   state.p, node_start, node_count, setup.step_control, dt)
            if it == 1:
                if memory.first_iteration_stops[0] >= FIRST_ITERATION_STOPS_MAX:
                    eta = np.inf  # measure θ in this step
                else:
                    # θ ∝ the steps since the factorization (≥ 1: a fresh one's θ is
                    # quadratic in the increment, not measured by this model)
                    eta = (memory.contraction[0] * max(memory.jacobian_age[0] - 1.0, 1.0)
                           / (memory.contraction_age[0] - 1.0))
            elif size < size_prev:
                theta = size / size_prev
                eta = theta / (1.0 - theta)
            else:
                eta = np.inf
            size_prev = size
            if eta * size <= NEWTON_INCREMENT_TOLERANCE:  # also rejects NaN
                if it == 1:
                    memory.first_iteration_stops[0] += 1
                else:
                    _keep_contraction(memory, eta)
                return True, it, -eta * size  # < 0: stopped on the increment
        if not adaptive and memory.residual_checks_skipped[0] < RESIDUAL_CHECK_SKIPS_MAX:
            predicted = _predicted_residual(memory, rms_prev)
            if predicted <= RESIDUAL_CHECK_MARGIN * newton.tolerance:
                # fixed steps: the check would pass with a margin; accepted unchecked
                # (the same iterate as with the check wherever the prediction holds),
                # the predicted residual reported as the step's
                memory.residual_checks_skipped[0] += 1
                stats[0].residual_checks_skipped += 1
                return True, it, predicted
        assemble(setup, state, controls, t, dt, RESIDUAL_ONLY, work.assembly)
        rms = _rms(res_a, res_h, node_start, node_count)
        if not adaptive:
            _keep_residual_contraction(memory, rms, rms_prev, newton.tolerance, stats)
        if rms <= newton.tolerance:
            if increment_test and it > 1 and np.isfinite(eta):
                _keep_contraction(memory, eta)
            elif (increment_test and it == 1 and memory.jacobian_age[0] >= 2
                  and (memory.first_iteration_stops[0] >= FIRST_ITERATION_STOPS_MAX
                       or memory.contraction[0] >= 1.0)):
                # θ is due to be measured and one correction sufficed: its second
                # increment, from the residual just evaluated, measures it (solved for
                # that alone, not applied; Hairer & Wanner IV.8 measure θ from two
                # successive increments). Without it no θ is kept, the counter stays
                # at its maximum, and every later step evaluates this residual
                # (measured, Case E: 64,304 of 75,000 steps)
                solve(res_a, res_h, node_start, node_count, factorization, scratch,
                      du_a, du_h)
                size = _increment_size(setup.tableau.A, setup.tableau.A2, du_a, du_h,
                                       state.p, node_start, node_count,
                                       setup.step_control, dt)
                if size < size_prev:
                    theta = size / size_prev
                    _keep_contraction(memory, theta / (1.0 - theta))
            return True, it, rms
        if not np.isfinite(rms) or rms > DIVERGENCE_RATIO * max(rms0, newton.tolerance):
            break
        refresh = rms > JACOBIAN_REFRESH_RATIO * rms_prev
        rms_prev = rms
        if refresh:
            _refresh_jacobian(setup, state, controls, t, dt, memory, work, stats)
            memory.jacobian_age[0] = 1
            memory.jacobian_regime_ok[0] = False  # evaluated at an iterate, not checked
    _reject_stages(setup, memory, work, state)
    return False, it, rms


@njit(cache=True, inline="always")
def _reject_stages(setup, memory, work, state):
    """Back to the stage values before the step; a fresh Jacobian for the retry."""
    state.Ua[:] = work.Ua_save
    state.Uh[:] = work.Uh_save
    memory.jacobian_age[0] = setup.newton.jacobian_reuse_steps


# The step's small helpers are inlined (inline="always"): a call of a compiled function
# passes every array of its record arguments field by field (StepWork alone holds ~100
# arrays), which costs more than these helpers' work; their records are borrowed
# (kernels.borrowed), so that binding them counts no references.
@njit(cache=True, inline="always")
def _save_state(x, v, p, hub, x_save, v_save, p_save, hub_save):
    copy2_into(x_save, x)
    copy2_into(v_save, v)
    copy1_into(p_save, p)
    copy1_into(hub_save, hub)


@njit(cache=True, inline="always")
def _undo_guarded_step(setup, state, memory, work, stats, reason):
    """A committed step failed a guard (`reason`, a FAIL_*): back to the state and stage
    values before it (saved by _save_state), the predictor restarted, the failure
    counted."""
    state.x[:] = work.x_save
    state.v[:] = work.v_save
    state.p[:] = work.p_save
    state.hub[:] = work.hub_save
    _reject_stages(setup, memory, work, state)
    memory.has_previous[0] = False
    memory.fail_reason[0] = reason
    st = stats[0]
    st.steps_rejected += 1
    if reason == FAIL_STRAIN_JUMP:
        st.rejected_strain += 1
    elif reason == FAIL_PREDICTOR:
        st.rejected_predictor += 1
    else:
        st.rejected_energy += 1


@njit(cache=True, inline="always")
def _remember_step(setup, dt, it, memory, work):
    """What a committed step leaves for the next one's predictor and Jacobian."""
    copy3_into(memory.Ua_prev, work.Ua_save)
    copy2_into(memory.Uh_prev, work.Uh_save)
    memory.has_previous[0] = True
    memory.previous_dt_s[0] = dt
    if it > 2:
        memory.jacobian_age[0] = setup.newton.jacobian_reuse_steps  # slow: fresh next step


@njit(cache=True, inline="always")
def _commit(setup, state, dt, it, memory, work):
    """Write the converged step into the state (positions, velocities, hub, reels)."""
    _remember_step(setup, dt, it, memory, work)
    _accept(setup.tableau, state, dt)
    _place_moving_nodes(setup.model, state, dt)


@njit(cache=True, inline="always")
def _exchange_state(x, v, p, hub, x_other, v_other, p_other, hub_other):
    """Exchange the contents of two states (adaptive steps: the end state that event
    location built becomes the state, without building it again)."""
    for n in range(x.shape[0]):
        for k in range(3):
            a = x[n, k]
            x[n, k] = x_other[n, k]
            x_other[n, k] = a
            b = v[n, k]
            v[n, k] = v_other[n, k]
            v_other[n, k] = b
    for n in range(p.shape[0]):
        a = p[n]
        p[n] = p_other[n]
        p_other[n] = a
    for k in range(hub.shape[0]):
        a = hub[k]
        hub[k] = hub_other[k]
        hub_other[k] = a


@njit(cache=True, error_model="numpy")  # IEEE division, no zero test (kernels.assemble)
def _strain_jump_exceeded(x0, p0, x, p, node_start, node_count, limit):
    """Guard (a): True if an element's strain changed by more than `limit` over the step
    (x0, p0 before it). A larger jump means Newton found a root that is not the
    continuation of the motion (the tension law is not smooth)."""
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        for n in range(n1, n1 + node_count[jt] - 1):
            eps0 = element_strain(x0[n, 0], x0[n, 1], x0[n, 2], x0[n + 1, 0], x0[n + 1, 1],
                                  x0[n + 1, 2], p0[n + 1] - p0[n])[0]
            eps1 = element_strain(x[n, 0], x[n, 1], x[n, 2], x[n + 1, 0], x[n + 1, 1],
                                  x[n + 1, 2], p[n + 1] - p[n])[0]
            if abs(eps1 - eps0) > limit:
                return True
    return False


@njit(cache=True, error_model="numpy")  # IEEE division, no zero test (kernels.assemble)
def _predictor_distance(A2, Ua, Ua_pred, p0, node_start, node_count, atol_m, rtol, dt):
    """Guard (b): the largest distance of the converged stage positions from the
    predicted ones, x_i − x_i,pred = Δt² Σ_k (A²)_ik (a_k − a_k,pred), over the free nodes,
    each scaled like the error estimate by atol_m + rtol · L_j (L_j the tether's deployed
    length before the step, from p0). A converged corrector many scales away from its
    predictor has jumped to another root of the non-smooth stage equations."""
    return _largest_node_shift(A2, Ua, Ua_pred, True, p0, node_start, node_count,
                               atol_m, rtol, dt)[0]


@njit(cache=True)
def _energy_before(sc, model, state, controls):
    """Guard (c): the energy (J) at the step's start when the guard applies to this
    step, else −1: guards on, energy_jump_max > 0, a configuration conservative at setup
    (StepControl.conservative, `simulation.conservative`) whose commands and reel rates
    are zero in this step (nothing does work)."""
    if not (sc.guards and sc.conservative and sc.energy_jump_max > 0.0):
        return -1.0
    pdot, thrust, torque = state.pdot, controls.thrust_n, controls.torque_body_nm
    for jt in range(pdot.shape[0]):
        if pdot[jt] != 0.0 or thrust[jt] != 0.0:
            return -1.0
    for k in range(3):
        if torque[k] != 0.0:
            return -1.0
    return system_energy_j(model, state.hub, state.x, state.v, state.p, pdot,
                           state.node_start, state.node_count, state.p1_initial)


@njit(cache=True, inline="always")  # its records field by field cost more than its work
def _guard_failure(sc, A2, model, state, x_save, p_save, Ua_pred, dt, energy_before,
                   stats, strain_jump):
    """The guards on a committed step (state before it in x_save, p_save; Ua_pred the
    predictor): FAIL_NONE, or the FAIL_* of the first that fails, in the order (a)
    strain jump, (b) predictor distance, (c) energy (when energy_before ≥ 0). An
    accepted step's values of (b) and (c) go into stats (their largest). strain_jump:
    the step's largest strain change when event location found it (≥ 0), else −1."""
    x, p, node_start, node_count = state.x, state.p, state.node_start, state.node_count
    if sc.strain_jump_max > 0.0:
        if strain_jump >= 0.0:
            if strain_jump > sc.strain_jump_max:
                return FAIL_STRAIN_JUMP
        elif _strain_jump_exceeded(x_save, p_save, x, p, node_start, node_count,
                                   sc.strain_jump_max):
            return FAIL_STRAIN_JUMP
    distance = 0.0
    if sc.predictor_distance_max > 0.0:
        distance = _predictor_distance(A2, state.Ua, Ua_pred, p_save, node_start,
                                       node_count, sc.atol_m, sc.rtol, dt)
        if not distance <= sc.predictor_distance_max:  # also NaN
            return FAIL_PREDICTOR
    change = 0.0
    if energy_before >= 0.0:
        energy = system_energy_j(model, state.hub, x, state.v, p, state.pdot, node_start,
                                 node_count, state.p1_initial)
        unit = sc.rtol * energy_before
        jump = abs(energy - energy_before)
        if not jump <= sc.energy_jump_max * unit:  # also NaN
            return FAIL_ENERGY
        change = jump / unit if unit > 0.0 else 0.0
    st = stats[0]
    st.predictor_distance_max = max(st.predictor_distance_max, distance)
    st.energy_change_max = max(st.energy_change_max, change)
    return FAIL_NONE


@njit(cache=True, inline="always")
def _record_step(stats, it, rms, dt, err):
    """rms: the final RMS residual, or minus the estimated iteration error η‖Δ‖ of a
    step stopped on its increment (_solve_stages)."""
    st = stats[0]
    st.steps += 1
    st.newton_iterations += it
    st.newton_iterations_max = max(st.newton_iterations_max, it)
    if rms >= 0.0:
        st.residual_max = max(st.residual_max, rms)
    else:
        st.newton_increment_max = max(st.newton_increment_max, -rms)
        st.increment_stops += 1
    if st.dt_smallest_s == 0.0 or dt < st.dt_smallest_s:
        st.dt_smallest_s = dt
    st.error_max = max(st.error_max, err)


@njit(cache=True, inline="always")
def _event_after_step(model, state):
    """STATUS_WRAP, STATUS_DIVIDE or STATUS_OK for the state just reached."""
    if libration_exceeds(model, state.hub, state.x, state.node_start, state.node_count):
        return STATUS_WRAP
    for jt in range(state.node_start.shape[0]):
        n1 = state.node_start[jt]
        if state.p[n1 + 1] - state.p[n1] >= model.division_length_m[jt] - DIVISION_TOLERANCE_M:
            return STATUS_DIVIDE
    return STATUS_OK


@njit(cache=True)
def _time_to_division(model, state):
    """Time (s) until a tether's variable-length element reaches L_max at the current
    reel rates (inf if none grows)."""
    tau = np.inf
    for jt in range(state.node_start.shape[0]):
        n1 = state.node_start[jt]
        rate = -state.pdot[jt]  # the element grows as the moving node's p decreases
        if rate > 0.0:
            tau = min(tau, (model.division_length_m[jt] - (state.p[n1 + 1] - state.p[n1]))
                      / rate)
    return tau


@njit(cache=True, nogil=True)  # nogil: the lockstep node integrates ahead in a thread
def advance_steps(held, state, controls, t, dt, n_steps, stats):
    """Advance up to n_steps steps of size dt (s) from time t (s), in place. ``held``
    binds the setup, Newton memory and step work (`integrator.held.bind`).

    Returns (status, steps_done). Stops early after a step that makes a variable-length
    element reach L_max (STATUS_DIVIDE), after a step that wraps a tether
    (STATUS_WRAP), or before a step that Newton cannot solve or that fails a guard
    (STATUS_FAILED, state untouched, memory.fail_reason says which). stats (a
    STEP_STATS record array) accumulates.
    """
    setup, memory, work = borrowed(held.setup), borrowed(held.memory), borrowed(held.work)
    state, controls, stats = borrowed(state), borrowed(controls), borrowed(stats)
    sc = setup.step_control
    guards = sc.guards
    steps = 0
    for _step in range(n_steps):
        converged, it, rms = _solve_stages(setup, state, controls, t, dt, memory, work, stats)
        if not converged:
            memory.fail_reason[0] = FAIL_NEWTON
            stats[0].rejected_newton += 1
            return STATUS_FAILED, steps
        energy_before = -1.0
        if guards:
            if sc.conservative:
                energy_before = _energy_before(sc, setup.model, state, controls)
            _save_state(state.x, state.v, state.p, state.hub, work.x_save, work.v_save,
                        work.p_save, work.hub_save)
        _commit(setup, state, dt, it, memory, work)
        if guards:
            reason = _guard_failure(sc, setup.tableau.A2, setup.model, state, work.x_save,
                                    work.p_save, work.Ua_pred, dt, energy_before, stats,
                                    -1.0)
            if reason != FAIL_NONE:
                _undo_guarded_step(setup, state, memory, work, stats, reason)
                return STATUS_FAILED, steps
        t += dt
        steps += 1
        _record_step(stats, it, rms, dt, 0.0)
        status = _event_after_step(setup.model, state)
        if status != STATUS_OK:
            return status, steps
    return STATUS_OK, steps


# inlined: its records (setup, memory, work) passed field by field cost more than its
# small loops (measured, Case J: every step after the jam makes the estimate)
@njit(cache=True, inline="always")
def error_estimate(setup, state, controls, t, dt, memory, work):
    """The scaled local error of the step just solved (stage values in state.Ua/Uh,
    start state untouched): ≤ 1 passes. See kernels.StepControl.

    The stage polynomial of the accelerations, extrapolated to the step's start, is put
    into the equations of motion there; their residual R₀, solved with the mass matrix
    (its factorization reused like the Newton Jacobian), is the acceleration defect δ.
    An order-s quadrature that uses the start acceleration instead of that value differs
    from the Gauss solution by h²/2 · δ in position: the estimate, O(h^(s+2)).
    """
    sc = setup.step_control
    ell = sc.extrapolate_to_start
    s = ell.shape[0]
    Ua, Uh, Ua0, Uh0 = state.Ua, state.Uh, work.Ua0, work.Uh0
    node_start, node_count = state.node_start, state.node_count
    Nn = state.x.shape[0]
    for n in range(Nn):
        for k in range(3):
            acc = 0.0
            for i in range(s):
                acc += ell[i] * Ua[i, n, k]
            Ua0[0, n, k] = acc
    for k in range(9):
        acc = 0.0
        for i in range(s):
            acc += ell[i] * Uh[i, k]
        Uh0[0, k] = acc
    start_state = KernelState(state.hub, state.x, state.v, state.p, state.pdot, node_start,
                              node_count, state.p1_initial, Ua0, Uh0)
    start_setup = KernelSetup(sc.start_tableau, setup.model, setup.law,
                              setup.continuous_control, setup.newton, sc)
    work0 = work.start_assembly
    if memory.start_age[0] >= setup.newton.jacobian_reuse_steps:
        assemble(start_setup, start_state, controls, t, dt, WITH_JACOBIAN, work0)
        factor(work0.jacobian, node_start, node_count, memory.start_factorization,
               work.start_solve)
        memory.start_age[0] = 0
    else:
        assemble(start_setup, start_state, controls, t, dt, RESIDUAL_ONLY, work0)
    memory.start_age[0] += 1
    d_a, d_h = work.defect_a, work.defect_h
    solve(work0.res_a, work0.res_h, node_start, node_count, memory.start_factorization,
          work.start_solve, d_a, d_h)
    half_h2 = 0.5 * dt * dt
    err = 0.0
    deployed_max = 0.0
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        last = n1 + node_count[jt] - 1
        deployed = state.p[last] - state.p[n1]
        deployed_max = max(deployed_max, deployed)
        scale = sc.atol_m + sc.rtol * deployed
        for n in range(n1 + 1, last + 1):
            e = half_h2 * np.sqrt(d_a[0, n, 0] ** 2 + d_a[0, n, 1] ** 2 + d_a[0, n, 2] ** 2)
            err = max(err, e / scale)
    # hub: position against the tethers' scale; attitude from its rate and acceleration
    e_pos = half_h2 * np.sqrt(d_h[0, 0] ** 2 + d_h[0, 1] ** 2 + d_h[0, 2] ** 2)
    err = max(err, e_pos / (sc.atol_m + sc.rtol * deployed_max))
    e_att = (dt * np.sqrt(d_h[0, 3] ** 2 + d_h[0, 4] ** 2 + d_h[0, 5] ** 2)
             + half_h2 * np.sqrt(d_h[0, 6] ** 2 + d_h[0, 7] ** 2 + d_h[0, 8] ** 2))
    err = max(err, e_att / sc.atol_rad)
    return err


ERROR_SAFETY = 0.9  # the step that the estimate predicts to pass, times this
#: At the largest step the estimate can only reject the step (it cannot double it). A
#: step there over which the tension law is smooth (`_tension_regime`: no element about
#: to go taut or slack) skips the estimate while the last estimate, made at the largest
#: step, was at most ESTIMATE_SKIP_ERROR, for up to ESTIMATE_SKIP_STEPS steps in a row:
#: the estimate, O(h^(s+2)) of a smooth motion, does not grow 100-fold within 8 steps
#: there (measured, Case E 750 s at 0.01 s: at most 2.3e-3; Case J after its jam
#: 0.06-0.96, never skipped). A skipped estimate saves a one-stage residual and a solve;
#: the state's evolution is unchanged unless the estimate would have rejected the step
ESTIMATE_SKIP_ERROR = 0.01
ESTIMATE_SKIP_STEPS = 7
LEVELS_MAX = 40  # an interval is split into at most 2**LEVELS_MAX steps
#: a step shortened to a transition, and what it leaves of the step, are at least this
#: many dt_min_s
EVENT_STEP_MIN = 4.0  # (events.py: which transitions are located)


@njit(cache=True, inline="always")
def _transition_in_step(setup, state, h, work):
    """Event location (adaptive; docs/model.md §18, integrator/events.py): the fraction
    of the step just solved (stage values in state.Ua/Uh, start state untouched) at
    which an element first goes taut or slack, or 1.0 (none, or within
    event_fraction_min of an end), and the largest strain change over the step (for
    guard (a)). The step's end state is built in the guards' save arrays (work.x_save,
    ...); advance_interval exchanges it with the state when the step is committed (then
    the save arrays hold the start state)."""
    _save_state(state.x, state.v, state.p, state.hub, work.x_save, work.v_save,
                work.p_save, work.hub_save)
    end = KernelState(work.hub_save, work.x_save, work.v_save, work.p_save, state.pdot,
                      state.node_start, state.node_count, state.p1_initial, state.Ua,
                      state.Uh)
    _accept(setup.tableau, end, h)
    _place_moving_nodes(setup.model, end, h)
    return transition_and_strain_jump(state.x, state.v, state.p, work.x_save,
                                      work.v_save, work.p_save, state.node_start,
                                      state.node_count, h,
                                      setup.step_control.event_fraction_min,
                                      setup.model.ea_n, setup.model.rho_a_kg_m,
                                      setup.step_control.atol_m, setup.step_control.rtol)


@njit(cache=True, nogil=True)
def advance_interval(held, state, controls, t_start, t_end, stats):
    """Adaptive steps from t_start to exactly t_end (s), in place. ``held`` binds the
    setup, Newton memory and step work (`integrator.held.bind`).

    Steps are t_end − t_start halved k times (k ≥ 0), each beginning at a multiple of
    its own size, so that they land on t_end, and the sequence depends on the state
    alone (a lockstep run equals the batch run). A step is redone at the next level
    when Newton fails, the error estimate exceeds 1 or a guard fails; after a step
    whose estimate predicts that twice the step passes, the next step is doubled. The
    step proposed last is kept in memory.dt_next_s for the next interval. With event
    location (StepControl.event_fraction_min > 0), a solved step inside which an element
    goes taut or slack is redone up to that instant, and the rest of the interval is
    stepped from there as an interval of its own.

    Returns (status, t): STATUS_OK at t_end, or STATUS_DIVIDE/STATUS_WRAP after the step
    that reached t, or STATUS_FAILED at t when the step needed is below dt_min_s
    (memory.fail_reason says why).
    """
    setup, memory, work = borrowed(held.setup), borrowed(held.memory), borrowed(held.work)
    state, controls, stats = borrowed(state), borrowed(controls), borrowed(stats)
    sc = setup.step_control
    order = setup.tableau.A.shape[0] + 2  # of the error estimate in h
    span = t_end - t_start
    ticks_total = np.int64(1) << LEVELS_MAX
    h_wanted = memory.dt_next_s[0] if memory.dt_next_s[0] > 0.0 else sc.dt_max_s
    h_wanted = min(h_wanted, sc.dt_max_s)
    level = 0
    while level < LEVELS_MAX and span * 2.0 ** -level > h_wanted * (1.0 + 1e-6):
        level += 1
    ticks = np.int64(0)
    t = t_start
    event_h = 0.0  # the step up to a transition located in the step tried last (0: none)
    while ticks < ticks_total:
        # a step begins at a multiple of its size
        while level < LEVELS_MAX and ticks % (np.int64(1) << (LEVELS_MAX - level)) != 0:
            level += 1
        h = span * 2.0 ** -level
        if h < sc.dt_min_s or level >= LEVELS_MAX:
            if memory.fail_reason[0] == FAIL_NONE:
                memory.fail_reason[0] = FAIL_MIN_STEP
            return STATUS_FAILED, t
        # land on an element division inside the step (its time is known in advance: the
        # reel rates are constant); the caller divides and begins a new interval there
        to_division = _time_to_division(setup.model, state)
        # (a division within rounding of the step's end happens at its end, leaving no
        # sliver of an interval behind)
        landing = h - to_division > max(sc.dt_min_s, 1e-6 * h)
        if landing:
            if to_division <= sc.dt_min_s:
                return STATUS_DIVIDE, t
            h = to_division
        at_event = event_h > 0.0 and event_h < h
        if at_event:
            h = event_h
            landing = False
        event_h = 0.0
        converged, it, rms = _solve_stages(setup, state, controls, t, h, memory, work, stats)
        if not converged:
            memory.fail_reason[0] = FAIL_NEWTON
            stats[0].steps_rejected += 1
            stats[0].rejected_newton += 1
            level += 1
            continue
        strain_jump = -1.0  # guard (a) evaluates it (without event location)
        if sc.event_fraction_min > 0.0:
            tau, strain_jump = _transition_in_step(setup, state, h, work)
            if tau < 1.0 and min(tau, 1.0 - tau) * h >= EVENT_STEP_MIN * sc.dt_min_s:
                state.Ua[:] = work.Ua_save  # not a failure: the same step, shortened
                state.Uh[:] = work.Uh_save
                stats[0].events_located += 1
                event_h = tau * h
                continue
        at_largest = h * 2.0 > sc.dt_max_s * (1.0 + 1e-6)
        # (rms < 0: stopped on the Newton increment, which needs the regime smooth)
        if (at_largest and memory.error_last[0] <= ESTIMATE_SKIP_ERROR
                and memory.estimate_skips[0] < ESTIMATE_SKIP_STEPS
                and (rms < 0.0 or _tension_regime(state.x, state.v, state.p, state.pdot,
                                                  state.node_start, state.node_count, h,
                                                  work.taut))):
            err = 0.0  # skipped (ESTIMATE_SKIP_ERROR)
            memory.estimate_skips[0] += 1
            memory.start_age[0] += 1  # the mass matrix's age counts steps, as before
        else:
            err = error_estimate(setup, state, controls, t, h, memory, work)
            memory.estimate_skips[0] = 0
            memory.error_last[0] = err if at_largest else np.inf
        if not err <= 1.0:  # also NaN
            _reject_stages(setup, memory, work, state)
            memory.fail_reason[0] = FAIL_MIN_STEP
            stats[0].steps_rejected += 1
            stats[0].rejected_error += 1
            shrink = ERROR_SAFETY * err ** (-1.0 / order) if np.isfinite(err) else 0.0
            level += 1
            while shrink < 0.5 and level < LEVELS_MAX:
                shrink *= 2.0
                level += 1
            continue
        energy_before = -1.0
        if sc.guards and sc.conservative:
            energy_before = _energy_before(sc, setup.model, state, controls)
        if sc.event_fraction_min > 0.0:
            # event location built the end state into the save arrays: exchanged, the
            # state is the step's end and the save arrays hold its start for the guards
            _exchange_state(state.x, state.v, state.p, state.hub, work.x_save,
                            work.v_save, work.p_save, work.hub_save)
            _remember_step(setup, h, it, memory, work)
        else:
            _save_state(state.x, state.v, state.p, state.hub, work.x_save, work.v_save,
                        work.p_save, work.hub_save)
            _commit(setup, state, h, it, memory, work)
        if sc.guards:
            reason = _guard_failure(sc, setup.tableau.A2, setup.model, state, work.x_save,
                                    work.p_save, work.Ua_pred, h, energy_before, stats,
                                    strain_jump)
            if reason != FAIL_NONE:
                _undo_guarded_step(setup, state, memory, work, stats, reason)
                level += 1
                continue
        memory.fail_reason[0] = FAIL_NONE
        if landing:
            _record_step(stats, it, rms, h, err)
            status = _event_after_step(setup.model, state)
            return (STATUS_WRAP if status == STATUS_WRAP else STATUS_DIVIDE), t + h
        if at_event:
            # on the transition: the rest of the interval is an interval of its own,
            # stepped with the step wanted before (h_wanted: that of the level)
            _record_step(stats, it, rms, h, err)
            h_wanted = span * 2.0 ** -level
            t += h
            status = _event_after_step(setup.model, state)
            if status != STATUS_OK:
                return status, t
            t_start = t
            span = t_end - t_start
            ticks = np.int64(0)
            level = 0
            while level < LEVELS_MAX and span * 2.0 ** -level > h_wanted * (1.0 + 1e-6):
                level += 1
            memory.dt_next_s[0] = h_wanted
            continue
        ticks += np.int64(1) << (LEVELS_MAX - level)
        t = t_end if ticks == ticks_total else t_start + span * (ticks / ticks_total)
        _record_step(stats, it, rms, h, err)
        if level > 0 and h * 2.0 <= sc.dt_max_s * (1.0 + 1e-6) and (
                err == 0.0 or ERROR_SAFETY * err ** (-1.0 / order) >= 2.0):
            level -= 1
        memory.dt_next_s[0] = span * 2.0 ** -level
        status = _event_after_step(setup.model, state)
        if status != STATUS_OK:
            return status, t
    return STATUS_OK, t_end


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
def advance_periods(held, plan, state, thrust_n, jammed, t, period_index, n_periods,
                    stats, period_stats, outputs):
    """Run up to n_periods whole control periods from time t (s), the end of period
    `period_index` (periods counted from 1); ``held`` binds the setup, Newton memory and
    step work (`integrator.held.bind`). thrust_n (m,) is held; with the feedback
    thrust law it is overwritten at each period's start by the law's thrust (zero for
    the tethers `jammed`), so it holds the last period's on return.

    At the end of each period that `outputs` (a sampling.OutputSeries) samples, its
    outputs are written into the next row; once its rows are full the loop returns.

    Returns (status, periods_done, steps_into_the_last_period, t, torque of the last
    period). status STATUS_OK: all periods done, or the output rows full; STATUS_END:
    the end time reached; otherwise the status of an event inside period
    periods_done + 1 at the t returned, after steps_into_the_last_period of its steps
    when the steps are fixed (the caller finishes that period).
    period_stats holds the statistics of the last period begun.
    """
    # Nothing borrowed here (`kernels.borrowed`): the entries, the control laws and the
    # sampler are called with the types a call from Python gives them, so each compiles
    # once for both (borrowed records here compiled advance_steps and advance_interval a
    # second time: 103 s of a cold start). The entries borrow inside; what is left here
    # is a few reference counts a period.
    setup = held.setup
    torque = np.zeros(3)
    for k in range(n_periods):
        if plan.control_mode == CONTROL_SAMPLED:
            torque = pd_control_torque(plan.sampled_law, t, state.hub[6:9], state.hub[9:12],
                                       state.hub[0:3])
        if plan.thrust_law.feedback:
            thrust_n[:] = feedback_thrust_from_state(
                plan.thrust_law, setup.model, state.hub, state.x, state.v, state.p,
                state.pdot, state.node_start, state.node_count, jammed)
        _zero_stats(period_stats)
        if setup.step_control.adaptive:
            status, t_reached = advance_interval(
                held, state, Controls(thrust_n, torque), t,
                (period_index + k + 1) * plan.control_period_s, period_stats)
            add_stats(stats, period_stats)
            if status != STATUS_OK:
                return status, k, 0, t_reached, torque
        else:
            status, done = advance_steps(held, state, Controls(thrust_n, torque), t,
                                         plan.dt_s, plan.steps_per_period, period_stats)
            add_stats(stats, period_stats)
            if status != STATUS_OK:
                return status, k, done, t + done * plan.dt_s, torque
        # land exactly on the period boundary (no accumulation of dt round-off)
        t = (period_index + k + 1) * plan.control_period_s
        full = False
        if outputs.every > 0 and (period_index + k + 1) % outputs.every == outputs.phase:
            sample_outputs(setup, state, thrust_n, torque, jammed, period_stats, t, outputs)
            full = outputs.rows[0] >= outputs.t.shape[0]
        if t >= plan.end_time_s - 0.5 * plan.dt_s:
            return STATUS_END, k + 1, 0, t, torque
        if full:
            return STATUS_OK, k + 1, 0, t, torque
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
    a.steps_rejected += b.steps_rejected
    if b.dt_smallest_s > 0.0 and (a.dt_smallest_s == 0.0 or b.dt_smallest_s < a.dt_smallest_s):
        a.dt_smallest_s = b.dt_smallest_s
    a.error_max = max(a.error_max, b.error_max)
    a.rejected_newton += b.rejected_newton
    a.rejected_error += b.rejected_error
    a.rejected_strain += b.rejected_strain
    a.rejected_predictor += b.rejected_predictor
    a.rejected_energy += b.rejected_energy
    a.predictor_distance_max = max(a.predictor_distance_max, b.predictor_distance_max)
    a.energy_change_max = max(a.energy_change_max, b.energy_change_max)
    a.events_located += b.events_located
    a.newton_increment_max = max(a.newton_increment_max, b.newton_increment_max)
    a.increment_stops += b.increment_stops
    a.residual_checks_skipped += b.residual_checks_skipped
    a.residual_check_max = max(a.residual_check_max, b.residual_check_max)


@njit(cache=True)
def _zero_stats(stats):
    st = stats[0]
    st.steps = 0
    st.newton_iterations = 0
    st.newton_iterations_max = 0
    st.residual_max = 0.0
    st.jacobian_evaluations = 0
    st.steps_rejected = 0
    st.dt_smallest_s = 0.0
    st.error_max = 0.0
    st.rejected_newton = 0
    st.rejected_error = 0
    st.rejected_strain = 0
    st.rejected_predictor = 0
    st.rejected_energy = 0
    st.predictor_distance_max = 0.0
    st.energy_change_max = 0.0
    st.events_located = 0
    st.newton_increment_max = 0.0
    st.increment_stops = 0
    st.residual_checks_skipped = 0
    st.residual_check_max = 0.0


def kernel_state(state) -> KernelState:
    """The KernelState view of a tether.SystemState (same arrays, no copies)."""
    return KernelState(state.hub, state.x, state.v, state.p, state.pdot, state.node_start,
                       state.node_count, state.p1_initial, state.Ua, state.Uh)
