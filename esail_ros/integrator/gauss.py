"""The stepping kernel: Gauss–Legendre collocation solved by Newton's method with the
exact Jacobian of esail_ros.model.kernels, many steps per call, compiled.

A step is a transaction: the state arrays are written only when Newton has converged
(RMS residual ≤ tolerance after at least one correction). The exact Jacobian is
evaluated at the predicted stage values and its factorization reused over the
iterations and over up to `jac_reuse` steps (simplified Newton, as scipy's Radau
does); it is re-evaluated at the current iterate when an iteration contracts the
residual by less than JACOBIAN_REFRESH_RATIO. The predictor of a step's stage values is
the linear extrapolation of the two previous steps' values.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..model.frames import rotation_b2g
from ..model.kernels import (
    STATUS_DIVIDE,
    STATUS_FAILED,
    STATUS_OK,
    STATUS_WRAP,
    allocate_system,
    assemble,
    factor,
    solve,
)

JACOBIAN_REFRESH_RATIO = 0.1  # refresh the Jacobian when rms_new > ratio * rms_old
DIVERGENCE_RATIO = 1e6  # give up when the residual grows this much over its start

# indices of the per-call statistics vector
STAT_STEPS = 0
STAT_ITER_SUM = 1
STAT_ITER_MAX = 2
STAT_RES_MAX = 3
STAT_JAC_EVALS = 4
STAT_COUNT = 5


@njit(cache=True)
def _rms(res_a, res_h, node_start, node_count):
    s = res_a.shape[0]
    acc = 0.0
    count = 0
    for i in range(s):
        for jt in range(node_start.shape[0]):
            n1 = node_start[jt]
            for n in range(n1 + 1, n1 + node_count[jt]):
                for k in range(3):
                    acc += res_a[i, n, k] * res_a[i, n, k]
                    count += 1
        for k in range(9):
            acc += res_h[i, k] * res_h[i, k]
            count += 1
    return np.sqrt(acc / count)


@njit(cache=True)
def libration_check(hub, x, node_start, node_count, anchor_frames, wrap_rad):
    """True if any tether's in-plane or out-of-plane libration exceeds wrap_rad."""
    R = rotation_b2g(hub[6:9])
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        nt = n1 + node_count[jt] - 1
        d = x[nt] - x[n1]
        db = R.T @ d
        Ra = anchor_frames[jt] @ db
        alpha = np.arctan2(Ra[1], Ra[0])
        rho = Ra[0] * np.cos(alpha) + Ra[1] * np.sin(alpha)
        beta = np.arctan2(Ra[2], rho)
        if abs(alpha) > wrap_rad or abs(beta) > wrap_rad:
            return True
    return False


