"""The state of the hub and the tethers, its initial value (docs/model.md §12), and element
division (docs/model.md §6).

Precision at 1 AU (docs/model.md §15): the hub's heliocentric position X_s is the only
heliocentric coordinate. Tether nodes are stored relative to the hub's centre of mass
(global axes), so strains never come from differences of 1.5e11 m numbers; the Sun acts
on them through the hub's acceleration and the tidal tensor.

Layout: the nodes of all tethers are concatenated; tether j owns nodes
node_start[j] .. node_start[j] + node_count[j] − 1, the first being the moving node at
its anchor and the last the remote unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frames import rotation_b2g
from .parameters import ModelParameters, ParameterError


@dataclass
class SystemState:
    """Everything that evolves in time, SI units.

    Attributes
    ----------
    t_s : simulation time (s).
    hub : (12,) X_s (m, heliocentric), V_s (m/s), Θ (rad, Z-Y-X), ω (rad/s, body).
    x, v : (Nn, 3) node positions and velocities relative to the hub CoM, global axes.
      For the moving node, v is the mesh (anchor) velocity; material velocity adds
      −ṗ₁ (x₂ − x₁)/L₁.
    p : (Nn,) material (unstretched arc-length) coordinate of every node (m).
    pdot : (m,) reel rate ṗ₁ of each tether (m/s, < 0 while deploying, 0 when jammed).
    node_start, node_count : (m,) node layout.
    p1_initial : (m,) p₁ at t = 0 (to get the material that has left the hub).
    Ua, Uh : stage unknowns of the last step, the predictor of the next.
    """

    t_s: float
    hub: np.ndarray
    x: np.ndarray
    v: np.ndarray
    p: np.ndarray
    pdot: np.ndarray
    node_start: np.ndarray
    node_count: np.ndarray
    p1_initial: np.ndarray
    Ua: np.ndarray
    Uh: np.ndarray

    def copy(self) -> SystemState:
        return SystemState(
            self.t_s, self.hub.copy(), self.x.copy(), self.v.copy(), self.p.copy(),
            self.pdot.copy(), self.node_start.copy(), self.node_count.copy(),
            self.p1_initial.copy(), self.Ua.copy(), self.Uh.copy(),
        )

    @property
    def tether_count(self) -> int:
        return self.node_start.shape[0]

    def nodes_of(self, j: int) -> slice:
        """Slice of tether j's nodes (moving node first, remote unit last)."""
        return slice(int(self.node_start[j]), int(self.node_start[j] + self.node_count[j]))


def anchor_frames(params: ModelParameters) -> np.ndarray:
    """Rows X', Y', Z' of each anchor frame in body axes, shape (m, 3, 3) (docs/model.md §2)."""
    frames = []
    for r in params.anchor_positions_body_m:
        xh = r / np.linalg.norm(r)
        zh = np.array([0.0, 0.0, 1.0])
        yh = np.cross(zh, xh)
        frames.append(np.stack([xh, yh, zh]))
    return np.array(frames)


def initial_mesh(params: ModelParameters, j: int) -> np.ndarray:
    """Material coordinates of tether j's nodes at t = 0: p₁ = 0 … p_tip = L0.

    Constant-length elements of L_s,j are laid from the tip until the first
    (variable-length) element is shorter than L_max,j.
    """
    L0 = params.initial_length_m
    Ls = params.standard_lengths_m[j]
    Lmax = params.division_lengths_m[j]
    inner = [L0]
    while inner[0] >= Lmax:
        inner.insert(0, inner[0] - Ls)
    return np.array([0.0] + inner)


