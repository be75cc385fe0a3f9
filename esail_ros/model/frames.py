"""Attitude kinematics: Z-Y-X Euler angles Θ = (φ, θ, ψ), the body-to-global matrix
T_b2g(Θ) (docs/model.md §2), the kinematic matrix J(Θ) with Θ̇ = J(Θ) ω, and quaternions.

Every function is written for scalars and small arrays and compiled with numba, so the
same code serves the integrator kernels and plain-numpy callers. They also accept complex
arguments (complex-step differentiation of the control law uses that).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def rotation_b2g(euler):
    """T_b2g(Θ), shape (3, 3): maps body-frame vectors to the global frame (docs/model.md §2)."""
    R = np.empty((3, 3), dtype=euler.dtype)
    rotation_b2g_into(R, euler)
    return R


@njit(cache=True)
def rotation_b2g_into(R, euler):
    """R = T_b2g(Θ), in place (the kernels' form: no allocation)."""
    rows = rotation_b2g_rows(euler)
    for i in range(3):
        for j in range(3):
            R[i, j] = rows[i][j]


@njit(cache=True, inline="always")
def rotation_b2g_rows(euler):
    """T_b2g(Θ) as three row tuples (no allocation; `dense.mv3_rows` applies it)."""
    phi, theta, psi = euler[0], euler[1], euler[2]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return ((cp * ct, cp * st * sf - cf * sp, cf * cp * st + sf * sp),
            (ct * sp, cf * cp + st * sf * sp, -cp * sf + cf * st * sp),
            (-st, ct * sf, ct * cf))


@njit(cache=True)
def rotation_b2g_derivatives_into(d, euler):
    """d = ∂T_b2g/∂Θ, in place (no allocation)."""
    phi, theta, psi = euler[0], euler[1], euler[2]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    d[:] = 0.0
    # d/dphi
    d[0, 0, 1] = cp * st * cf + sf * sp
    d[0, 0, 2] = -sf * cp * st + cf * sp
    d[0, 1, 1] = -sf * cp + st * cf * sp
    d[0, 1, 2] = -cp * cf - sf * st * sp
    d[0, 2, 1] = ct * cf
    d[0, 2, 2] = -ct * sf
    # d/dtheta
    d[1, 0, 0] = -cp * st
    d[1, 0, 1] = cp * ct * sf
    d[1, 0, 2] = cf * cp * ct
    d[1, 1, 0] = -st * sp
    d[1, 1, 1] = ct * sf * sp
    d[1, 1, 2] = cf * ct * sp
    d[1, 2, 0] = -ct
    d[1, 2, 1] = -st * sf
    d[1, 2, 2] = -st * cf
    # d/dpsi
    d[2, 0, 0] = -ct * sp
    d[2, 0, 1] = -sp * st * sf - cf * cp
    d[2, 0, 2] = -cf * sp * st + sf * cp
    d[2, 1, 0] = ct * cp
    d[2, 1, 1] = -cf * sp + st * sf * cp
    d[2, 1, 2] = sp * sf + cf * st * cp


# error_model="numpy": no zero test before each division (see model.kernels.assemble)
@njit(cache=True, error_model="numpy")
def kinematic_matrix_into(J, euler):
    """J = J(Θ), in place (no allocation)."""
    r0, r1, r2 = kinematic_matrix_rows(euler)
    J[0, 0], J[0, 1], J[0, 2] = r0
    J[1, 0], J[1, 1], J[1, 2] = r1
    J[2, 0], J[2, 1], J[2, 2] = r2


@njit(cache=True, inline="always")
def kinematic_matrix_rows(euler):
    """J(Θ) as three row tuples (no allocation; `dense.mv3_rows` applies it); the
    constant entries are the floats 1.0 and 0.0."""
    phi, theta = euler[0], euler[1]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    return ((1.0, sf * st / ct, cf * st / ct), (0.0, cf, -sf), (0.0, sf / ct, cf / ct))


@njit(cache=True)
def kinematic_matrix_inverse_rate_into(D, euler, euler_rate):
    """D = J̇₁ = dJ₁/dt for the Euler rates Θ̇, shape (3, 3), in place (no allocation);
    J₁(Θ) = J(Θ)⁻¹ is the matrix with ω = J₁(Θ) Θ̇."""
    phi, theta = euler[0], euler[1]
    dphi, dtheta = euler_rate[0], euler_rate[1]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    D[:] = 0.0
    D[0, 2] = -ct * dtheta
    D[1, 1] = -sf * dphi
    D[1, 2] = -st * sf * dtheta + ct * cf * dphi
    D[2, 1] = -cf * dphi
    D[2, 2] = -st * cf * dtheta - ct * sf * dphi


@njit(cache=True)
def euler_from_rotation_into(out, R):
    """out[0:3] = the Z-Y-X Euler angles (φ, θ, ψ) of a rotation matrix R, ψ in (−π, π]
    (no allocation)."""
    s = -R[2, 0]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    out[1] = np.arcsin(s)
    out[0] = np.arctan2(R[2, 1], R[2, 2])
    out[2] = np.arctan2(R[1, 0], R[0, 0])


@njit(cache=True)
def axis_angle_rotation_into(R, axis_unit, angle_rad):
    """R = the right-handed rotation by angle_rad about a unit axis (Rodrigues; the axis
    an array or a tuple), in place."""
    kx, ky, kz = axis_unit[0], axis_unit[1], axis_unit[2]
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    v = 1.0 - c
    R[0, 0] = c + kx * kx * v
    R[0, 1] = kx * ky * v - kz * s
    R[0, 2] = kx * kz * v + ky * s
    R[1, 0] = ky * kx * v + kz * s
    R[1, 1] = c + ky * ky * v
    R[1, 2] = ky * kz * v - kx * s
    R[2, 0] = kz * kx * v - ky * s
    R[2, 1] = kz * ky * v + kx * s
    R[2, 2] = c + kz * kz * v


def wrap_to_pi(angle_rad):
    """Wrap angles to (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(angle_rad), 2.0 * np.pi)


def quaternion_xyzw_from_euler(euler_rad: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of T_b2g(Θ) for Z-Y-X Euler angles (rad).

    In plain Python floats (``math``): the odometry of every control tick, where numpy's
    scalar functions cost ~20 us; NaN for angles that are not finite."""
    phi, theta, psi = (0.5 * float(a) for a in euler_rad)
    if not (math.isfinite(phi) and math.isfinite(theta) and math.isfinite(psi)):
        return np.full(4, np.nan)
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    w = cf * ct * cp + sf * st * sp
    x = sf * ct * cp - cf * st * sp
    y = cf * st * cp + sf * ct * sp
    z = cf * ct * sp - sf * st * cp
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return np.array([x / n, y / n, z / n, w / n])


def euler_from_quaternion_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles (φ, θ, ψ) in rad of a quaternion (x, y, z, w); ψ in (−π, π].

    In plain Python floats (``math``), as `quaternion_xyzw_from_euler`: the controller's
    input at every tick; NaN for a zero or non-finite quaternion."""
    x, y, z, w = (float(a) for a in q_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (n > 0.0 and math.isfinite(n)):
        return np.full(3, np.nan)
    x, y, z, w = x / n, y / n, z / n, w / n
    R20 = 2.0 * (x * z - w * y)
    R21 = 2.0 * (y * z + w * x)
    R22 = 1.0 - 2.0 * (x * x + y * y)
    R10 = 2.0 * (x * y + w * z)
    R00 = 1.0 - 2.0 * (y * y + z * z)
    s = -R20  # clipped to [-1, 1] (round-off), NaN kept
    s = 1.0 if s > 1.0 else -1.0 if s < -1.0 else s
    return np.array([math.atan2(R21, R22), math.asin(s), math.atan2(R10, R00)])