@njit(cache=True, nogil=True)  # nogil: the lockstep node integrates ahead in a thread
def advance(n_steps, t, dt, A, Ab, b, c, bA,
            hub, x, v, p, pdot, node_start, node_count, anchor, yprime, thrust, p1_init,
            prm, H0, ctrl_mode, torque_held, kp, kd, Hctrl, Rd0, omega_d,
            tol, qmax, jac_reuse, Lmax, anchor_frames, wrap_rad, Ua, Uh, stats):
    """Advance up to n_steps steps of size dt from time t, in place.

    Returns (status, steps_done). Stops early after a step that makes a variable-length
    element reach L_max (STATUS_DIVIDE), after a step that wraps a tether
    (STATUS_WRAP), or before a step that Newton cannot solve (STATUS_FAILED, state
    untouched). stats accumulates STAT_* figures.
    """
    s = A.shape[0]
    Nn = x.shape[0]
    m = node_start.shape[0]
    res_a, res_h, Dg, Up, Bm, Cm, Hh = allocate_system(s, Nn, m)
    Dinv = np.zeros((Nn, 3 * s, 3 * s))
    Y = np.zeros((Nn, 3 * s, 9 * s))
    Sinv = np.zeros((9 * s, 9 * s))
    rblk = np.zeros((Nn, 3 * s))
    ublk = np.zeros((Nn, 3 * s))
    uh = np.zeros(9 * s)
    rh = np.zeros(9 * s)
    steps = 0
    jac_age = jac_reuse  # forces an evaluation at the first step
    Ua_prev = Ua.copy()
    Uh_prev = Uh.copy()
    for _step in range(n_steps):
        Ua_save = Ua.copy()
        Uh_save = Uh.copy()
        if _step > 0:
            # predictor: linear extrapolation of the stage values of the last two steps
            for i in range(s):
                for n in range(Nn):
                    for k in range(3):
                        Ua[i, n, k] = 2.0 * Ua_save[i, n, k] - Ua_prev[i, n, k]
                for k in range(9):
                    Uh[i, k] = 2.0 * Uh_save[i, k] - Uh_prev[i, k]
        fresh = jac_age >= jac_reuse
        assemble(Ua, Uh, t, dt, A, Ab, c, hub, x, v, p, pdot, node_start, node_count,
                 anchor, yprime, thrust, p1_init, prm, H0, ctrl_mode, torque_held, kp, kd,
                 Hctrl, Rd0, omega_d, fresh, res_a, res_h, Dg, Up, Bm, Cm, Hh)
        if fresh:
            factor(Dg, Up, Bm, Cm, Hh, node_start, node_count, Dinv, Y, Sinv)
            stats[STAT_JAC_EVALS] += 1
            jac_age = 0
        jac_age += 1
        rms0 = _rms(res_a, res_h, node_start, node_count)
        rms_prev = rms0
        converged = False
        it = 0
        rms = rms0
        while it < qmax:
            for n in range(Nn):
                for i in range(s):
                    for k in range(3):
                        rblk[n, 3 * i + k] = res_a[i, n, k]
            for i in range(s):
                for k in range(9):
                    rh[9 * i + k] = res_h[i, k]
            solve(rblk, rh, Up, Cm, node_start, node_count, Dinv, Y, Sinv, ublk, uh)
            for jt in range(m):
                n1 = node_start[jt]
                for n in range(n1 + 1, n1 + node_count[jt]):
                    for i in range(s):
                        for k in range(3):
                            Ua[i, n, k] -= ublk[n, 3 * i + k]
            for i in range(s):
                for k in range(9):
                    Uh[i, k] -= uh[9 * i + k]
            it += 1
            refresh = False
            assemble(Ua, Uh, t, dt, A, Ab, c, hub, x, v, p, pdot, node_start, node_count,
                     anchor, yprime, thrust, p1_init, prm, H0, ctrl_mode, torque_held, kp,
                     kd, Hctrl, Rd0, omega_d, False, res_a, res_h, Dg, Up, Bm, Cm, Hh)
            rms = _rms(res_a, res_h, node_start, node_count)
            if rms <= tol:
                converged = True
                break
            if not np.isfinite(rms) or rms > DIVERGENCE_RATIO * max(rms0, tol):
                break
            if rms > JACOBIAN_REFRESH_RATIO * rms_prev:
                refresh = True
            rms_prev = rms
            if refresh:
                assemble(Ua, Uh, t, dt, A, Ab, c, hub, x, v, p, pdot, node_start,
                         node_count, anchor, yprime, thrust, p1_init, prm, H0, ctrl_mode,
                         torque_held, kp, kd, Hctrl, Rd0, omega_d, True, res_a, res_h, Dg,
                         Up, Bm, Cm, Hh)
                factor(Dg, Up, Bm, Cm, Hh, node_start, node_count, Dinv, Y, Sinv)
                stats[STAT_JAC_EVALS] += 1
                jac_age = 1
        if not converged:
            Ua[:] = Ua_save
            Uh[:] = Uh_save
            return STATUS_FAILED, steps
        Ua_prev[:] = Ua_save
        Uh_prev[:] = Uh_save
        if it > 2:
            jac_age = jac_reuse  # slow convergence: a fresh Jacobian for the next step
        # ---- accept: Zⁿ⁺¹ = Zⁿ + Δt Σ b_i K_i
        for jt in range(m):
            n1 = node_start[jt]
            for n in range(n1 + 1, n1 + node_count[jt]):
                for k in range(3):
                    dx = dt * v[n, k]
                    dv = 0.0
                    for i in range(s):
                        dx += dt * dt * bA[i] * Ua[i, n, k]
                        dv += dt * b[i] * Ua[i, n, k]
                    x[n, k] += dx
                    v[n, k] += dv
        for k in range(3):
            dX = dt * hub[3 + k]
            dV = 0.0
            dth = 0.0
            dom = 0.0
            for i in range(s):
                dX += dt * dt * bA[i] * Uh[i, k]
                dV += dt * b[i] * Uh[i, k]
                dth += dt * b[i] * Uh[i, 3 + k]
                dom += dt * b[i] * Uh[i, 6 + k]
            hub[k] += dX
            hub[3 + k] += dV
            hub[6 + k] += dth
            hub[9 + k] += dom
        R = rotation_b2g(hub[6:9])
        for jt in range(m):
            n1 = node_start[jt]
            p[n1] += pdot[jt] * dt
            r = anchor[jt]
            om = hub[9:12]
            wr = np.array([om[1] * r[2] - om[2] * r[1], om[2] * r[0] - om[0] * r[2],
                           om[0] * r[1] - om[1] * r[0]])
            x[n1] = R @ r
            v[n1] = R @ wr
        t += dt
        steps += 1
        stats[STAT_STEPS] += 1
        stats[STAT_ITER_SUM] += it
        if it > stats[STAT_ITER_MAX]:
            stats[STAT_ITER_MAX] = it
        if rms > stats[STAT_RES_MAX]:
            stats[STAT_RES_MAX] = rms
        if libration_check(hub, x, node_start, node_count, anchor_frames, wrap_rad):
            return STATUS_WRAP, steps
        for jt in range(m):
            n1 = node_start[jt]
            if p[n1 + 1] - p[n1] >= Lmax[jt]:
                return STATUS_DIVIDE, steps
    return STATUS_OK, steps
