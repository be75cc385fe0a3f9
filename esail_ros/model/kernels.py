"""Compiled kernels of the tether–hub model: the stage residuals of the Gauss–Legendre
collocation equations and their exact Jacobian (docs/model.md §7).

Unknowns of one step (s stages): for every free tether node the stage accelerations
a_{n,i} (3 each, relative to the hub's centre of mass, global axes) and for the hub
K_Vs,i (heliocentric acceleration), K_Θ,i (Euler rates) and K_ω,i (body angular
acceleration). Positions and velocities at the stages follow from them:

    x_i = xⁿ + c_i Δt vⁿ + Δt² Σ_j (A²)_ij a_j,     v_i = vⁿ + Δt Σ_j A_ij a_j

so the position rows of the first-order system are satisfied exactly and only the
dynamic rows are solved. The moving node of each tether (node 1, at the anchor) is not
an unknown: its position, velocity and acceleration follow from the hub (constraint C1
eliminated), and its equation row gives the anchor reaction λ (force of the hub on the
tether), which acts back on the hub together with the momentum flux of the reeled-out
material. The Jacobian is block tridiagonal per tether (block = one node, all stages)
with a border for the hub unknowns; `integrator/block_solve.py` factors it.

Kernel inputs are records (named tuples, built once per run or per call):
`KernelSetup` (tableau, model constants, control law, Newton settings: never change
during a run), `KernelState` (the arrays of `tether.SystemState`), `Controls` (thrust
and held torque of the current period) and `Workspace` (preallocated arrays the kernels
fill). `assemble(setup, state, controls, t0, dt, want_jac, work)` is the residual and
Jacobian; it is split into the stage state, the tether rows, the anchor reaction, the
hub rows and the stage coupling below.

Notation inside kernels follows docs/model.md (X, p, L_p, eps, T); units are SI.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.core.datamodel.models import ArrayModel
from numba.extending import intrinsic, lower_cast, register_model

from ..control.pd import (
    PDLaw,
    desired_attitude_into,
    pd_net_torque,
    pd_net_torque_jacobian_sub,
)
from .dense import add3, cross3, mm3_into, mtv3, mv3, mv3_rows, skew3_rows, sub3
from .frames import (
    kinematic_matrix_into,
    kinematic_matrix_rows,
    rotation_b2g_derivatives_into,
    rotation_b2g_into,
)
from .gravity import gravity_gradient_torque_body, sun_gravity, tidal_tensor_into
from .tether import anchor_frames

STATUS_OK = 0
STATUS_DIVIDE = 1  # a tether's variable-length element reached L_max
STATUS_WRAP = 2  # a libration angle exceeded the wrap threshold
STATUS_FAILED = 3  # Newton did not converge


# ----------------------------------------------------------------------------
# records
# ----------------------------------------------------------------------------
class StageTableau(NamedTuple):
    """The Gauss–Legendre tableau in the forms the kernels use: A, A² (position weights),
    b, c and bᵀA (position update)."""

    A: np.ndarray
    A2: np.ndarray
    b: np.ndarray
    c: np.ndarray
    bA: np.ndarray


class ModelConstants(NamedTuple):
    """Physical constants of a run (SI). Anchors, thrust axes and anchor frames are in
    body axes, one row per tether."""

    rho_a_kg_m: float
    ea_n: float
    remote_unit_mass_kg: float
    sun_mu_m3_s2: float  # 0 without the Sun
    hub_mass0_kg: float  # hub mass at t = 0, stored tether included
    hub_inertia0_kg_m2: np.ndarray  # (3, 3) at t = 0
    anchor_body_m: np.ndarray  # (m, 3)
    thrust_axis_body: np.ndarray  # (m, 3) Y' of each anchor frame
    anchor_frames: np.ndarray  # (m, 3, 3) rows X', Y', Z'
    division_length_m: np.ndarray  # (m,) L_max of the variable-length element
    wrap_rad: float


def model_constants(params) -> ModelConstants:
    """The ModelConstants record of a run's parameters (a ModelParameters): the one
    place that builds it (the simulation's kernels and `outputs.energy_j` use it)."""
    frames = anchor_frames(params)
    return ModelConstants(
        rho_a_kg_m=float(params.rho_a_kg_m), ea_n=float(params.ea_n),
        remote_unit_mass_kg=float(params.remote_unit_mass_kg),
        sun_mu_m3_s2=float(params.sun_mu_m3_s2 if params.sun_gravity else 0.0),
        hub_mass0_kg=float(params.hub_mass_kg),
        hub_inertia0_kg_m2=np.ascontiguousarray(params.hub_inertia_kg_m2, dtype=float),
        anchor_body_m=np.ascontiguousarray(params.anchor_positions_body_m, dtype=float),
        thrust_axis_body=frames[:, 1, :].copy(),
        anchor_frames=np.ascontiguousarray(frames),
        division_length_m=np.asarray(params.division_lengths_m, dtype=float).copy(),
        wrap_rad=math.radians(params.wrap_angle_deg))


class NewtonSettings(NamedTuple):
    """Stopping and reuse rules of the simplified Newton iteration (docs/model.md §7)."""

    tolerance: float  # e_max on the RMS stage residual
    max_iterations: int  # q_max
    jacobian_reuse_steps: int  # age limit of a factorization, in steps


class StepControl(NamedTuple):
    """Step-size control and the guards against non-physical roots (docs/model.md §18).

    The local error estimate of a step of size h is h²/2 · |δ|, δ = M⁻¹ R₀ the
    acceleration defect of the stage polynomial extrapolated to the step's start (R₀:
    the equations of motion at the start state with that acceleration; M: their
    Jacobian, the mass matrix). Scaled by atol_m + rtol · L_j (L_j: the tether's
    deployed length) for the nodes of tether j, and atol_rad + rtol · |ω| h for the
    hub's attitude. A step is accepted when the largest scaled error is ≤ 1.

    The guards (with `guards`, fixed and adaptive steps) reject a committed step whose
    element strain jumps by more than strain_jump_max, whose converged stage positions
    lie farther than predictor_distance_max error scales from the predicted ones, or,
    in a conservative configuration, whose energy changes by more than
    energy_jump_max · rtol · E.
    """

    adaptive: bool  # steps chosen from the error estimate (else the fixed dt)
    rtol: float  # relative tolerance of the local error
    atol_m: float  # absolute tolerance of node positions (m)
    atol_rad: float  # absolute tolerance of the hub attitude (rad)
    dt_min_s: float  # below this the run stops with step_failed
    dt_max_s: float  # the largest step (≤ the control period)
    guards: bool  # reject steps that fail a guard (fixed and adaptive)
    strain_jump_max: float  # the largest strain change of an element in one step (0: off)
    #: the largest distance of the converged stage positions from the predictor's, in
    #: units of the error scale atol_m + rtol · L_j (0: off)
    predictor_distance_max: float
    #: the configuration does no work (no thrust, torque, reeling or Sun): the energy
    #: guard applies (it also checks each step's commands and reel rates)
    conservative: bool
    energy_jump_max: float  # the largest |ΔE| of one step, in units of rtol · E (0: off)
    #: adaptive: a slack–taut transition inside a step, farther than this fraction of
    #: the step from its ends, shortens the step to end on it (0: off; integrator/events)
    event_fraction_min: float
    extrapolate_to_start: np.ndarray  # (s,) Lagrange basis of the stage nodes at τ = 0
    start_tableau: StageTableau  # one stage at τ = 0: the equations at the step start


class KernelSetup(NamedTuple):
    """Everything the kernels read and no step changes: built once per run."""

    tableau: StageTableau
    model: ModelConstants
    law: PDLaw  # the continuous PD law (used when continuous_control)
    continuous_control: bool
    newton: NewtonSettings
    step_control: StepControl


class KernelState(NamedTuple):
    """The evolving arrays of `tether.SystemState`, updated in place by a step."""

    hub: np.ndarray  # (12,) X_s, V_s, Θ, ω
    x: np.ndarray  # (Nn, 3)
    v: np.ndarray  # (Nn, 3)
    p: np.ndarray  # (Nn,)
    pdot: np.ndarray  # (m,)
    node_start: np.ndarray  # (m,) int64
    node_count: np.ndarray  # (m,) int64
    p1_initial: np.ndarray  # (m,)
    Ua: np.ndarray  # (s, Nn, 3) stage accelerations (predictor of the next step)
    Uh: np.ndarray  # (s, 9) hub stage unknowns


class Controls(NamedTuple):
    """Commands held over a control period."""

    thrust_n: np.ndarray  # (m,) tangential thrust per remote unit
    torque_body_nm: np.ndarray  # (3,) control torque (held modes; ignored if continuous)


class BlockJacobian(NamedTuple):
    """The stage Jacobian in blocks (integrator/block_solve.py factors it): Dg, Up
    (Nn, 3s, 3s) diagonal and upper node blocks, Bm (Nn, 3s, 9s) hub columns, Cm
    (m, 9s, 3s) hub rows against each tether's first free node, Hh (9s, 9s)."""

    Dg: np.ndarray
    Up: np.ndarray
    Bm: np.ndarray
    Cm: np.ndarray
    Hh: np.ndarray


class StageWork(NamedTuple):
    """Per-stage arrays of the residual: stage positions, velocities, the mass-weighted
    acceleration term of every row, the hub translation row, the tidal tensor, the
    desired attitude cached by stage time, and the hub's stage state and matrices (an
    allocation costs more than their arithmetic)."""

    xs: np.ndarray  # (Nn, 3) stage positions
    vs: np.ndarray  # (Nn, 3) stage velocities
    acc: np.ndarray  # (Nn, 3) a + b − G x: the mass-weighted term of every row
    r_Vs: np.ndarray  # (3,) hub translation row of the current stage
    Gs: np.ndarray  # (s, 3, 3) tidal tensor per stage
    desired: np.ndarray  # (s, 9) Θ_d, Θ̇_d, Θ̈_d at the stage times desired_t_s
    desired_t_s: np.ndarray  # (s,) stage times of `desired` (NaN: none yet)
    attitude_scratch: np.ndarray  # (4, 3, 3) for control.pd.desired_attitude_into
    dR: np.ndarray  # (3, 3, 3) ∂T_b2g/∂Θ of the current stage (with the Jacobian)
    p1: np.ndarray  # (m,) material coordinate of each tether's moving node at the stage
    Xs: np.ndarray  # (3,) hub position at the stage
    th: np.ndarray  # (3,) Θ at the stage
    om: np.ndarray  # (3,) ω at the stage
    R: np.ndarray  # (3, 3) T_b2g(Θ) at the stage
    H: np.ndarray  # (3, 3) hub inertia at the stage
    Jk: np.ndarray  # (3, 3) J(Θ) at the stage


class LocalDerivatives(NamedTuple):
    """Per-stage local derivatives of the rows, combined by `_couple_stages`."""

    Kd: np.ndarray  # (s, Nn, 3, 3) ∂row n/∂x_n
    Ko: np.ndarray  # (s, Nn, 3, 3) ∂row n/∂x_{n+1} = ∂row n+1/∂x_n
    Md: np.ndarray  # (s, Nn) ∂row n/∂a_n coefficient
    Mo: np.ndarray  # (s, Nn) ∂row n/∂a_{n+1} coefficient
    Cv2: np.ndarray  # (s, Nn) ∂row n/∂v_n coefficient (transport, node 2 only)
    msum: np.ndarray  # (s, Nn) ∂row n/∂b coefficient
    dRow_dTh: np.ndarray  # (s, Nn, 3, 3) node rows against Θ, ω, K_ω (via node 1, thrust)
    dRow_dOm: np.ndarray
    dRow_dKom: np.ndarray
    dHub_dx2: np.ndarray  # (s, m, 9, 3) hub rows against node 2's x, v, a
    dHub_dv2: np.ndarray
    dHub_da2: np.ndarray
    dHub_dTh: np.ndarray  # (s, 9, 3) hub rows against Θ, ω, K_ω, b, K_Θ
    dHub_dOm: np.ndarray
    dHub_dKom: np.ndarray
    dHub_db: np.ndarray
    dHub_dKth: np.ndarray
    m3: np.ndarray  # (20, 3, 3) scratch matrices of _first_element_derivatives


class Workspace(NamedTuple):
    """Arrays `assemble` fills: the residual res_a (s, Nn, 3) in N and res_h (s, 9)
    (N, rad/s, N m), the Jacobian blocks, and their working arrays. (Small records on
    purpose: numba counts a reference for every array of a record it binds.)"""

    res_a: np.ndarray
    res_h: np.ndarray
    jacobian: BlockJacobian
    stage: StageWork
    local: LocalDerivatives


def allocate_workspace(stages: int, node_total: int, tether_count: int) -> Workspace:
    """A Workspace for s stages, Nn nodes and m tethers."""
    s, Nn, m = stages, node_total, tether_count
    z = np.zeros
    return Workspace(
        res_a=z((s, Nn, 3)), res_h=z((s, 9)),
        jacobian=BlockJacobian(Dg=z((Nn, 3 * s, 3 * s)), Up=z((Nn, 3 * s, 3 * s)),
                               Bm=z((Nn, 3 * s, 9 * s)), Cm=z((m, 9 * s, 3 * s)),
                               Hh=z((9 * s, 9 * s))),
        stage=StageWork(xs=z((Nn, 3)), vs=z((Nn, 3)), acc=z((Nn, 3)), r_Vs=z(3),
                        Gs=z((s, 3, 3)), desired=z((s, 9)), desired_t_s=np.full(s, np.nan),
                        attitude_scratch=z((4, 3, 3)), dR=z((3, 3, 3)), p1=z(m), Xs=z(3),
                        th=z(3), om=z(3), R=z((3, 3)), H=z((3, 3)), Jk=z((3, 3))),
        local=LocalDerivatives(
            Kd=z((s, Nn, 3, 3)), Ko=z((s, Nn, 3, 3)), Md=z((s, Nn)), Mo=z((s, Nn)),
            Cv2=z((s, Nn)), msum=z((s, Nn)), dRow_dTh=z((s, Nn, 3, 3)),
            dRow_dOm=z((s, Nn, 3, 3)), dRow_dKom=z((s, Nn, 3, 3)),
            dHub_dx2=z((s, m, 9, 3)), dHub_dv2=z((s, m, 9, 3)), dHub_da2=z((s, m, 9, 3)),
            dHub_dTh=z((s, 9, 3)), dHub_dOm=z((s, 9, 3)), dHub_dKom=z((s, 9, 3)),
            dHub_db=z((s, 9, 3)), dHub_dKth=z((s, 9, 3)), m3=z((20, 3, 3))),
    )


# ----------------------------------------------------------------------------
# borrowed records: the calling convention of the stepping kernels
# ----------------------------------------------------------------------------
class BorrowedArray(types.Array):
    """The numba type of a borrowed array (`borrowed`): an array whose references numba
    does not count. Same layout and operations as types.Array; its data model lists no
    meminfo (`BorrowedArrayModel`), so that binding, passing or dropping one emits no
    call of NRT_incref/NRT_decref. Views of it (indexing, slicing, transposes,
    reshapes: `copy` with the same dtype and no readonly change, which is how numba
    types a view) are borrowed too; anything numba allocates from it (`.copy()`,
    `astype`, comparisons, arithmetic) is typed as an ordinary, counted array."""

    def __init__(self, dtype, ndim, layout, readonly=False, name=None, aligned=True):
        if name is None:
            name = (f"borrowed {'readonly ' if readonly else ''}"
                    f"{'' if aligned else 'unaligned '}array({dtype}, {ndim}d, {layout})")
        super().__init__(dtype, ndim, layout, readonly=readonly, name=name, aligned=aligned)

    def copy(self, dtype=None, ndim=None, layout=None, readonly=None):
        plain = super().copy(dtype=dtype, ndim=ndim, layout=layout, readonly=readonly)
        if readonly is None and (dtype is None or dtype == self.dtype):
            return _borrowed_type(plain)
        return plain


@register_model(BorrowedArray)
class BorrowedArrayModel(ArrayModel):
    """An array's data model without its meminfo for numba's reference counting (the
    only user of `traverse`): no NRT_incref/NRT_decref for a BorrowedArray."""

    def traverse(self, builder):
        return []


@lower_cast(BorrowedArray, types.Array)
def _borrowed_to_counted(context, builder, fromty, toty, value):
    """Where a borrowed and a counted array meet (a variable assigned either): the value
    as it is, its meminfo NULL, so that counting it is a test and a return."""
    return value


def _borrowed_type(ty):
    """`ty` with every array in it (records, tuples, nested) a BorrowedArray."""
    if isinstance(ty, types.Array) and not isinstance(ty, BorrowedArray):
        return BorrowedArray(ty.dtype, ty.ndim, ty.layout, readonly=not ty.mutable,
                             aligned=ty.aligned)
    if isinstance(ty, types.BaseTuple):  # named tuples (records) and tuples, nested
        members = [_borrowed_type(member) for member in ty.types]
        pyclass = getattr(ty, "instance_class", tuple)
        return types.BaseTuple.from_types(members, pyclass)
    return ty


def _without_reference_counts(context, builder, ty, borrowed_ty, value):
    """`value` of numba type `ty` as a value of `borrowed_ty` (`_borrowed_type(ty)`), the
    meminfo of every array in it set to NULL. (A tuple is rebuilt member by member: a
    record of equal members becomes a homogeneous tuple, another LLVM type.)"""
    if isinstance(ty, types.Array):
        array = cgutils.create_struct_proxy(ty)(context, builder, value=value)
        array.meminfo = cgutils.get_null_value(array.meminfo.type)
        return array._getvalue()
    if isinstance(ty, types.BaseTuple):  # named tuples (records) and tuples, nested
        out = cgutils.get_null_value(context.get_value_type(borrowed_ty))
        for index, (member, borrowed_member) in enumerate(zip(ty.types, borrowed_ty.types,
                                                               strict=True)):
            item = builder.extract_value(value, index)
            out = builder.insert_value(out, _without_reference_counts(
                context, builder, member, borrowed_member, item), index)
        return out
    return value


@intrinsic
def borrowed(typingctx, record):
    """The same record (or array, or tuple of them) whose arrays are borrowed: the same
    data and shapes, typed as BorrowedArray, whose references numba does not count.

    Why: numba counts a reference for every array of every record a compiled function
    binds: at each call of a helper, for every record argument, for every record
    attribute it reads and every view it makes, each a call of the noinline
    NRT_incref/NRT_decref (an atomic operation on a counted array; on a NULL meminfo a
    test and a return, but still a call, and a call that LLVM must assume writes
    memory). The step's records hold ~150 arrays, so the calls cost more than the
    arithmetic of a short tether. A BorrowedArray's data model has no meminfo to count,
    so numba emits none of these calls; its meminfo is also set to NULL, so that a
    counted array made from it (a variable that is either) counts nothing.

    Safe while the caller's own (counted) records stay alive, that is for the duration
    of the call that borrows them: the entry points called from Python (advance_steps,
    advance_interval) borrow their arguments at their start, and no borrowed array is
    stored anywhere or returned. advance_periods borrows nothing itself: it calls the two
    entries with its records as Python gave them, so each entry compiles once.
    """
    def codegen(context, builder, signature, args):
        return _without_reference_counts(context, builder, signature.args[0],
                                         signature.return_type, args[0])

    return _borrowed_type(record)(record), codegen


# ----------------------------------------------------------------------------
# physics written once: hub mass and inertia, element tension
# ----------------------------------------------------------------------------
@njit(cache=True, inline="always")
def hub_mass_and_inertia(model, p1, p1_initial):
    """m_s and H (body, kg m²) when tether j's moving node is at p1[j]: the reeled-out
    material leaves from the anchors, H = H₀ − ρA Σ_j ΔL_j (|r_j|² I − r_j r_jᵀ)
    (**Decision**, docs/model.md §3)."""
    H = np.empty((3, 3))
    return hub_mass_and_inertia_into(H, model, p1, p1_initial), H


@njit(cache=True, inline="always")
def hub_mass_and_inertia_into(H, model, p1, p1_initial):
    """m_s, with H (3, 3) set in place (see hub_mass_and_inertia)."""
    ms = model.hub_mass0_kg
    H[:] = model.hub_inertia0_kg_m2
    rhoA = model.rho_a_kg_m
    anchor = model.anchor_body_m
    for jt in range(p1.shape[0]):
        dL = p1_initial[jt] - p1[jt]
        ms -= rhoA * dL
        rr = anchor[jt, 0] ** 2 + anchor[jt, 1] ** 2 + anchor[jt, 2] ** 2
        for a_ in range(3):
            for c_ in range(3):
                H[a_, c_] += rhoA * dL * anchor[jt, a_] * anchor[jt, c_]
            H[a_, a_] -= rhoA * dL * rr
    return ms


@njit(cache=True, inline="always")
def element_strain(xA0, xA1, xA2, xB0, xB1, xB2, Lp):
    """(ε, L_e, unit vector A→B) of an element of unstretched length L_p (m)."""
    D0 = xB0 - xA0
    D1 = xB1 - xA1
    D2 = xB2 - xA2
    Le = np.sqrt(D0 * D0 + D1 * D1 + D2 * D2)
    return (Le - Lp) / Lp, Le, D0 / Le, D1 / Le, D2 / Le


@njit(cache=True, inline="always")
def tension_from_strain(ea, eps):
    """T = EA max(ε, 0) (N): no compression (docs/model.md §4)."""
    return ea * eps if eps > 0.0 else 0.0


@njit(cache=True, inline="always")
def _gauss_point_velocity(v, n, n1, k, N1, N2, vm1):
    """Component k of the material velocity at N1, N2 of the element from node n (its
    first node's material velocity vm1 when n is the moving node n1)."""
    va = vm1[k] if n == n1 else v[n, k]
    return N1 * va + N2 * v[n + 1, k]


@njit(cache=True)
def system_energy_j(model, hub, x, v, p, pdot, node_start, node_count, p1_initial):
    """Kinetic + elastic energy (J) in the frame of the system's centre of mass, from
    relative coordinates: the one computation of the energy (`outputs.energy_j`, the energy
    guard of docs/model.md §18).

    Masses as in `outputs.point_masses`: the hub with its stored tether at the origin, each
    element's mass ρA L_p split over its two Gauss points with the material velocity
    (linear over the element; at the moving node the node velocity − ṗ₁ (x₂ − x₁)/L₁),
    the remote units at the tips; exact for linear elements (the consistent mass).
    Kinetic energy about the CoM, plus ½ ωᵀ H ω of the hub; elastic ½ T ε L_p with
    T = EA max(ε, 0). Without the Sun, thrust, torque and reeling it is conserved.
    """
    m = node_start.shape[0]
    p1 = np.empty(m)
    for j in range(m):
        p1[j] = p[node_start[j]]
    ms, H = hub_mass_and_inertia(model, p1, p1_initial)
    rhoA, ea, mRU = model.rho_a_kg_m, model.ea_n, model.remote_unit_mass_kg
    g = 0.5 / np.sqrt(3.0)  # the Gauss points at ξ = ∓1/√3: N = ½ ± g
    vm1_all = np.empty((m, 3))  # each tether's first-node material velocity
    # two passes: the CoM velocity, then the kinetic energy about it
    M = ms  # the hub (and the stored tether) at rest at the origin
    P0 = P1 = P2 = 0.0
    for j in range(m):
        n1 = node_start[j]
        nt = n1 + node_count[j] - 1
        L1 = p[n1 + 1] - p[n1]
        vm1 = vm1_all[j]
        for k in range(3):
            vm1[k] = v[n1, k] - pdot[j] * (x[n1 + 1, k] - x[n1, k]) / L1
        for n in range(n1, nt):
            half = 0.5 * rhoA * (p[n + 1] - p[n])
            for N1 in (0.5 + g, 0.5 - g):
                M += half
                P0 += half * _gauss_point_velocity(v, n, n1, 0, N1, 1.0 - N1, vm1)
                P1 += half * _gauss_point_velocity(v, n, n1, 1, N1, 1.0 - N1, vm1)
                P2 += half * _gauss_point_velocity(v, n, n1, 2, N1, 1.0 - N1, vm1)
        M += mRU
        P0 += mRU * v[nt, 0]
        P1 += mRU * v[nt, 1]
        P2 += mRU * v[nt, 2]
    vc = (P0 / M, P1 / M, P2 / M)
    kinetic = 0.5 * ms * (vc[0] * vc[0] + vc[1] * vc[1] + vc[2] * vc[2])
    elastic = 0.0
    for j in range(m):
        n1 = node_start[j]
        nt = n1 + node_count[j] - 1
        vm1 = vm1_all[j]
        for n in range(n1, nt):
            Lp = p[n + 1] - p[n]
            half = 0.5 * rhoA * Lp
            for N1 in (0.5 + g, 0.5 - g):
                w2 = 0.0
                for k in range(3):
                    w = _gauss_point_velocity(v, n, n1, k, N1, 1.0 - N1, vm1) - vc[k]
                    w2 += w * w
                kinetic += 0.5 * half * w2
            eps = element_strain(x[n, 0], x[n, 1], x[n, 2], x[n + 1, 0], x[n + 1, 1],
                                 x[n + 1, 2], Lp)[0]
            elastic += 0.5 * tension_from_strain(ea, eps) * eps * Lp
        w2 = 0.0
        for k in range(3):
            w = v[nt, k] - vc[k]
            w2 += w * w
        kinetic += 0.5 * mRU * w2
    om = hub[9:12]
    for a in range(3):
        for c in range(3):
            kinetic += 0.5 * om[a] * H[a, c] * om[c]
    return kinetic + elastic


# ----------------------------------------------------------------------------
# assemble: residual and Jacobian of the stage equations
# ----------------------------------------------------------------------------
@njit(cache=True)
def _zero_jacobian(jac, lo):
    """The Jacobian blocks and local derivatives to zero (assemble with want_jac; a
    residual-only call zeroes just the residual: every record a call binds costs an
    atomic reference count per array, a few microseconds for a whole Workspace)."""
    jac.Dg[:] = 0.0
    jac.Up[:] = 0.0
    jac.Bm[:] = 0.0
    jac.Cm[:] = 0.0
    jac.Hh[:] = 0.0
    lo.Kd[:] = 0.0
    lo.Ko[:] = 0.0
    lo.Md[:] = 0.0
    lo.Mo[:] = 0.0
    lo.Cv2[:] = 0.0
    lo.msum[:] = 0.0
    lo.dRow_dTh[:] = 0.0
    lo.dRow_dOm[:] = 0.0
    lo.dRow_dKom[:] = 0.0
    lo.dHub_dx2[:] = 0.0
    lo.dHub_dv2[:] = 0.0
    lo.dHub_da2[:] = 0.0
    lo.dHub_dTh[:] = 0.0
    lo.dHub_dOm[:] = 0.0
    lo.dHub_dKom[:] = 0.0
    lo.dHub_db[:] = 0.0
    lo.dHub_dKth[:] = 0.0


@njit(cache=True, inline="always")
def _stage_nodes(A, A2, ci, Ua, x0, v0, i, dt, xs, vs):
    """Stage positions and velocities of every node from the unknowns (collocation)."""
    s = A.shape[0]
    for n in range(x0.shape[0]):
        for k in range(3):
            xv = x0[n, k] + ci * dt * v0[n, k]
            vv = v0[n, k]
            for j in range(s):
                xv += dt * dt * A2[i, j] * Ua[j, n, k]
                vv += dt * A[i, j] * Ua[j, n, k]
            xs[n, k] = xv
            vs[n, k] = vv


@njit(cache=True, inline="always")
def _tether_rows(model, state, thrust_n, i, b, G, R, dR, om, Kom, ci_dt, r_Vs, want_jac,
                 res_a, xs, vs, acc, local):
    """Rows of every tether's free nodes at stage i (docs/model.md §4, §9), the anchor
    reactions on the hub (added to r_Vs; their torque Σ r × T_b2gᵀ F_a returned) and,
    with want_jac, the local derivatives.

    Every element adds consistent-mass, tension and (first element only) mass-transport
    forces to its two end rows; the moving node's row is not an unknown and becomes λ;
    the remote unit adds its lumped mass and the tangential thrust along T_b2g Y'.
    One function for all tethers: each array is bound once per stage (numba counts a
    reference per binding, which costs more than the arithmetic here).
    """
    rhoA = model.rho_a_kg_m
    EA = model.ea_n
    mRU = model.remote_unit_mass_kg
    anchor, thrust_axis = model.anchor_body_m, model.thrust_axis_body
    node_start, node_count, p0, pdot, Ua = (state.node_start, state.node_count, state.p,
                                            state.pdot, state.Ua)
    Kd, Ko, Md, Mo, msum = local.Kd, local.Ko, local.Md, local.Mo, local.msum
    dRow_dTh, dHub_dTh = local.dRow_dTh, local.dHub_dTh
    torque_sum = (0.0, 0.0, 0.0)
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        ne = node_count[jt] - 1
        pd1 = pdot[jt]
        r = (anchor[jt, 0], anchor[jt, 1], anchor[jt, 2])
        wr = cross3(om, r)
        # moving node kinematics (C1 eliminated)
        x1 = mv3(R, r)
        v1 = mv3(R, wr)
        a1b = add3(cross3(Kom, r), cross3(om, wr))
        a1 = mv3(R, a1b)
        for k in range(3):
            xs[n1, k] = x1[k]
            vs[n1, k] = v1[k]
        for n in range(n1, n1 + ne + 1):
            X0, X1, X2 = xs[n, 0], xs[n, 1], xs[n, 2]
            for k in range(3):
                base = a1[k] if n == n1 else Ua[i, n, k]
                acc[n, k] = base + b[k] - (G[k, 0] * X0 + G[k, 1] * X1 + G[k, 2] * X2)
        lam0 = 0.0
        lam1 = 0.0
        lam2 = 0.0
        for e in range(ne):
            nA = n1 + e
            nB = nA + 1
            pA = p0[nA] + (pd1 * ci_dt if e == 0 else 0.0)
            Lp = p0[nB] - pA
            eps, Le, e0, e1, e2 = element_strain(xs[nA, 0], xs[nA, 1], xs[nA, 2],
                                                 xs[nB, 0], xs[nB, 1], xs[nB, 2], Lp)
            T = tension_from_strain(EA, eps)
            me = rhoA * Lp
            Maa = me / 3.0
            Mab = me / 6.0
            fA0 = Maa * acc[nA, 0] + Mab * acc[nB, 0] - T * e0
            fA1 = Maa * acc[nA, 1] + Mab * acc[nB, 1] - T * e1
            fA2 = Maa * acc[nA, 2] + Mab * acc[nB, 2] - T * e2
            fB0 = Mab * acc[nA, 0] + Maa * acc[nB, 0] + T * e0
            fB1 = Mab * acc[nA, 1] + Maa * acc[nB, 1] + T * e1
            fB2 = Mab * acc[nA, 2] + Maa * acc[nB, 2] + T * e2
            cxA = 0.0
            cxB = 0.0
            cvA = 0.0
            cvB = 0.0
            if e == 0 and pd1 != 0.0:
                # mass transport F_p (only the variable-length element has ṗ ≠ 0)
                cvA = 2.0 * rhoA * (pd1 / 3.0)
                cvB = 2.0 * rhoA * (pd1 / 6.0)
                cxA = cvA * (-pd1) / Lp
                cxB = cvB * (-pd1) / Lp
                D0 = xs[nB, 0] - xs[nA, 0]
                D1 = xs[nB, 1] - xs[nA, 1]
                D2 = xs[nB, 2] - xs[nA, 2]
                Dd0 = vs[nB, 0] - vs[nA, 0]
                Dd1 = vs[nB, 1] - vs[nA, 1]
                Dd2 = vs[nB, 2] - vs[nA, 2]
                fA0 += cvA * (-Dd0) + cxA * D0
                fA1 += cvA * (-Dd1) + cxA * D1
                fA2 += cvA * (-Dd2) + cxA * D2
                fB0 += cvB * (-Dd0) + cxB * D0
                fB1 += cvB * (-Dd1) + cxB * D1
                fB2 += cvB * (-Dd2) + cxB * D2
            if e == 0:
                lam0 += fA0
                lam1 += fA1
                lam2 += fA2
            else:
                res_a[i, nA, 0] += fA0
                res_a[i, nA, 1] += fA1
                res_a[i, nA, 2] += fA2
            res_a[i, nB, 0] += fB0
            res_a[i, nB, 1] += fB1
            res_a[i, nB, 2] += fB2
            if not want_jac:
                continue
            # element stiffness k = EA/L_p eeᵀ + T/L_e (I − eeᵀ) (zero when slack)
            ka = EA / Lp if eps > 0.0 else 0.0
            kb = T / Le if eps > 0.0 else 0.0
            if e == 0:
                _first_element_derivatives(model, state, i, jt, R, dR, om, a1b, wr, G, ka,
                                           kb, (e0, e1, e2), Maa, Mab, cxA, cxB, cvA, cvB,
                                           Lp, local)
            else:
                ev = (e0, e1, e2)
                for a_ in range(3):
                    for c_ in range(3):
                        kac = (ka - kb) * ev[a_] * ev[c_] + (kb if a_ == c_ else 0.0)
                        Kd[i, nA, a_, c_] += kac - Maa * G[a_, c_]
                        Kd[i, nB, a_, c_] += kac - Maa * G[a_, c_]
                        Ko[i, nA, a_, c_] += -kac - Mab * G[a_, c_]
                Md[i, nA] += Maa
                Md[i, nB] += Maa
                Mo[i, nA] += Mab
                msum[i, nA] += Maa + Mab
                msum[i, nB] += Maa + Mab
        # ---- the remote unit at the tip: lumped mass, tangential thrust along T_b2g Y'
        nt = n1 + ne
        Fthr = thrust_n[jt]
        yp = (thrust_axis[jt, 0], thrust_axis[jt, 1], thrust_axis[jt, 2])
        thr = mv3(R, yp)
        for k in range(3):
            res_a[i, nt, k] += mRU * acc[nt, k] - Fthr * thr[k]
        if want_jac:
            Md[i, nt] += mRU
            for a_ in range(3):
                for c_ in range(3):
                    Kd[i, nt, a_, c_] -= mRU * G[a_, c_]
            msum[i, nt] += mRU
            for q in range(3):
                col = mv3(dR[q], yp)
                for a_ in range(3):
                    dRow_dTh[i, nt, a_, q] -= Fthr * col[a_]
        # ---- anchor reaction on the hub: F_a = −λ − ρA ṗ² D/L_p, plus the momentum flux
        # ρA ṗ v₁ in r_Vs; torque r × T_b2gᵀ F_a
        Lp0 = p0[n1 + 1] - (p0[n1] + pd1 * ci_dt)
        qf = rhoA * pd1 * pd1
        Fa = (-lam0 - qf * (xs[n1 + 1, 0] - xs[n1, 0]) / Lp0,
              -lam1 - qf * (xs[n1 + 1, 1] - xs[n1, 1]) / Lp0,
              -lam2 - qf * (xs[n1 + 1, 2] - xs[n1, 2]) / Lp0)
        for k in range(3):
            r_Vs[k] -= Fa[k] + rhoA * pd1 * v1[k]
        if want_jac:
            # dRᵀ/dΘ_q part of the torque derivative
            for q in range(3):
                colq = cross3(r, mtv3(dR[q], Fa))
                for a_ in range(3):
                    dHub_dTh[i, 6 + a_, q] -= colq[a_]
        torque_sum = add3(torque_sum, cross3(r, mtv3(R, Fa)))
    return torque_sum


# error_model="numpy": no zero test before each division (see kernels.assemble)
@njit(cache=True, error_model="numpy")
def _first_element_derivatives(model, state, i, jt, R, dR, om, a1b, wr, G, ka, kb, ev,
                               Maa, Mab, cxA, cxB, cvA, cvB, Lp, local):
    """Derivatives of λ and of node 2's row through the moving node, whose position,
    velocity and acceleration depend on the hub's Θ, ω and K_ω; and of the anchor force
    on the hub F_a = −λ − ρA ṗ² D/L_p, F_h = F_a + ρA ṗ v₁ (once per tether and stage).

    Its 3×3 matrices are the rows of local.m3 (no allocation: an allocation costs more
    than a 3×3 product); each loop computes what the matrix expression in its comment
    does, in the same order."""
    rhoA = model.rho_a_kg_m
    n1 = state.node_start[jt]
    nB = n1 + 1
    pd1 = state.pdot[jt]
    r = model.anchor_body_m[jt]
    w = local.m3
    k, dlam_dx1, dlam_dx2, dB_dx1 = w[0], w[1], w[2], w[3]
    dx1_dTh, dv1_dTh, da1_dTh, Sr = w[4], w[5], w[6], w[7]
    dv1_dOm, Wm, da1_dOm, prod = w[8], w[9], w[10], w[11]
    dFa_dx2, dFa_dx1, dFa_dTh, dFa_dOm = w[12], w[13], w[14], w[15]
    dFa_dKom, dFh_dTh, dFh_dOm, SrRt = w[16], w[17], w[18], w[19]
    for a_ in range(3):
        for c_ in range(3):
            k[a_, c_] = (ka - kb) * ev[a_] * ev[c_]
        k[a_, a_] += kb
    # dlam_dx1 = k − Maa G, dlam_dx2 = dB_dx1 = −k − Mab G
    for a_ in range(3):
        for c_ in range(3):
            dlam_dx1[a_, c_] = k[a_, c_] - Maa * G[a_, c_]
            dlam_dx2[a_, c_] = -k[a_, c_] - Mab * G[a_, c_]
            dB_dx1[a_, c_] = -k[a_, c_] - Mab * G[a_, c_]
    for a_ in range(3):
        dlam_dx1[a_, a_] -= cxA
        dlam_dx2[a_, a_] += cxA
        dB_dx1[a_, a_] -= cxB
    Kd = local.Kd
    for a_ in range(3):
        for c_ in range(3):
            Kd[i, nB, a_, c_] += k[a_, c_] - Maa * G[a_, c_]
        Kd[i, nB, a_, a_] += cxB
    local.Md[i, nB] += Maa
    local.Cv2[i, nB] = -cvB
    local.msum[i, nB] += Maa + Mab
    # kinematic derivatives of the moving node
    for q in range(3):
        col = mv3(dR[q], r)
        colv = mv3(dR[q], wr)
        cola = mv3(dR[q], a1b)
        for a_ in range(3):
            dx1_dTh[a_, q] = col[a_]
            dv1_dTh[a_, q] = colv[a_]
            da1_dTh[a_, q] = cola[a_]
    # Sr = S(r); dv1_dOm = −T_b2g S(r)
    Sr[0, 0] = 0.0
    Sr[0, 1] = -r[2]
    Sr[0, 2] = r[1]
    Sr[1, 0] = r[2]
    Sr[1, 1] = 0.0
    Sr[1, 2] = -r[0]
    Sr[2, 0] = -r[1]
    Sr[2, 1] = r[0]
    Sr[2, 2] = 0.0
    mm3_into(prod, R, Sr)
    for a_ in range(3):
        for c_ in range(3):
            dv1_dOm[a_, c_] = -prod[a_, c_]
    # ∂[ω×(ω×r)]/∂ω = ω rᵀ + (ω·r) I − 2 r ωᵀ
    wdr = om[0] * r[0] + om[1] * r[1] + om[2] * r[2]
    for a_ in range(3):
        for c_ in range(3):
            Wm[a_, c_] = om[a_] * r[c_] - 2.0 * r[a_] * om[c_]
        Wm[a_, a_] += wdr
    mm3_into(da1_dOm, R, Wm)
    da1_dKom = dv1_dOm
    # row B (node 2) against the hub through the moving node:
    # dRow_dTh += dB_dx1 dx1_dTh + cvB dv1_dTh + Mab da1_dTh,
    # dRow_dOm += cvB dv1_dOm + Mab da1_dOm, dRow_dKom += Mab da1_dKom
    mm3_into(prod, dB_dx1, dx1_dTh)
    dRow_dTh, dRow_dOm, dRow_dKom = local.dRow_dTh, local.dRow_dOm, local.dRow_dKom
    for a_ in range(3):
        for c_ in range(3):
            dRow_dTh[i, nB, a_, c_] += (prod[a_, c_] + cvB * dv1_dTh[a_, c_]
                                        + Mab * da1_dTh[a_, c_])
            dRow_dOm[i, nB, a_, c_] += cvB * dv1_dOm[a_, c_] + Mab * da1_dOm[a_, c_]
            dRow_dKom[i, nB, a_, c_] += Mab * da1_dKom[a_, c_]
    q_ = rhoA * pd1 * pd1 / Lp
    for a_ in range(3):
        for c_ in range(3):
            dFa_dx2[a_, c_] = -dlam_dx2[a_, c_]
            dFa_dx1[a_, c_] = -dlam_dx1[a_, c_]
    for a_ in range(3):
        dFa_dx2[a_, a_] -= q_
        dFa_dx1[a_, a_] += q_
    dFa_dv2 = cvA  # × I
    dFa_dv1 = -cvA  # × I
    dFa_da2 = -Mab
    dFa_da1 = -Maa
    dFa_db = -(Maa + Mab)
    # dFa_dTh = dFa_dx1 dx1_dTh + dFa_dv1 dv1_dTh + dFa_da1 da1_dTh,
    # dFa_dOm = dFa_dv1 dv1_dOm + dFa_da1 da1_dOm, dFa_dKom = dFa_da1 da1_dKom,
    # dFh_dTh = dFa_dTh + ρA ṗ dv1_dTh, dFh_dOm = dFa_dOm + ρA ṗ dv1_dOm
    mm3_into(prod, dFa_dx1, dx1_dTh)
    rhoA_pd1 = rhoA * pd1
    for a_ in range(3):
        for c_ in range(3):
            dFa_dTh[a_, c_] = (prod[a_, c_] + dFa_dv1 * dv1_dTh[a_, c_]
                               + dFa_da1 * da1_dTh[a_, c_])
            dFa_dOm[a_, c_] = dFa_dv1 * dv1_dOm[a_, c_] + dFa_da1 * da1_dOm[a_, c_]
            dFa_dKom[a_, c_] = dFa_da1 * da1_dKom[a_, c_]
            dFh_dTh[a_, c_] = dFa_dTh[a_, c_] + rhoA_pd1 * dv1_dTh[a_, c_]
            dFh_dOm[a_, c_] = dFa_dOm[a_, c_] + rhoA_pd1 * dv1_dOm[a_, c_]
    # SrRt = S(r) T_b2gᵀ (each entry summed from 0.0 over l in order)
    for a_ in range(3):
        for c_ in range(3):
            acc = 0.0
            for l_ in range(3):
                acc += Sr[a_, l_] * R[c_, l_]
            SrRt[a_, c_] = acc
    # r_Vs = m_s b − Σ F_h ; r_ω = … − Σ S(r) Rᵀ F_a
    dHub_dx2, dHub_dv2, dHub_da2, dHub_db = (local.dHub_dx2, local.dHub_dv2, local.dHub_da2,
                                             local.dHub_db)
    for a_ in range(3):
        for c_ in range(3):
            dHub_dx2[i, jt, a_, c_] -= dFa_dx2[a_, c_]
        dHub_dv2[i, jt, a_, a_] -= dFa_dv2
        dHub_da2[i, jt, a_, a_] -= dFa_da2
        dHub_db[i, a_, a_] -= dFa_db
    mm3_into(prod, SrRt, dFa_dx2)  # the torque's derivative against node 2's position
    for a_ in range(3):
        for c_ in range(3):
            dHub_dx2[i, jt, 6 + a_, c_] -= prod[a_, c_]
            dHub_dv2[i, jt, 6 + a_, c_] -= SrRt[a_, c_] * dFa_dv2
            dHub_da2[i, jt, 6 + a_, c_] -= SrRt[a_, c_] * dFa_da2
            dHub_db[i, 6 + a_, c_] -= SrRt[a_, c_] * dFa_db
    dHub_dTh, dHub_dOm, dHub_dKom = local.dHub_dTh, local.dHub_dOm, local.dHub_dKom
    for a_ in range(3):
        for c_ in range(3):
            dHub_dTh[i, a_, c_] -= dFh_dTh[a_, c_]
            dHub_dOm[i, a_, c_] -= dFh_dOm[a_, c_]
            dHub_dKom[i, a_, c_] -= dFa_dKom[a_, c_]
    # torque S(r) Rᵀ F_a; its dRᵀ/dΘ part is added once λ is complete
    mm3_into(prod, SrRt, dFa_dTh)
    for a_ in range(3):
        for c_ in range(3):
            dHub_dTh[i, 6 + a_, c_] -= prod[a_, c_]
    mm3_into(prod, SrRt, dFa_dOm)
    for a_ in range(3):
        for c_ in range(3):
            dHub_dOm[i, 6 + a_, c_] -= prod[a_, c_]
    mm3_into(prod, SrRt, dFa_dKom)
    for a_ in range(3):
        for c_ in range(3):
            dHub_dKom[i, 6 + a_, c_] -= prod[a_, c_]


@njit(cache=True, inline="always")
def _hub_rows(law, continuous_control, mu, i, ti, th, om, Xs, Kth, Kom, ms, H, torque_sum,
              r_Vs, held_torque, want_jac, res_h, desired, desired_t_s, attitude_scratch, Jk,
              dHub_dTh, dHub_dOm, dHub_db, dHub_dKom, dHub_dKth):
    """Hub rows of stage i: r_Vs (already holding m_s b − Σ F_h), r_Θ = K_Θ − J(Θ) ω and
    r_ω = H K_ω + ω × Hω − τ_c − M_g − Σ r × T_b2gᵀ F_a. (The arrays of StageWork and
    LocalDerivatives it uses, not the records: a record binds all its arrays.)"""
    Hom = mv3(H, om)
    r_om = sub3(add3(mv3(H, Kom), cross3(om, Hom)), torque_sum)
    if continuous_control:
        th_d, thd_d, thdd_d = _desired_at_stage(law, i, ti, desired, desired_t_s,
                                                 attitude_scratch)
        r_om = sub3(r_om, pd_net_torque(th, om, th_d, thd_d, thdd_d, law.kp, law.kd,
                                        law.inertia_kg_m2))
        if want_jac:
            pd_net_torque_jacobian_sub(dHub_dTh[i, 6:9], dHub_dOm[i, 6:9], th, om, th_d,
                                       thd_d, thdd_d, law.kp, law.kd, law.inertia_kg_m2)
    else:
        r_om = sub3(sub3(r_om, held_torque), gravity_gradient_torque_body(th, Xs, H, mu))
    kinematic_matrix_into(Jk, th)
    r_th = sub3(Kth, mv3(Jk, om))
    for k in range(3):
        res_h[i, k] = r_Vs[k]
        res_h[i, 3 + k] = r_th[k]
        res_h[i, 6 + k] = r_om[k]
    if want_jac:
        for a_ in range(3):
            dHub_db[i, a_, a_] += ms
        dHub_dKom[i, 6:9] += H
        # gyroscopic ∂(ω × Hω)/∂ω = S(ω) H − S(Hω), summed as dense.mm3_into (no allocation)
        S_om = skew3_rows(om)
        S_Hom = skew3_rows(Hom)
        for a_ in range(3):
            Sa, Sb = S_om[a_], S_Hom[a_]
            for c_ in range(3):
                acc = 0.0
                for l_ in range(3):
                    acc += Sa[l_] * H[l_, c_]
                dHub_dOm[i, 6 + a_, c_] += acc - Sb[c_]
        _kinematic_rate_jacobian_sub(dHub_dTh[i, 3:6], th, om)
        dHub_dOm[i, 3:6] -= Jk
        for a_ in range(3):
            dHub_dKth[i, 3 + a_, a_] = 1.0


@njit(cache=True, inline="always")
def _desired_at_stage(law, i, ti, desired, desired_t_s, scratch):
    """Θ_d, Θ̇_d, Θ̈_d at stage time ti (s), cached per stage: every Newton iteration of a
    step asks for the same stage times. scratch: (4, 3, 3), for desired_attitude_into."""
    d = desired[i]
    if desired_t_s[i] != ti:
        desired_attitude_into(d, ti, law.initial_rotation, law.desired_omega_rad_s, scratch)
        desired_t_s[i] = ti
    return d[0:3], d[3:6], d[6:9]


@njit(cache=True, inline="always")
def _kinematic_rate_jacobian_sub(D, euler, omega):
    """D −= ∂(J(Θ) ω)/∂Θ (3×3 view, in place) by complex step, on tuples (no
    allocation)."""
    h = 1e-30
    pert = 1j * h
    ec = (complex(euler[0]), complex(euler[1]), complex(euler[2]))
    oc = (complex(omega[0]), complex(omega[1]), complex(omega[2]))
    for k in range(3):
        e1 = (ec[0] + pert if k == 0 else ec[0], ec[1] + pert if k == 1 else ec[1],
              ec[2] + pert if k == 2 else ec[2])
        f = mv3_rows(kinematic_matrix_rows(e1), oc)
        for r in range(3):
            D[r, k] -= f[r].imag / h


# error_model="numpy": no zero test before each division (see kernels.assemble)
@njit(cache=True, error_model="numpy")
def _couple_stages(tab, state, dt, jac, local, Gs):
    """Combine the per-stage local derivatives into the stage-coupled Jacobian blocks
    (chain rule through x_i = … + Δt² Σ A²_ij a_j, v_i = … + Δt Σ A_ij a_j)."""
    s = tab.A.shape[0]
    m = state.node_start.shape[0]
    Dg, Up, Bm, Cm, Hh = jac.Dg, jac.Up, jac.Bm, jac.Cm, jac.Hh
    lo = local
    Kd, Ko, Md, Mo, Cv2, msum = lo.Kd, lo.Ko, lo.Md, lo.Mo, lo.Cv2, lo.msum
    dRow_dTh, dRow_dOm, dRow_dKom = lo.dRow_dTh, lo.dRow_dOm, lo.dRow_dKom
    dHub_dx2, dHub_dv2, dHub_da2 = lo.dHub_dx2, lo.dHub_dv2, lo.dHub_da2
    dHub_dTh, dHub_dOm, dHub_dKom = lo.dHub_dTh, lo.dHub_dOm, lo.dHub_dKom
    dHub_db, dHub_dKth = lo.dHub_db, lo.dHub_dKth
    A, A2 = tab.A, tab.A2
    node_start, node_count = state.node_start, state.node_count
    dbdK = np.empty((3, 3))
    for i in range(s):
        Gi = Gs[i]
        for j in range(s):
            dij = 1.0 if i == j else 0.0
            wx = dt * dt * A2[i, j]
            wv = dt * A[i, j]
            # ∂b_i/∂K_Vs,j = δ_ij I − Δt² A²_ij G_i
            for a_ in range(3):
                for c_ in range(3):
                    dbdK[a_, c_] = -wx * Gi[a_, c_] + (dij if a_ == c_ else 0.0)
            for jt in range(m):
                n1 = node_start[jt]
                last = n1 + node_count[jt] - 1
                for n in range(n1 + 1, last + 1):
                    ms_in = msum[i, n]
                    for a_ in range(3):
                        ra = 3 * i + a_
                        for c_ in range(3):
                            ca = 3 * j + c_
                            Dg[n, ra, ca] += wx * Kd[i, n, a_, c_]
                            if n < last:
                                Up[n, ra, ca] += wx * Ko[i, n, a_, c_]
                            # hub columns: K_Vs, K_Θ, K_ω of stage j
                            Bm[n, ra, 9 * j + c_] += ms_in * dbdK[a_, c_]
                            Bm[n, ra, 9 * j + 3 + c_] += wv * dRow_dTh[i, n, a_, c_]
                            Bm[n, ra, 9 * j + 6 + c_] += (wv * dRow_dOm[i, n, a_, c_]
                                                          + dij * dRow_dKom[i, n, a_, c_])
                        Dg[n, ra, 3 * j + a_] += dij * Md[i, n] + wv * Cv2[i, n]
                        if n < last:
                            Up[n, ra, 3 * j + a_] += dij * Mo[i, n]
                # hub rows against node 2
                for hr in range(9):
                    for c_ in range(3):
                        Cm[jt, 9 * i + hr, 3 * j + c_] += (
                            dij * dHub_da2[i, jt, hr, c_]
                            + wx * dHub_dx2[i, jt, hr, c_]
                            + wv * dHub_dv2[i, jt, hr, c_])
            for hr in range(9):
                for c_ in range(3):
                    acc_b = 0.0
                    for q in range(3):
                        acc_b += dHub_db[i, hr, q] * dbdK[q, c_]
                    Hh[9 * i + hr, 9 * j + c_] += acc_b
                    Hh[9 * i + hr, 9 * j + 3 + c_] += (wv * dHub_dTh[i, hr, c_]
                                                      + dij * dHub_dKth[i, hr, c_])
                    Hh[9 * i + hr, 9 * j + 6 + c_] += (wv * dHub_dOm[i, hr, c_]
                                                      + dij * dHub_dKom[i, hr, c_])


# error_model="numpy": float divisions as IEEE (a zero divisor gives inf/NaN, which
# the Newton iteration's finite-residual test rejects) instead of numba's test and
# branch to raise ZeroDivisionError before each one; results are otherwise the same
@njit(cache=True, error_model="numpy")
def assemble(setup, state, controls, t0, dt, want_jac, work):
    """Residuals of the s-stage collocation equations at the unknowns (state.Ua, state.Uh)
    for the step from t0 (s) of size dt (s), into work.res_a, work.res_h; with want_jac
    also the Jacobian blocks work.jacobian (see BlockJacobian).

    Per stage: the hub's stage state, the stage states of the nodes, every tether's
    rows and anchor reaction (`_tether_rows`), the hub rows (`_hub_rows`); then the
    stage coupling of the Jacobian (`_couple_stages`).
    """
    tab, model, law = setup.tableau, setup.model, setup.law
    A, A2, c = tab.A, tab.A2, tab.c
    s = A.shape[0]
    m = state.node_start.shape[0]
    hub0, Uh, p, pdot, node_start = state.hub, state.Uh, state.p, state.pdot, state.node_start
    res_a, res_h, stage, local = work.res_a, work.res_h, work.stage, work.local
    mu = model.sun_mu_m3_s2
    res_a[:] = 0.0
    res_h[:] = 0.0
    if want_jac:
        _zero_jacobian(work.jacobian, local)
    p1, Xs, th, om, R, H, dR = stage.p1, stage.Xs, stage.th, stage.om, stage.R, stage.H, stage.dR
    for i in range(s):
        ci_dt = c[i] * dt
        ti = t0 + ci_dt
        # ---- hub stage state
        for k in range(3):
            Xs[k] = hub0[k] + ci_dt * hub0[3 + k]
            th[k] = hub0[6 + k]
            om[k] = hub0[9 + k]
        for j in range(s):
            for k in range(3):
                Xs[k] += dt * dt * A2[i, j] * Uh[j, k]
                th[k] += dt * A[i, j] * Uh[j, 3 + k]
                om[k] += dt * A[i, j] * Uh[j, 6 + k]
        g = sun_gravity(Xs, mu)
        G = stage.Gs[i]
        tidal_tensor_into(G, Xs, mu)
        b = (Uh[i, 0] - g[0], Uh[i, 1] - g[1], Uh[i, 2] - g[2])
        rotation_b2g_into(R, th)
        if want_jac:
            rotation_b2g_derivatives_into(dR, th)
        for jt in range(m):
            p1[jt] = p[node_start[jt]] + pdot[jt] * ci_dt
        ms = hub_mass_and_inertia_into(H, model, p1, state.p1_initial)
        _stage_nodes(A, A2, c[i], state.Ua, state.x, state.v, i, dt, stage.xs, stage.vs)
        r_Vs = stage.r_Vs
        for k in range(3):
            r_Vs[k] = ms * b[k]
        Kom = Uh[i, 6:9]
        torque_sum = _tether_rows(model, state, controls.thrust_n, i, b, G, R, dR, om, Kom,
                                  ci_dt, r_Vs, want_jac, res_a, stage.xs, stage.vs,
                                  stage.acc, local)
        _hub_rows(law, setup.continuous_control, mu, i, ti, th, om, Xs, Uh[i, 3:6], Kom, ms,
                  H, torque_sum, r_Vs, controls.torque_body_nm, want_jac, res_h,
                  stage.desired, stage.desired_t_s, stage.attitude_scratch, stage.Jk,
                  local.dHub_dTh,
                  local.dHub_dOm, local.dHub_db, local.dHub_dKom, local.dHub_dKth)
    if want_jac:
        _couple_stages(tab, state, dt, work.jacobian, local, stage.Gs)
