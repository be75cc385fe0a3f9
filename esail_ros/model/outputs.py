"""Derived outputs of a state (docs/model.md §11) and the invariants of §16: energy, linear
and angular momentum, mass. Evaluated at output times; the energy is compiled
(`kernels.system_energy_j`), since the energy guard of the integrator evaluates it at every step
(docs/model.md §18)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .dense import cross3, mtv3, mv3, sub3
from .frames import quaternion_xyzw_from_euler, rotation_b2g
from .parameters import ModelParameters
from .tether import SystemState, anchor_frames

_GAUSS2_XI = np.array([-1.0, 1.0]) / np.sqrt(3.0)  # two-point Gauss nodes, weights 1


@dataclass
class TetherOutputs:
    """Per-tether outputs, each an array of shape (m,) (SI, rad)."""

    libration_in_plane_rad: np.ndarray
    libration_out_of_plane_rad: np.ndarray
    libration_in_plane_rate_rad_s: np.ndarray
    libration_out_of_plane_rate_rad_s: np.ndarray
    remote_unit_spin_rate_rad_s: np.ndarray
    deployed_length_m: np.ndarray
    tension_hub_n: np.ndarray
    tension_remote_unit_n: np.ndarray
    element_count: np.ndarray
    element_tension_n: list  # per tether, (n_j,) tension of every element


def element_tensions(params: ModelParameters, state: SystemState, j: int) -> np.ndarray:
    """Tension T = EA max(ε, 0) of every element of tether j, hub to tip (N)."""
    sl = state.nodes_of(j)
    x, p = state.x[sl], state.p[sl]
    Le = np.linalg.norm(np.diff(x, axis=0), axis=1)
    Lp = np.diff(p)
    return params.ea_n * np.maximum((Le - Lp) / Lp, 0.0)


def material_velocity(state: SystemState, j: int) -> np.ndarray:
    """Velocities of the material points at tether j's nodes (relative, global axes).

    Equal to the node velocities except at the moving node, where the reeled-out
    material moves at −ṗ₁ (x₂ − x₁)/L₁ relative to the anchor.
    """
    sl = state.nodes_of(j)
    v = state.v[sl].copy()
    x, p = state.x[sl], state.p[sl]
    v[0] -= state.pdot[j] * (x[1] - x[0]) / (p[1] - p[0])
    return v


@njit(cache=True)
def chord_libration(R, om, frame, d, dd):
    """(α, β, α̇, β̇) (rad, rad/s) of a tether's chord d = x_tip − x₁ with rate dd (global
    axes), for the hub rotation R = T_b2g, body rate om and the anchor frame's rows
    `frame` (Eq. 37-38): the one computation of the published libration and of the
    feedback thrust law's input. Tuples, no allocation."""
    db = mtv3(R, d)
    # d/dt(Rᵀ d) = Rᵀ ḋ − ω × (Rᵀ d)
    ddb = sub3(mtv3(R, dd), cross3(om, db))
    ra = mv3(frame, db)
    rad = mv3(frame, ddb)
    rho2 = ra[0] * ra[0] + ra[1] * ra[1]
    rho = np.sqrt(rho2)
    rhod = (ra[0] * rad[0] + ra[1] * rad[1]) / rho
    return (np.arctan2(ra[1], ra[0]), np.arctan2(ra[2], rho),
            (ra[0] * rad[1] - ra[1] * rad[0]) / rho2,
            (rho * rad[2] - ra[2] * rhod) / (rho2 + ra[2] * ra[2]))


@njit(cache=True)
def _tether_kinematics(hub, x, v, p, node_start, node_count, frames, ea):
    """Per-tether libration (Eq. 37-38) and rates, remote-unit spin rate about Z_b,
    deployed length and element tensions, for all tethers (compiled: called at every
    output and every ROS publish)."""
    m = node_start.shape[0]
    out = np.zeros((8, m))
    tension = np.zeros(x.shape[0] - m)
    R = rotation_b2g(hub[6:9])
    om = hub[9:12]
    zb = R[:, 2].copy()
    k_el = 0
    for j in range(m):
        n1 = node_start[j]
        nt = n1 + node_count[j] - 1
        out[0, j], out[1, j], out[2, j], out[3, j] = chord_libration(
            R, om, frames[j], sub3(x[nt], x[n1]), sub3(v[nt], v[n1]))
        r_tip = x[nt]
        r_perp = r_tip - np.dot(r_tip, zb) * zb
        out[4, j] = np.dot(np.cross(r_tip, v[nt]), zb) / np.dot(r_perp, r_perp)
        out[5, j] = p[nt] - p[n1]
        for n in range(n1, nt):
            Le = np.sqrt(np.sum((x[n + 1] - x[n]) ** 2))
            Lp = p[n + 1] - p[n]
            tension[k_el] = max(ea * (Le - Lp) / Lp, 0.0)
            k_el += 1
        out[6, j] = tension[k_el - (nt - n1)]
        out[7, j] = tension[k_el - 1]
    return out, tension


@njit(cache=True)
def constraint_violation(anchor_body, hub, x, node_start):
    """max_j |x₁,j − T_b2g(Θ) X_anc,j| (m): constraint C1 on the stored moving nodes
    (zero up to rounding: the integrator places them there)."""
    R = rotation_b2g(hub[6:9])
    worst = 0.0
    for j in range(node_start.shape[0]):
        d = sub3(x[node_start[j]], mv3(R, anchor_body[j]))
        worst = max(worst, np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]))
    return worst


