"""The Sun's gravity (docs/model.md §5): the field, its tidal tensor and the
gravity-gradient torque on the hub. Compiled; used by the kernels and the PD law."""

from __future__ import annotations

import numpy as np
from numba import njit

from .dense import cross3, mtv3, mv3, scale3
from .frames import rotation_b2g


@njit(cache=True)
def sun_gravity(X, mu):
    """g(X) = −μ X / |X|³ (m/s²), heliocentric position X (m), as a tuple."""
    r2 = X[0] * X[0] + X[1] * X[1] + X[2] * X[2]
    if mu == 0.0 or r2 == 0.0:
        return (0.0, 0.0, 0.0)
    k = -mu / (r2 * np.sqrt(r2))
    return (k * X[0], k * X[1], k * X[2])


@njit(cache=True)
def tidal_tensor_into(G, X, mu):
    """G = ∂g/∂X = −(μ/|X|³)(I − 3 X̂X̂ᵀ) (1/s²), in place: the Sun's gravity relative to
    the hub is G x."""
    G[:] = 0.0
    r2 = X[0] * X[0] + X[1] * X[1] + X[2] * X[2]
    if mu == 0.0 or r2 == 0.0:
        return
    r = np.sqrt(r2)
    k = -mu / (r2 * r)
    for a in range(3):
        for c in range(3):
            G[a, c] = -3.0 * k * X[a] * X[c] / r2
        G[a, a] += k


@njit(cache=True)
def gravity_gradient_torque_body(euler, Xs, H, mu):
    """Gravity-gradient torque on the hub, body frame (N m): 3μ/R³ ĉ × (H ĉ), a tuple."""
    if mu == 0.0:
        return (0.0, 0.0, 0.0)
    R = rotation_b2g(euler)
    r2 = Xs[0] * Xs[0] + Xs[1] * Xs[1] + Xs[2] * Xs[2]
    r = np.sqrt(r2)
    c = mtv3(R, (Xs[0] / r, Xs[1] / r, Xs[2] / r))
    return scale3(3.0 * mu / (r2 * r), cross3(c, mv3(H, c)))
