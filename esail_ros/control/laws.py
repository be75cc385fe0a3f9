"""Control laws as pure functions, shared by the batch run and the controller node.

- The paper's PD attitude law (Eq. 35) on the Z-Y-X Euler angles, continuous (evaluated
  inside the integrator at every stage time, gains 1e6) or sampled (zero-order hold over
  a control period, gains chosen for that period: ModelParameters.sampled_gains).
- Tangential thrust per tether, switched off for a jammed tether.
- The jam schedule of a case.
"""

from __future__ import annotations

import numpy as np

from ..model.frames import euler_from_quaternion_xyzw, rotation_b2g
from ..model.parameters import ModelParameters
from .pd import PDLaw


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
    """Tangential thrust per tether (N): the case's thrust, zero for a jammed tether."""
    jammed = np.asarray(jammed, dtype=bool)
    return np.where(jammed, 0.0, params.thrust_n)


def sampled_commands(law: PDLaw, params: ModelParameters, t_s: float,
                     quaternion_xyzw: np.ndarray, omega_body_radps: np.ndarray,
                     hub_position_m: np.ndarray,
                     jammed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(torque body N m, thrust per tether N) that answer one sampled hub state.

    What the controller node computes for each odometry message; the lockstep
    simulator evaluates the same function on the message it sends to predict the
    answer (bit for bit, as long as the controller runs this law on the same case).
    """
    euler = euler_from_quaternion_xyzw(np.asarray(quaternion_xyzw, dtype=float))
    torque = law.torque_body_nm(t_s, euler, omega_body_radps, hub_position_m)
    return torque, thrust_command_n(params, jammed)


def jam_schedule(params: ModelParameters) -> list[tuple[int, float]]:
    """[(tether index 0-based, time s)] of the case's scheduled jams."""
    if params.jam_tether <= 0:
        return []
    return [(params.jam_tether - 1, params.jam_time_s)]
