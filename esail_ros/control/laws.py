"""Control laws as pure functions, shared by the batch run and the controller node.

- The paper's PD attitude law (Eq. 35) on the Z-Y-X Euler angles, continuous (evaluated
  inside the integrator at every stage time, gains 1e6) or sampled (zero-order hold over
  a control period, gains chosen for that period: ModelParameters.sampled_gains).
- Tangential thrust per tether, switched off for a jammed tether: the case's constant
  thrust, or the feedback law of control/thrust.py (`thrust_law: feedback`).
- The jam schedule of a case.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..model.frames import euler_from_quaternion_xyzw, rotation_b2g
from ..model.parameters import ModelParameters
from ..resolved_call import ResolvedCall
from .pd import PDLaw, pd_control_torque
from .thrust import FeedbackThrust

#: `pd_control_torque` (the PD law's compiled body), its law record's type kept per law
_pd_control_torque = ResolvedCall(pd_control_torque, held=(0,))


def _law(params: ModelParameters, kp: np.ndarray, kd: np.ndarray) -> PDLaw:
    return PDLaw(
        kp=np.asarray(kp, dtype=float), kd=np.asarray(kd, dtype=float),
        inertia_kg_m2=params.hub_inertia_kg_m2,
        desired_omega_rad_s=params.desired_omega_rad_s,
        initial_rotation=rotation_b2g(np.asarray(params.initial_euler_rad, dtype=float)),
        sun_mu_m3_s2=params.sun_mu_m3_s2 if params.sun_gravity else 0.0,
    )


def continuous_pd(params: ModelParameters) -> PDLaw:
    """The paper's law: K_P = K_D = 1e6 (diagonal), evaluated at every stage time."""
    return _law(params, np.full(3, params.continuous_kp), np.full(3, params.continuous_kd))


def SampledPD(params: ModelParameters) -> PDLaw:  # noqa: N802 - reads as a class
    """The sampled law: K_P = I ω_n², K_D = 2ζ I ω_n, held over control_period_s."""
    kp, kd = params.sampled_gains
    return _law(params, kp, kd)


def thrust_command_n(params: ModelParameters, jammed: np.ndarray) -> np.ndarray:
    """Tangential thrust per tether (N) of the constant law: the case's thrust, zero for
    a jammed tether."""
    jammed = np.asarray(jammed, dtype=bool)
    return np.where(jammed, 0.0, params.thrust_n)


def feedback_thrust_law(params: ModelParameters) -> FeedbackThrust:
    """The feedback thrust law of the case (its `feedback` flag false for the constant
    law, whose thrust is `thrust_command_n`)."""
    return FeedbackThrust(
        feedback=params.thrust_law == "feedback",
        remote_unit_mass_kg=float(params.remote_unit_mass_kg),
        rho_a_kg_m=float(params.rho_a_kg_m),
        natural_frequency_rad_s=float(params.feedback_natural_frequency_rad_s),
        damping_ratio=float(params.feedback_damping_ratio),
        max_thrust_n=float(params.max_feedback_thrust_n))


class TetherReadings(NamedTuple):
    """What the feedback thrust law reads of the tethers at one tick, each (m,): the
    in-plane libration (rad) and its rate (rad/s) of /esail/tethers/libration, the
    deployed length (m) and reel-out rate (m/s) of /esail/tethers/reels."""

    libration_in_plane_rad: np.ndarray
    libration_in_plane_rate_radps: np.ndarray
    deployed_length_m: np.ndarray
    reel_rate_mps: np.ndarray


def sampled_commands(law: PDLaw, params: ModelParameters, t_s: float,
                     quaternion_xyzw: np.ndarray, omega_body_radps: np.ndarray,
                     hub_position_m: np.ndarray, jammed: np.ndarray,
                     tethers: TetherReadings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(torque body N m, thrust per tether N) that answer one sampled state.

    What the controller node computes for each control tick (the odometry and, for
    ``thrust_law: feedback``, the tethers' readings stamped with it); the lockstep
    simulator evaluates the same function on the messages it sends to predict the
    answer (bit for bit, as long as the controller runs these laws on the same case).

    Raises
    ------
    ValueError
        If the feedback thrust law has no ``tethers`` to read.
    """
    euler = euler_from_quaternion_xyzw(quaternion_xyzw)
    # law.torque_body_nm's compiled body, called without numba's per-call typing of the
    # law's record (the node and the controller evaluate it at every tick)
    torque = _pd_control_torque(law, float(t_s), euler,
                                np.asarray(omega_body_radps, dtype=float),
                                np.asarray(hub_position_m, dtype=float))
    if params.thrust_law != "feedback":
        return torque, thrust_command_n(params, jammed)
    if tethers is None:
        raise ValueError("thrust_law 'feedback' needs the tethers' libration and reels")
    thrust = feedback_thrust_law(params).thrust_n(
        tethers.libration_in_plane_rad, tethers.libration_in_plane_rate_radps,
        tethers.deployed_length_m, tethers.reel_rate_mps, omega_body_radps[2], jammed)
    return torque, thrust


def jam_schedule(params: ModelParameters) -> list[tuple[int, float]]:
    """[(tether index 0-based, time s)] of the case's scheduled jams."""
    if params.jam_tether <= 0:
        return []
    return [(params.jam_tether - 1, params.jam_time_s)]