def _spin_stiffness(params: ModelParameters, p: np.ndarray,
                    w2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """K − ω² M of a straight radial tether over its free nodes (the anchor is fixed) and
    the load ω² M r⁰ on the unstretched radii r⁰ (N). Returns (diagonal, coupling of node
    k with k + 1, load, element stiffness EA/L_e)."""
    Lp = np.diff(p)
    me = params.rho_a_kg_m * Lp
    r_unstretched = params.anchor_radius_m + (p - p[0])
    stiffness = params.ea_n / Lp
    diag = stiffness - w2 * me / 3.0
    diag[:-1] += stiffness[1:] - w2 * me[1:] / 3.0
    diag[-1] -= w2 * params.remote_unit_mass_kg
    coupling = -stiffness[1:] - w2 * me[1:] / 6.0
    load = w2 * (me / 6.0 * r_unstretched[:-1] + me / 3.0 * r_unstretched[1:])
    load[:-1] += w2 * (me[1:] / 3.0 * r_unstretched[1:-1] + me[1:] / 6.0 * r_unstretched[2:])
    load[-1] += w2 * params.remote_unit_mass_kg * r_unstretched[-1]
    return diag, coupling, load, stiffness


def _ldl_pivots(diag: np.ndarray, coupling: np.ndarray) -> np.ndarray:
    """Pivots d of the LDLᵀ factorisation of a symmetric tridiagonal matrix; it is
    positive definite if and only if every pivot is > 0."""
    d = diag.copy()
    for k in range(1, d.size):
        d[k] -= coupling[k - 1] ** 2 / d[k - 1]
    return d


def _solve_tridiagonal(diag: np.ndarray, coupling: np.ndarray, d: np.ndarray,
                       rhs: np.ndarray) -> np.ndarray:
    """Solve with the LDLᵀ pivots d of `_ldl_pivots`."""
    y = rhs.copy()
    for k in range(1, y.size):
        y[k] -= coupling[k - 1] / d[k - 1] * y[k - 1]
    x = y / d
    for k in range(x.size - 2, -1, -1):
        x[k] -= coupling[k] / d[k] * x[k + 1]
    return x


def _stable(params: ModelParameters, p: np.ndarray, omega_rad_s: float) -> bool:
    diag, coupling = _spin_stiffness(params, p, omega_rad_s**2)[:2]
    return bool(np.all(_ldl_pivots(diag, coupling) > 0.0))


def critical_spin_rate_rad_s(params: ModelParameters, p: np.ndarray) -> float:
    """The spin rate (rad/s) above which a tether meshed at p (m) has no stable
    centrifugal equilibrium: the lowest ω at which K − ω² M is singular (bisection to
    1e-12 relative)."""
    lo, hi = 0.0, 1.0
    while _stable(params, p, hi):
        lo, hi = hi, 2.0 * hi
    while hi - lo > 1e-12 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _stable(params, p, mid) else (lo, mid)
    return lo


def radial_equilibrium(params: ModelParameters, p: np.ndarray, omega_spin_rad_s: float,
                       tether: int = 0) -> np.ndarray:
    """Stretched distances (m) from the anchor of a tether's free nodes in the centrifugal
    equilibrium of a steady spin about Z_b, for the kernels' own discretisation (linear
    elements, consistent mass, remote unit lumped at the tip), so that a steady spin
    starts at rest in the rotating frame.

    Straight and radial, node k is in equilibrium when T_{k−1} − T_k = ω² (M r)_k: the
    tension drops across a node by its centrifugal load. With every element taut,
    T_e = EA (ℓ_e/L_e − 1) is linear in the radii, so the equilibrium solves the symmetric
    tridiagonal system (K − ω² M) u = ω² M r⁰ for the elongations u = r − r⁰ of the
    unstretched radii r⁰ (unknowns u, not r, keep the strains exact to rounding). Its
    off-diagonal is negative; when it is positive definite it is an M-matrix, so u > 0,
    every tension is positive and grows towards the hub and the radii increase: the
    unique, stable, monotonic equilibrium, for any element count and length. When it is
    not, the spin is too fast for the tether's stiffness (the strain runs away) and there
    is no stable equilibrium.

    Parameters
    ----------
    params : the model parameters (ρA, EA, m_RU, anchor radius).
    p : (n + 1,) material coordinates of the tether's nodes, anchor first (m).
    omega_spin_rad_s : spin rate about Z_b (rad/s).
    tether : index of the tether (0-based), for the error message.

    Returns
    -------
    (n,) distances of the free nodes from the anchor, r_k − r_anchor (m).

    Raises
    ------
    ParameterError : no stable equilibrium; the message names the parameters.
    """
    w2 = omega_spin_rad_s**2
    unstretched = p[1:] - p[0]
    if w2 == 0.0:
        return unstretched
    diag, coupling, load, stiffness = _spin_stiffness(params, p, w2)
    pivots = _ldl_pivots(diag, coupling)
    tension = None
    if np.all(pivots > 0.0):
        elongation = _solve_tridiagonal(diag, coupling, pivots, load)
        tension = stiffness * np.diff(elongation, prepend=0.0)
    # positive definite implies taut, hence monotonic; checked all the same
    if tension is None or not np.all(np.isfinite(tension) & (tension > 0.0)):
        limit = math.degrees(critical_spin_rate_rad_s(params, p))
        raise ParameterError(
            f"parameter 'initial_omega_deg_s': a spin of {math.degrees(omega_spin_rad_s):.6g}"
            f" deg/s about Z_b has no stable centrifugal equilibrium of tether {tether + 1}"
            f" (initial_length_m = {p[-1] - p[0]:g}, remote_unit_mass_kg ="
            f" {params.remote_unit_mass_kg:g}, EA = {params.ea_n:.6g} N from"
            f" youngs_modulus_pa and tether_diameter_m): the strain runs away above"
            f" {limit:.6g} deg/s")
    return unstretched + elongation


def initial_state(params: ModelParameters) -> SystemState:
    """The state at t = 0 (docs/model.md §12): hub on its circular orbit, tethers straight along
    their anchors' radial directions, co-rotating, pre-strained to the centrifugal
    equilibrium, and (when deploying) in steady reel-out at the deployment speed."""
    m = params.tether_count
    s = params.stages
    R0 = params.initial_distance_m
    mu = params.sun_mu_m3_s2 if params.sun_gravity else 0.0
    # free space (no Sun): the hub starts at rest, so momenta are not swamped by 30 km/s
    v_orbit = np.sqrt(params.sun_mu_m3_s2 / R0) if params.sun_gravity else 0.0
    euler0 = np.asarray(params.initial_euler_rad, dtype=float)
    omega0 = params.initial_omega_rad_s
    hub = np.concatenate([[R0, 0.0, 0.0], [0.0, v_orbit, 0.0], euler0, omega0])
    R = rotation_b2g(euler0)
    anchors = params.anchor_positions_body_m
    xs, vs, ps, starts, counts = [], [], [], [], []
    start = 0
    for j in range(m):
        p = initial_mesh(params, j)
        s_free = radial_equilibrium(params, p, omega0[2], tether=j)
        r = anchors[j]
        u = r / np.linalg.norm(r)
        body = np.vstack([r, r + s_free[:, None] * u])
        x = body @ R.T
        vel_body = np.cross(omega0, body)
        vel_body[1:] += params.deploy_speed_m_s * u
        xs.append(x)
        vs.append(vel_body @ R.T)
        ps.append(p)
        starts.append(start)
        counts.append(p.size)
        start += p.size
    x = np.vstack(xs)
    v = np.vstack(vs)
    Nn = x.shape[0]
    # predictor: rigid-rotation centripetal accelerations, hub on its orbit
    Ua = np.zeros((s, Nn, 3))
    acc_body = np.cross(omega0, np.cross(omega0, x @ R))
    Ua[:] = acc_body @ R.T
    Uh = np.zeros((s, 9))
    if mu > 0:
        Uh[:, 0:3] = -mu * hub[0:3] / np.linalg.norm(hub[0:3]) ** 3
    Uh[:, 3:6] = omega0  # Θ̇ = J(0) ω = ω at Θ = 0; refined by Newton otherwise
    return SystemState(
        t_s=0.0, hub=hub, x=x, v=v, p=np.concatenate(ps),
        pdot=np.full(m, -params.deploy_speed_m_s), node_start=np.array(starts, dtype=np.int64),
        node_count=np.array(counts, dtype=np.int64),
        p1_initial=np.concatenate(ps)[np.array(starts)], Ua=Ua, Uh=Uh,
    )


def divide_first_element(state: SystemState, j: int, standard_length_m: float) -> SystemState:
    """Insert a node at p_new = p₂ − L_s in tether j's variable-length element (docs/model.md §6).

    The new node is a material node, so it receives the material position and
    velocity of the point p_new: position N₁X₁ + N₂X₂ and velocity N₁Ẋ₁ + N₂Ẋ₂ −
    N₁ṗ₁ (X₂ − X₁)/L₁ (**Decision**: the ALE term is included; interpolating the mesh
    velocities alone would give the new node the anchor's velocity share and break the
    continuity of kinetic energy). Returns a new state.
    """
    n1 = int(state.node_start[j])
    p1, p2 = state.p[n1], state.p[n1 + 1]
    L1 = p2 - p1
    p_new = p2 - standard_length_m
    xi = (2.0 * p_new - p1 - p2) / L1
    N1, N2 = 0.5 * (1.0 - xi), 0.5 * (1.0 + xi)
    x1, x2 = state.x[n1], state.x[n1 + 1]
    v1, v2 = state.v[n1], state.v[n1 + 1]
    x_new = N1 * x1 + N2 * x2
    v_new = N1 * v1 + N2 * v2 - N1 * state.pdot[j] * (x2 - x1) / L1
    at = n1 + 1
    new = state.copy()
    new.x = np.insert(state.x, at, x_new, axis=0)
    new.v = np.insert(state.v, at, v_new, axis=0)
    new.p = np.insert(state.p, at, p_new)
    # predictor of the new node's stage accelerations: interpolate between the anchor's
    # (rigid-rotation centripetal) and node 2's
    R = rotation_b2g(state.hub[6:9])
    omega = state.hub[9:12]
    a_anchor = np.cross(omega, np.cross(omega, R.T @ x1)) @ R.T
    new.Ua = np.insert(state.Ua, at, N1 * a_anchor + N2 * state.Ua[:, at, :], axis=1)
    new.node_count[j] += 1
    new.node_start[j + 1:] += 1
    return new
