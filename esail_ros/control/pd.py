"""The PD attitude law of Eq. 35 (docs/model.md §8), compiled: the one body of the law,
called by the integrator kernels at every stage (continuous control), by the compiled
batch loop once per control period (sampled control) and, through `PDLaw`, by the
controller node.

Θ and ω may be complex in `pd_net_torque` (the complex-step Jacobian uses that).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..model.dense import array3, mm3_into, mv3, sub3
from ..model.frames import (
    axis_angle_rotation_into,
    euler_from_rotation_into,
    kinematic_matrix_into,
    kinematic_matrix_inverse_rate_into,
)
from ..model.gravity import gravity_gradient_torque_body


class PDLaw(NamedTuple):
    """The PD attitude law: diagonal gains and the controller's model of the hub (a
    kernel record, so the compiled code takes it as it is).

    kp (N m/rad) and kd (N m s/rad) are (3,); inertia_kg_m2 is the nominal hub inertia
    H_s the law uses; the desired attitude turns at desired_omega_rad_s (body, rad/s)
    from initial_rotation R_d(0); sun_mu_m3_s2 (0 without the Sun) sets the
    gravity-gradient torque the sampled law cancels.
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
        return pd_control_torque(self, float(t_s), np.asarray(euler_rad, dtype=float),
                                 np.asarray(omega_body_rad_s, dtype=float),
                                 np.asarray(hub_position_m, dtype=float))


@njit(cache=True)
def desired_attitude(t, Rd0, omega_d):
    """Θ_d(t), Θ̇_d(t), Θ̈_d(t) (arrays) for a constant desired body rate ω_d from
    R_d(0) = Rd0."""
    out = np.empty(9)
    desired_attitude_into(out, t, Rd0, omega_d, np.empty((4, 3, 3)))
    return out[0:3], out[3:6], out[6:9]


@njit(cache=True, inline="always")
def desired_attitude_into(out, t, Rd0, omega_d, m):
    """out[0:9] = Θ_d(t), Θ̇_d(t), Θ̈_d(t) (`desired_attitude` returns them), with m a (4, 3, 3)
    scratch: no allocation (the kernels call it at every stage of a step with continuous
    control). The same operations, in the same order, as the matrix expressions

        R_d = R_d(0) R(ω_d/|ω_d|, |ω_d| t),  Θ_d = Θ(R_d),  Θ̇_d = J(Θ_d) ω_d,
        Θ̈_d = −J J̇₁ J ω_d   (J̇₁ for the rates Θ̇_d)

    each product summed from 0.0 over the inner index in order (dense.mm3_into)."""
    wn = np.sqrt(omega_d[0] ** 2 + omega_d[1] ** 2 + omega_d[2] ** 2)
    Rd = Rd0
    if wn > 0.0:
        axis = (omega_d[0] / wn, omega_d[1] / wn, omega_d[2] / wn)
        Ra, Rd = m[0], m[1]
        axis_angle_rotation_into(Ra, axis, wn * t)
        mm3_into(Rd, Rd0, Ra)
    th_d = out[0:3]
    euler_from_rotation_into(th_d, Rd)
    J, J1dot, P = m[0], m[2], m[3]
    kinematic_matrix_into(J, th_d)
    thd = mv3(J, omega_d)
    for k in range(3):
        out[3 + k] = thd[k]
    kinematic_matrix_inverse_rate_into(J1dot, th_d, out[3:6])
    mm3_into(P, J, J1dot)
    mm3_into(m[1], P, J)  # −Jdot
    Q = m[1]
    for r in range(3):
        out[6 + r] = (-Q[r, 0]) * omega_d[0] + (-Q[r, 1]) * omega_d[1] + (-Q[r, 2]) * omega_d[2]


