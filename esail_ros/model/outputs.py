"""Derived outputs of a state (spec §11) and the invariants of spec §16: energy, linear
and angular momentum, mass. Plain numpy, evaluated at output times only."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def tether_outputs(params: ModelParameters, state: SystemState) -> TetherOutputs:
    """Libration angles and rates (Eq. 37-38), spin rate, tensions and lengths."""
    m = state.tether_count
    R = rotation_b2g(state.hub[6:9])
    omega = state.hub[9:12]
    frames = anchor_frames(params)
    z_b = R[:, 2]
    out = {k: np.zeros(m) for k in (
        "a", "b", "ad", "bd", "spin", "len", "th", "tr")}
    counts = np.zeros(m, dtype=np.int64)
    tensions = []
    for j in range(m):
        sl = state.nodes_of(j)
        x, v, p = state.x[sl], state.v[sl], state.p[sl]
        d = x[-1] - x[0]
        dd = v[-1] - v[0]
        # in the anchor frame; d/dt(Rᵀ d) = Rᵀ ḋ − ω × (Rᵀ d)
        db = R.T @ d
        ddb = R.T @ dd - np.cross(omega, db)
        ra = frames[j] @ db
        rad = frames[j] @ ddb
        alpha = np.arctan2(ra[1], ra[0])
        rho = np.hypot(ra[0], ra[1])
        beta = np.arctan2(ra[2], rho)
        rho2 = ra[0] ** 2 + ra[1] ** 2
        out["a"][j] = alpha
        out["b"][j] = beta
        out["ad"][j] = (ra[0] * rad[1] - ra[1] * rad[0]) / rho2
        rhod = (ra[0] * rad[0] + ra[1] * rad[1]) / rho
        out["bd"][j] = (rho * rad[2] - ra[2] * rhod) / (rho2 + ra[2] ** 2)
        # remote unit spin about Z_b: ((r × ṙ)·Z_b)/|r⊥|²
        r_tip, v_tip = x[-1], v[-1]
        r_perp = r_tip - np.dot(r_tip, z_b) * z_b
        out["spin"][j] = np.dot(np.cross(r_tip, v_tip), z_b) / np.dot(r_perp, r_perp)
        out["len"][j] = p[-1] - p[0]
        T = element_tensions(params, state, j)
        tensions.append(T)
        out["th"][j] = T[0]
        out["tr"][j] = T[-1]
        counts[j] = p.size - 1
    return TetherOutputs(out["a"], out["b"], out["ad"], out["bd"], out["spin"], out["len"],
                         out["th"], out["tr"], counts, tensions)


def hub_mass_kg(params: ModelParameters, state: SystemState) -> float:
    """m_s(t) = m_s,init − ρA Σ (material reeled out so far) (Eq. 18)."""
    deployed = state.p1_initial - state.p[state.node_start]
    return params.hub_mass_kg - params.rho_a_kg_m * float(np.sum(deployed))


def hub_inertia_kg_m2(params: ModelParameters, state: SystemState) -> np.ndarray:
    """Body-frame hub inertia: the reeled-out material leaves from the anchors, so
    H(t) = H₀ − ρA Σ_j ΔL_j (|r_j|² I − r_j r_jᵀ) (**Decision**, see README)."""
    H = params.hub_inertia_kg_m2.copy()
    deployed = state.p1_initial - state.p[state.node_start]
    for j, r in enumerate(params.anchor_positions_body_m):
        H -= params.rho_a_kg_m * deployed[j] * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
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


def energy_j(params: ModelParameters, state: SystemState) -> float:
    """Kinetic + elastic energy in the hub's translating frame (J), plus the hub's
    translational kinetic energy relative to the system CoM. Without the Sun and without
    external torque this is the conserved total energy in the CoM frame."""
    m, x, v = point_masses(params, state)
    M = m.sum()
    v_cm = (m[:, None] * v).sum(axis=0) / M
    kinetic = 0.5 * np.sum(m * np.sum((v - v_cm) ** 2, axis=1))
    omega = state.hub[9:12]
    kinetic += 0.5 * omega @ hub_inertia_kg_m2(params, state) @ omega
    elastic = 0.0
    for j in range(state.tether_count):
        sl = state.nodes_of(j)
        Lp = np.diff(state.p[sl])
        Le = np.linalg.norm(np.diff(state.x[sl], axis=0), axis=1)
        eps = np.maximum((Le - Lp) / Lp, 0.0)
        elastic += 0.5 * params.ea_n * np.sum(Lp * eps**2)
    return float(kinetic + elastic)


def node_positions_body(state: SystemState) -> np.ndarray:
    """Node positions relative to the hub CoM in the body frame (m), shape (Nn, 3)."""
    R = rotation_b2g(state.hub[6:9])
    return state.x @ R


def hub_quaternion_xyzw(state: SystemState) -> np.ndarray:
    return quaternion_xyzw_from_euler(state.hub[6:9])
