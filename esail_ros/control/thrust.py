"""The feedback thrust law of the remote units (docs/model.md §17), compiled: the one
body of the law, evaluated once per control period by the compiled batch loop
(`gauss.advance_periods`) and by `Simulation.advance`, and, through `FeedbackThrust`, by
the controller node on what it reads from the topics.

Per tether j, from the in-plane libration α_j and its rate α̇_j (/esail/tethers/libration),
the deployed length L_j and the reel-out rate v_j (/esail/tethers/reels) and the hub's spin
rate ω (/esail/hub/odom, body z):

    F_ff = 2 ω v (m_RU + ρA L / 2)                 Coriolis feed-forward (tip's share)
    J    = (m_RU + ρA L / 3) L                     chord inertia about the anchor / L
    F    = clip(F_ff − J (ω_n² α + 2 ζ ω_n α̇), 0, F_max)

zero for a jammed tether. The thrust pushes along +Y' only (a remote unit's thruster
cannot brake), hence the lower bound 0.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..model.dense import sub3
from ..model.frames import rotation_b2g
from ..model.outputs import chord_libration


class FeedbackThrust(NamedTuple):
    """The feedback thrust law and the controller's model of a tether (a kernel record).

    feedback: False for the constant law (the record is then not evaluated);
    remote_unit_mass_kg m_RU and rho_a_kg_m ρA (kg/m) as in the model; the closed-loop
    libration is placed at natural_frequency_rad_s ω_n (rad/s) with damping_ratio ζ; the
    thrust is limited to [0, max_thrust_n] (N).
    """

    feedback: bool
    remote_unit_mass_kg: float
    rho_a_kg_m: float
    natural_frequency_rad_s: float
    damping_ratio: float
    max_thrust_n: float

    def thrust_n(self, libration_in_plane_rad: np.ndarray,
                 libration_in_plane_rate_radps: np.ndarray, deployed_length_m: np.ndarray,
                 reel_rate_mps: np.ndarray, spin_rate_radps: float,
                 jammed: np.ndarray) -> np.ndarray:
        """Thrust per tether (N, shape (m,)) for the tether readings of one control tick
        (each (m,): rad, rad/s, m, m/s) and the hub's spin rate about Z_b (rad/s)."""
        return feedback_thrust(self, np.asarray(libration_in_plane_rad, dtype=float),
                               np.asarray(libration_in_plane_rate_radps, dtype=float),
                               np.asarray(deployed_length_m, dtype=float),
                               np.asarray(reel_rate_mps, dtype=float), float(spin_rate_radps),
                               np.asarray(jammed, dtype=np.bool_))


@njit(cache=True)
def coriolis_feedforward_n(remote_unit_mass_kg, rho_a_kg_m, spin_rate_radps, reel_rate_mps,
                           deployed_length_m):
    """Tangential thrust (N) that holds a straight tether radial while it deploys:
    2 ω v (m_RU + ρA L/2): the remote unit's Coriolis force and half the tether's
    (moment balance about the anchor, docs/model.md §17)."""
    return (2.0 * spin_rate_radps * reel_rate_mps
            * (remote_unit_mass_kg + 0.5 * rho_a_kg_m * deployed_length_m))


@njit(cache=True)
def tip_thrust_n(law, alpha, alpha_rate, length_m, reel_rate_mps, spin_rate_radps):
    """The law for one tether (N): feed-forward plus PD on the libration, in
    [0, max_thrust_n] (a NaN input gives 0)."""
    m = law.remote_unit_mass_kg
    rho = law.rho_a_kg_m
    wn = law.natural_frequency_rad_s
    J = (m + rho * length_m / 3.0) * length_m
    F = (coriolis_feedforward_n(m, rho, spin_rate_radps, reel_rate_mps, length_m)
         - J * (wn * wn * alpha + 2.0 * law.damping_ratio * wn * alpha_rate))
    if not F > 0.0:  # also −0.0 and NaN: a clean +0.0
        return 0.0
    return min(F, law.max_thrust_n)


@njit(cache=True)
def feedback_thrust(law, alpha, alpha_rate, length_m, reel_rate_mps, spin_rate_radps,
                    jammed):
    """Thrust per tether (N, (m,)) from per-tether readings (m,) and the spin rate."""
    m = alpha.shape[0]
    out = np.zeros(m)
    for j in range(m):
        if not jammed[j]:
            out[j] = tip_thrust_n(law, alpha[j], alpha_rate[j], length_m[j],
                                  reel_rate_mps[j], spin_rate_radps)
    return out


@njit(cache=True)
def feedback_thrust_from_state(law, model, hub, x, v, p, pdot, node_start, node_count,
                               jammed):
    """The law on the state itself (the batch run): the readings computed as the
    published ones (`outputs.chord_libration`, the deployed length p_tip − p₁, the reel
    rate −ṗ₁, the spin ω_z), so the batch thrust equals the controller's bit for bit on
    the same state."""
    m = node_start.shape[0]
    out = np.zeros(m)
    R = rotation_b2g(hub[6:9])
    om = hub[9:12]
    for j in range(m):
        if jammed[j]:
            continue
        n1 = node_start[j]
        nt = n1 + node_count[j] - 1
        alpha, _beta, alpha_rate, _beta_rate = chord_libration(
            R, om, model.anchor_frames[j], sub3(x[nt], x[n1]), sub3(v[nt], v[n1]))
        out[j] = tip_thrust_n(law, alpha, alpha_rate, p[nt] - p[n1], -pdot[j], hub[11])
    return out
