"""Control laws as pure functions, shared by the batch run and the controller node.

- The paper's PD attitude law (Eq. 35) on the Z-Y-X Euler angles, continuous (evaluated
  inside the integrator at every stage time, gains 1e6) or sampled (zero-order hold over
  a control period, gains chosen for that period: ModelParameters.sampled_gains).
- Tangential thrust per tether, switched off for a jammed tether.
- The jam schedule of a case.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.frames import euler_from_quaternion_xyzw, rotation_b2g
from ..model.kernels import desired_attitude, gravity_gradient_torque_body, pd_net_torque
from ..model.parameters import ModelParameters


@dataclass(frozen=True)
class PDLaw:
    """PD attitude law of Eq. 35 with diagonal gains (N m/rad, N m s/rad).

    The law uses the nominal hub inertia H_s (the controller's model of the hub) and
    cancels the gravity-gradient torque it predicts from the hub's position.
    """

    kp: np.ndarray
    kd: np.ndarray
    inertia_kg_m2: np.ndarray
    desired_omega_rad_s: np.ndarray
    initial_rotation: np.ndarray
    sun_mu_m3_s2: float

    def torque_body_nm(self, t_s: float, euler_rad: np.ndarray, omega_body_rad_s: np.ndarray,
                       hub_position_m: np.ndarray) -> np.ndarray:
        """Control torque M_s,c (body frame, N m) for the state at time t_s."""
        th_d, thd_d, thdd_d = desired_attitude(float(t_s), self.initial_rotation,
                                               self.desired_omega_rad_s)
        euler = np.asarray(euler_rad, dtype=float)
        net = pd_net_torque(euler.copy(), np.asarray(omega_body_rad_s, dtype=float),
                            th_d, thd_d, thdd_d, self.kp, self.kd, self.inertia_kg_m2)
        gravity = gravity_gradient_torque_body(euler, np.asarray(hub_position_m, dtype=float),
                                               self.inertia_kg_m2, self.sun_mu_m3_s2)
        return net - gravity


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