def tether_outputs(params: ModelParameters, state: SystemState,
                   frames: np.ndarray | None = None) -> TetherOutputs:
    """Libration angles and rates (Eq. 37-38), spin rate, tensions and lengths.

    frames : anchor frames (m, 3, 3) if already at hand (see anchor_frames).
    """
    if frames is None:
        frames = anchor_frames(params)
    out, tension = _tether_kinematics(state.hub, state.x, state.v, state.p, state.node_start,
                                      state.node_count, frames, params.ea_n)
    counts = state.node_count - 1
    splits = np.cumsum(counts)[:-1]
    return TetherOutputs(out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7],
                         counts.copy(), np.split(tension, splits))


def hub_mass_kg(params: ModelParameters, state: SystemState) -> float:
    """m_s(t) = m_s,init − ρA Σ (material reeled out so far) (Eq. 18)."""
    deployed = state.p1_initial - state.p[state.node_start]
    return params.hub_mass_kg - params.rho_a_kg_m * float(np.sum(deployed))


def hub_inertia_kg_m2(params: ModelParameters, state: SystemState,
                      anchors: np.ndarray | None = None) -> np.ndarray:
    """Body-frame hub inertia: the reeled-out material leaves from the anchors, so
    H(t) = H₀ − ρA Σ_j ΔL_j (|r_j|² I − r_j r_jᵀ) (**Decision**, see README)."""
    H = params.hub_inertia_kg_m2.copy()
    deployed = state.p1_initial - state.p[state.node_start]
    if anchors is None:
        anchors = params.anchor_positions_body_m
    r2 = np.einsum("ji,ji->j", anchors, anchors)
    w = params.rho_a_kg_m * deployed
    H -= np.eye(3) * np.dot(w, r2) - np.einsum("j,ja,jb->ab", w, anchors, anchors)
    return H


def _tether_quadrature(params: ModelParameters, state: SystemState, j: int):
    """Gauss points of tether j: masses (kg), positions and material velocities."""
    sl = state.nodes_of(j)
    x, p = state.x[sl], state.p[sl]
    vm = material_velocity(state, j)
    v = state.v[sl]
    Lp = np.diff(p)
    pts, vels, masses = [], [], []
    for xi in _GAUSS2_XI:
        N1, N2 = 0.5 * (1 - xi), 0.5 * (1 + xi)
        pts.append(N1 * x[:-1] + N2 * x[1:])
        # material velocity is linear in ξ over an element (ALE term at the moving node)
        va = v[:-1].copy()
        va[0] = vm[0]
        vels.append(N1 * va + N2 * v[1:])
        masses.append(0.5 * params.rho_a_kg_m * Lp)
    return np.concatenate(pts), np.concatenate(vels), np.concatenate(masses)


def point_masses(params: ModelParameters, state: SystemState):
    """Every mass of the system as (mass kg, position m, velocity m/s) relative to the hub
    CoM: the hub (with the stored tether) at the origin, tether Gauss points, remote
    units. Exact for the quadratic invariants of the linear elements."""
    ms = [np.array([hub_mass_kg(params, state)])]
    xs = [np.zeros((1, 3))]
    vs = [np.zeros((1, 3))]
    for j in range(state.tether_count):
        pt, vel, mass = _tether_quadrature(params, state, j)
        ms.append(mass)
        xs.append(pt)
        vs.append(vel)
        sl = state.nodes_of(j)
        ms.append(np.array([params.remote_unit_mass_kg]))
        xs.append(state.x[sl][-1:])
        vs.append(state.v[sl][-1:])
    return np.concatenate(ms), np.vstack(xs), np.vstack(vs)


def total_mass_kg(params: ModelParameters, state: SystemState) -> float:
    """Hub + tether + remote-unit mass (kg): conserved."""
    m, _, _ = point_masses(params, state)
    return float(np.sum(m))


def momentum_about_com(params: ModelParameters, state: SystemState):
    """(P, L): linear momentum (kg m/s) in the frame moving with the hub and angular
    momentum about the system's CoM (kg m²/s), global axes, from relative coordinates.

    Linear momentum in an inertial frame is P + M_total V_s.
    """
    m, x, v = point_masses(params, state)
    M = m.sum()
    x_cm = (m[:, None] * x).sum(axis=0) / M
    v_cm = (m[:, None] * v).sum(axis=0) / M
    P = (m[:, None] * v).sum(axis=0)
    L_orb = np.sum(m[:, None] * np.cross(x - x_cm, v - v_cm), axis=0)
    R = rotation_b2g(state.hub[6:9])
    L_spin = R @ (hub_inertia_kg_m2(params, state) @ state.hub[9:12])
    return P, L_orb + L_spin


def energy_j(params: ModelParameters, state: SystemState, model=None) -> float:
    """Kinetic + elastic energy in the frame of the system's CoM (J):
    `kernels.system_energy_j` (compiled, the one computation). Without the Sun and
    without external torque, thrust or reeling this is the conserved total energy.

    model : the run's `kernels.ModelConstants` if at hand (else built from params).
    """
    # imported here: kernels imports control.pd, whose package imports control.thrust,
    # which imports this module (a module-level import would close the circle)
    from .kernels import model_constants, system_energy_j

    if model is None:
        model = model_constants(params)
    return float(system_energy_j(model, state.hub, state.x, state.v, state.p, state.pdot,
                                 state.node_start, state.node_count, state.p1_initial))


def node_positions_body(state: SystemState) -> np.ndarray:
    """Node positions relative to the hub CoM in the body frame (m), shape (Nn, 3)."""
    R = rotation_b2g(state.hub[6:9])
    return state.x @ R


def hub_quaternion_xyzw(state: SystemState) -> np.ndarray:
    return quaternion_xyzw_from_euler(state.hub[6:9])