# error_model="numpy": no zero test before each division (see model.kernels.assemble)
@njit(cache=True, error_model="numpy")
def pd_net_torque(euler, omega, th_d, thd_d, thdd_d, kp, kd, H):
    """τ_c + M_g of the PD law (Eq. 35), body frame, as a tuple:

        Jᵀ(−K_D (Θ̇ − Θ̇_d) − K_P (Θ − Θ_d)) + H (J₁ Θ̈_d + J̇₁ Θ̇_d) + ω × (H J₁ Θ̇_d)

    with Θ̇ = J(Θ) ω and J₁ = J⁻¹ (frames.py), written out in scalars (no allocation:
    it runs at every stage of every Newton iteration). euler, omega may be complex
    (complex-step Jacobian); the angle errors are wrapped to (−π, π] on their real part,
    so ψ may grow without bound.
    """
    cf, sf = np.cos(euler[0]), np.sin(euler[0])
    ct, st = np.cos(euler[1]), np.sin(euler[1])
    w0, w1, w2 = omega[0], omega[1], omega[2]
    # Θ̇ = J(Θ) ω
    thd0 = w0 + sf * st / ct * w1 + cf * st / ct * w2
    thd1 = cf * w1 - sf * w2
    thd2 = sf / ct * w1 + cf / ct * w2
    # wrapped angle errors and the PD terms v = −K_D ė − K_P e
    e0 = euler[0] - th_d[0]
    e1 = euler[1] - th_d[1]
    e2 = euler[2] - th_d[2]
    e0 = e0 - 2.0 * np.pi * np.floor((e0.real + np.pi) / (2.0 * np.pi))
    e1 = e1 - 2.0 * np.pi * np.floor((e1.real + np.pi) / (2.0 * np.pi))
    e2 = e2 - 2.0 * np.pi * np.floor((e2.real + np.pi) / (2.0 * np.pi))
    v0 = -kd[0] * (thd0 - thd_d[0]) - kp[0] * e0
    v1 = -kd[1] * (thd1 - thd_d[1]) - kp[1] * e1
    v2 = -kd[2] * (thd2 - thd_d[2]) - kp[2] * e2
    # Jᵀ v
    t0 = v0
    t1 = sf * st / ct * v0 + cf * v1 + sf / ct * v2
    t2 = cf * st / ct * v0 - sf * v1 + cf / ct * v2
    # J̇₁ for the rates Θ̇ (frames.kinematic_matrix_inverse_rate_into)
    D02 = -ct * thd1
    D11 = -sf * thd0
    D12 = -st * sf * thd1 + ct * cf * thd0
    D21 = -cf * thd0
    D22 = -st * cf * thd1 - ct * sf * thd0
    # ω_d = J₁ Θ̇_d and q = J₁ Θ̈_d + J̇₁ Θ̇_d
    wd0 = thd_d[0] - st * thd_d[2]
    wd1 = cf * thd_d[1] + ct * sf * thd_d[2]
    wd2 = -sf * thd_d[1] + ct * cf * thd_d[2]
    q0 = thdd_d[0] - st * thdd_d[2] + D02 * thd_d[2]
    q1 = cf * thdd_d[1] + ct * sf * thdd_d[2] + D11 * thd_d[1] + D12 * thd_d[2]
    q2 = -sf * thdd_d[1] + ct * cf * thdd_d[2] + D21 * thd_d[1] + D22 * thd_d[2]
    h0 = H[0, 0] * wd0 + H[0, 1] * wd1 + H[0, 2] * wd2
    h1 = H[1, 0] * wd0 + H[1, 1] * wd1 + H[1, 2] * wd2
    h2 = H[2, 0] * wd0 + H[2, 1] * wd1 + H[2, 2] * wd2
    return (t0 + H[0, 0] * q0 + H[0, 1] * q1 + H[0, 2] * q2 + (w1 * h2 - w2 * h1),
            t1 + H[1, 0] * q0 + H[1, 1] * q1 + H[1, 2] * q2 + (w2 * h0 - w0 * h2),
            t2 + H[2, 0] * q0 + H[2, 1] * q1 + H[2, 2] * q2 + (w0 * h1 - w1 * h0))


@njit(cache=True, inline="always")
def pd_net_torque_jacobian_sub(dTh, dOm, euler, omega, th_d, thd_d, thdd_d, kp, kd, H):
    """dTh −= ∂(τ_c + M_g)/∂Θ and dOm −= ∂(τ_c + M_g)/∂ω (3×3 views, in place) by
    complex step: exact to rounding. The perturbed arguments are tuples (no allocation:
    it runs at every stage of every Jacobian evaluation)."""
    h = 1e-30
    pert = 1j * h
    ec = (complex(euler[0]), complex(euler[1]), complex(euler[2]))
    oc = (complex(omega[0]), complex(omega[1]), complex(omega[2]))
    thc = (complex(th_d[0]), complex(th_d[1]), complex(th_d[2]))
    for k in range(3):
        e1 = (ec[0] + pert if k == 0 else ec[0], ec[1] + pert if k == 1 else ec[1],
              ec[2] + pert if k == 2 else ec[2])
        f = pd_net_torque(e1, oc, thc, thd_d, thdd_d, kp, kd, H)
        for r in range(3):
            dTh[r, k] -= f[r].imag / h
        o1 = (oc[0] + pert if k == 0 else oc[0], oc[1] + pert if k == 1 else oc[1],
              oc[2] + pert if k == 2 else oc[2])
        f = pd_net_torque(ec, o1, thc, thd_d, thdd_d, kp, kd, H)
        for r in range(3):
            dOm[r, k] -= f[r].imag / h


@njit(cache=True)
def pd_control_torque(gains, t, euler, omega, hub_position):
    """The law's control torque M_s,c (body, N m) for the hub state at time t (s): the
    net torque of Eq. 35 minus the gravity-gradient torque it predicts and cancels."""
    th_d, thd_d, thdd_d = desired_attitude(t, gains.initial_rotation,
                                           gains.desired_omega_rad_s)
    net = pd_net_torque(euler, omega, th_d, thd_d, thdd_d, gains.kp, gains.kd,
                        gains.inertia_kg_m2)
    gravity = gravity_gradient_torque_body(euler, hub_position, gains.inertia_kg_m2,
                                           gains.sun_mu_m3_s2)
    return array3(sub3(net, gravity))
