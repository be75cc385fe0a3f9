"""Compiled kernels of the tether–hub model: stage residuals of the Gauss–Legendre
collocation equations, their exact Jacobian, and the structured linear solve.

Unknowns of one step (s stages): for every free tether node the stage accelerations
a_{n,i} (3 each, relative to the hub's centre of mass, global axes) and for the hub
K_Vs,i (heliocentric acceleration), K_Θ,i (Euler rates) and K_ω,i (body angular
acceleration). Positions and velocities at the stages follow from them:

    x_i = xⁿ + c_i Δt vⁿ + Δt² Σ_j (A²)_ij a_j,     v_i = vⁿ + Δt Σ_j A_ij a_j

so the position rows of the first-order system are satisfied exactly and only the
dynamic rows are solved. The moving node of each tether (node 1, at the anchor) is not
an unknown: its position, velocity and acceleration follow from the hub (constraint C1
eliminated), and its equation row gives the anchor reaction λ (force of the hub on the
tether), which acts back on the hub together with the momentum flux of the reeled-out
material. The Jacobian is block tridiagonal per tether (block = one node, all stages)
with a border for the hub unknowns, coupled to each tether only through its first free
node and, by the frame acceleration b = K_Vs − g(X_s), weakly to every node; it is
solved by block Thomas elimination per tether and a Schur complement for the hub.

Notation inside kernels follows docs/model.md (X, p, L_p, eps, T); units are SI.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .frames import (
    axis_angle_rotation,
    euler_from_rotation,
    kinematic_matrix,
    kinematic_matrix_inverse,
    kinematic_matrix_inverse_rate,
    rotation_b2g,
    rotation_b2g_derivatives,
)

# Indices into the float parameter vector `prm` handed to the kernels.
P_RHOA = 0  # tether mass per length ρA, kg/m
P_EA = 1  # axial stiffness EA, N
P_MRU = 2  # remote unit mass, kg
P_MU = 3  # Sun's gravitational parameter (0 without the Sun), m³/s²
P_MS0 = 4  # hub mass at t = 0, kg
P_WRAP = 5  # wrap threshold of the libration angles, rad
P_COUNT = 6

CONTROL_HELD = 0  # torque given, held over the step (sampled / external / off)
CONTROL_CONTINUOUS = 1  # paper's PD law evaluated at every stage time

STATUS_OK = 0
STATUS_DIVIDE = 1  # a tether's variable-length element reached L_max
STATUS_WRAP = 2  # a libration angle exceeded the wrap threshold
STATUS_FAILED = 3  # Newton did not converge


# ----------------------------------------------------------------------------
# small vector helpers (scalar code: no temporaries in the hot loops)
# ----------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _matvec(M, v):
    return np.array([
        M[0, 0] * v[0] + M[0, 1] * v[1] + M[0, 2] * v[2],
        M[1, 0] * v[0] + M[1, 1] * v[1] + M[1, 2] * v[2],
        M[2, 0] * v[0] + M[2, 1] * v[1] + M[2, 2] * v[2],
    ])


@njit(cache=True, inline="always")
def _matTvec(M, v):
    return np.array([
        M[0, 0] * v[0] + M[1, 0] * v[1] + M[2, 0] * v[2],
        M[0, 1] * v[0] + M[1, 1] * v[1] + M[2, 1] * v[2],
        M[0, 2] * v[0] + M[1, 2] * v[1] + M[2, 2] * v[2],
    ])


@njit(cache=True, inline="always")
def _cross(a, b):
    return np.array([
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ])


@njit(cache=True)
def _skew(a):
    S = np.zeros((3, 3))
    S[0, 1] = -a[2]
    S[0, 2] = a[1]
    S[1, 0] = a[2]
    S[1, 2] = -a[0]
    S[2, 0] = -a[1]
    S[2, 1] = a[0]
    return S


# ----------------------------------------------------------------------------
# gravity
# ----------------------------------------------------------------------------
@njit(cache=True)
def sun_gravity(X, mu):
    """g(X) = −μ X / |X|³ (m/s²), heliocentric position X (m)."""
    r2 = X[0] * X[0] + X[1] * X[1] + X[2] * X[2]
    if mu == 0.0 or r2 == 0.0:
        return np.zeros(3)
    k = -mu / (r2 * np.sqrt(r2))
    return np.array([k * X[0], k * X[1], k * X[2]])


@njit(cache=True)
def tidal_tensor(X, mu):
    """∂g/∂X = −(μ/|X|³)(I − 3 X̂X̂ᵀ) (1/s²): the Sun's gravity relative to the hub is G x."""
    G = np.zeros((3, 3))
    r2 = X[0] * X[0] + X[1] * X[1] + X[2] * X[2]
    if mu == 0.0 or r2 == 0.0:
        return G
    r = np.sqrt(r2)
    k = -mu / (r2 * r)
    for a in range(3):
        for c in range(3):
            G[a, c] = -3.0 * k * X[a] * X[c] / r2
        G[a, a] += k
    return G


@njit(cache=True)
def gravity_gradient_torque_body(euler, Xs, H, mu):
    """Gravity-gradient torque on the hub, body frame (N m): 3μ/R³ ĉ × (H ĉ)."""
    if mu == 0.0:
        return np.zeros(3)
    R = rotation_b2g(euler)
    r2 = Xs[0] * Xs[0] + Xs[1] * Xs[1] + Xs[2] * Xs[2]
    r = np.sqrt(r2)
    c = _matTvec(R, np.array([Xs[0] / r, Xs[1] / r, Xs[2] / r]))
    return 3.0 * mu / (r2 * r) * _cross(c, _matvec(H, c))


# ----------------------------------------------------------------------------
# PD attitude law (docs/model.md §8), written so that it accepts complex Θ, ω
# ----------------------------------------------------------------------------
@njit(cache=True)
def desired_attitude(t, Rd0, omega_d):
    """Θ_d(t), Θ̇_d(t), Θ̈_d(t) for a constant desired body rate ω_d from R_d(0) = Rd0."""
    wn = np.sqrt(omega_d[0] ** 2 + omega_d[1] ** 2 + omega_d[2] ** 2)
    if wn > 0.0:
        axis = omega_d / wn
        Rd = Rd0 @ axis_angle_rotation(axis, wn * t)
    else:
        Rd = Rd0.copy()
    th_d = euler_from_rotation(Rd)
    J = kinematic_matrix(th_d)
    thd_d = J @ omega_d
    J1dot = kinematic_matrix_inverse_rate(th_d, thd_d)
    Jdot = -(J @ J1dot @ J)
    thdd_d = Jdot @ omega_d
    return th_d, thd_d, thdd_d


@njit(cache=True)
def pd_net_torque(euler, omega, th_d, thd_d, thdd_d, kp, kd, H):
    """τ_c + M_g of the PD law (Eq. 35): the torque the law makes the hub feel, body frame.

    euler, omega may be complex (complex-step Jacobian); errors are wrapped to (−π, π]
    on their real part, so ψ may grow without bound.
    """
    J = kinematic_matrix(euler)
    J1 = kinematic_matrix_inverse(euler)
    thd = _matvec(J, omega)
    J1dot = kinematic_matrix_inverse_rate(euler, thd)
    e = euler - th_d
    for k in range(3):
        turns = np.floor((e[k].real + np.pi) / (2.0 * np.pi))
        e[k] = e[k] - 2.0 * np.pi * turns
    ed = thd - thd_d
    v = -kd * ed - kp * e
    term1 = _matTvec(J, v)
    Hw_d = _matvec(H, _matvec(J1, thd_d))
    term2 = _matvec(H, _matvec(J1, thdd_d) + _matvec(J1dot, thd_d))
    out = term1 + term2
    out[0] += omega[1] * Hw_d[2] - omega[2] * Hw_d[1]
    out[1] += omega[2] * Hw_d[0] - omega[0] * Hw_d[2]
    out[2] += omega[0] * Hw_d[1] - omega[1] * Hw_d[0]
    return out


@njit(cache=True)
def pd_net_torque_jacobian(euler, omega, th_d, thd_d, thdd_d, kp, kd, H):
    """∂(τ_c + M_g)/∂Θ and ∂/∂ω (3×3 each) by complex step: exact to rounding."""
    h = 1e-30
    dTh = np.zeros((3, 3))
    dOm = np.zeros((3, 3))
    ec = euler.astype(np.complex128)
    oc = omega.astype(np.complex128)
    thc = th_d.astype(np.complex128)
    for k in range(3):
        e1 = ec.copy()
        e1[k] += 1j * h
        f = pd_net_torque(e1, oc, thc, thd_d, thdd_d, kp, kd, H)
        for r in range(3):
            dTh[r, k] = f[r].imag / h
        o1 = oc.copy()
        o1[k] += 1j * h
        f = pd_net_torque(ec, o1, thc, thd_d, thdd_d, kp, kd, H)
        for r in range(3):
            dOm[r, k] = f[r].imag / h
    return dTh, dOm


@njit(cache=True)
def _kinematic_rate_jacobian(euler, omega):
    """∂(J(Θ) ω)/∂Θ by complex step (3×3)."""
    h = 1e-30
    D = np.zeros((3, 3))
    oc = omega.astype(np.complex128)
    for k in range(3):
        e1 = euler.astype(np.complex128)
        e1[k] += 1j * h
        f = kinematic_matrix(e1) @ oc
        for r in range(3):
            D[r, k] = f[r].imag / h
    return D


# ----------------------------------------------------------------------------
# residual and Jacobian of the stage equations
# ----------------------------------------------------------------------------
@njit(cache=True)
def allocate_system(s, Nn, m):
    """Arrays that `assemble` fills: res_a, res_h, Dg, Up, Bm, Cm, Hh (see assemble)."""
    return (np.zeros((s, Nn, 3)), np.zeros((s, 9)), np.zeros((Nn, 3 * s, 3 * s)),
            np.zeros((Nn, 3 * s, 3 * s)), np.zeros((Nn, 3 * s, 9 * s)),
            np.zeros((m, 9 * s, 3 * s)), np.zeros((9 * s, 9 * s)))


@njit(cache=True)
def assemble(Ua, Uh, t0, dt, A, Ab, c,
             hub0, x0, v0, p0, pdot,
             node_start, node_count, anchor, yprime, thrust, p1_init,
             prm, H0, ctrl_mode, torque_held, kp, kd, Hctrl, Rd0, omega_d,
             want_jac, res_a, res_h, Dg, Up, Bm, Cm, Hh):
    """Residuals of the s-stage collocation equations at the unknowns (Ua, Uh).

    Parameters
    ----------
    Ua : (s, Nn, 3) stage accelerations of every node (moving-node slots unused), m/s².
    Uh : (s, 9) hub unknowns per stage: K_Vs (m/s²), K_Θ (rad/s), K_ω (rad/s²).
    hub0 : (12,) X_s (m, heliocentric), V_s (m/s), Θ (rad), ω (rad/s, body) at tⁿ.
    x0, v0 : (Nn, 3) node positions/velocities relative to the hub CoM (global axes).
    p0 : (Nn,) material coordinates at tⁿ (m); pdot : (m,) reel rate ṗ₁ per tether (m/s).
    Outputs res_a (s, Nn, 3) in N and res_h (s, 9) (N, rad/s, N m); with want_jac the
    Jacobian blocks Dg, Up (Nn, 3s, 3s), Bm (Nn, 3s, 9s), Cm (m, 9s, 3s), Hh (9s, 9s).
    """
    s = A.shape[0]
    m = node_start.shape[0]
    rhoA = prm[P_RHOA]
    EA = prm[P_EA]
    mRU = prm[P_MRU]
    mu = prm[P_MU]
    ms0 = prm[P_MS0]

    res_a[:] = 0.0
    res_h[:] = 0.0
    if want_jac:
        Dg[:] = 0.0
        Up[:] = 0.0
        Bm[:] = 0.0
        Cm[:] = 0.0
        Hh[:] = 0.0

    Nn = x0.shape[0]
    xs = np.empty((Nn, 3))
    vs = np.empty((Nn, 3))
    acc = np.empty((Nn, 3))  # a + b − G x: the mass-weighted term of every row
    Kd = np.zeros((s, Nn, 3, 3))  # ∂row n/∂x_n, stage i
    Ko = np.zeros((s, Nn, 3, 3))  # ∂row n/∂x_{n+1} = ∂row n+1/∂x_n
    Md = np.zeros((s, Nn))
    Mo = np.zeros((s, Nn))
    Cv2 = np.zeros((s, Nn))  # ∂row n/∂v_n coefficient (transport, node 2 only)
    # per-stage hub-side local derivatives
    dRow_dTh = np.zeros((s, Nn, 3, 3))
    dRow_dOm = np.zeros((s, Nn, 3, 3))
    dRow_dKom = np.zeros((s, Nn, 3, 3))
    msum = np.zeros((s, Nn))  # ∂row n/∂b (times I)
    Gs = np.zeros((s, 3, 3))
    # hub rows wrt node 2 of each tether: (x, v, a) blocks for r_Vs (0:3) and r_ω (6:9)
    dHub_dx2 = np.zeros((s, m, 9, 3))
    dHub_dv2 = np.zeros((s, m, 9, 3))
    dHub_da2 = np.zeros((s, m, 9, 3))
    dHub_dTh = np.zeros((s, 9, 3))
    dHub_dOm = np.zeros((s, 9, 3))
    dHub_dKom = np.zeros((s, 9, 3))
    dHub_db = np.zeros((s, 9, 3))
    dHub_dKth = np.zeros((s, 9, 3))

    for i in range(s):
        ti = t0 + c[i] * dt
        # ---- hub stage state
        Xs = hub0[0:3] + c[i] * dt * hub0[3:6]
        th = hub0[6:9].copy()
        om = hub0[9:12].copy()
        for j in range(s):
            Xs = Xs + dt * dt * Ab[i, j] * Uh[j, 0:3]
            th = th + dt * A[i, j] * Uh[j, 3:6]
            om = om + dt * A[i, j] * Uh[j, 6:9]
        KVs = Uh[i, 0:3]
        Kth = Uh[i, 3:6]
        Kom = Uh[i, 6:9]
        g = sun_gravity(Xs, mu)
        G = tidal_tensor(Xs, mu)
        Gs[i] = G
        b = KVs - g
        R = rotation_b2g(th)
        dR = rotation_b2g_derivatives(th)
        # hub mass and inertia: the reeled-out material leaves from the anchors
        ms = ms0
        H = H0.copy()
        for jt in range(m):
            n1 = node_start[jt]
            dL = p1_init[jt] - (p0[n1] + pdot[jt] * c[i] * dt)
            ms -= rhoA * dL
            r = anchor[jt]
            rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
            for a_ in range(3):
                for c_ in range(3):
                    H[a_, c_] += rhoA * dL * r[a_] * r[c_]
                H[a_, a_] -= rhoA * dL * rr
        # ---- node stage states
        for n in range(Nn):
            for k in range(3):
                xv = x0[n, k] + c[i] * dt * v0[n, k]
                vv = v0[n, k]
                for j in range(s):
                    xv += dt * dt * Ab[i, j] * Ua[j, n, k]
                    vv += dt * A[i, j] * Ua[j, n, k]
                xs[n, k] = xv
                vs[n, k] = vv
        Hom = H @ om
        r_om = H @ Kom + _cross(om, Hom)
        r_Vs = ms * b
        torque_sum = np.zeros(3)
        for jt in range(m):
            n1 = node_start[jt]
            ne = node_count[jt] - 1  # elements
            r = anchor[jt]
            wr = _cross(om, r)
            # moving node kinematics (C1 eliminated)
            x1 = _matvec(R, r)
            v1 = _matvec(R, wr)
            a1b = _cross(Kom, r) + _cross(om, wr)
            a1 = _matvec(R, a1b)
            for k in range(3):
                xs[n1, k] = x1[k]
                vs[n1, k] = v1[k]
                acc[n1, k] = a1[k] + b[k]
            Gx = _matvec(G, x1)
            for k in range(3):
                acc[n1, k] -= Gx[k]
            for n in range(n1 + 1, n1 + ne + 1):
                Gx = _matvec(G, xs[n])
                for k in range(3):
                    acc[n, k] = Ua[i, n, k] + b[k] - Gx[k]
            lam = np.zeros(3)
            pd1 = pdot[jt]
            for e in range(ne):
                nA = n1 + e
                nB = nA + 1
                pA = p0[nA] + (pd1 * c[i] * dt if e == 0 else 0.0)
                Lp = p0[nB] - pA
                D0 = xs[nB, 0] - xs[nA, 0]
                D1 = xs[nB, 1] - xs[nA, 1]
                D2 = xs[nB, 2] - xs[nA, 2]
                Le = np.sqrt(D0 * D0 + D1 * D1 + D2 * D2)
                e0, e1, e2 = D0 / Le, D1 / Le, D2 / Le
                eps = (Le - Lp) / Lp
                T = EA * eps if eps > 0.0 else 0.0
                me = rhoA * Lp
                Maa = me / 3.0
                Mab = me / 6.0
                fA0 = Maa * acc[nA, 0] + Mab * acc[nB, 0] - T * e0
                fA1 = Maa * acc[nA, 1] + Mab * acc[nB, 1] - T * e1
                fA2 = Maa * acc[nA, 2] + Mab * acc[nB, 2] - T * e2
                fB0 = Mab * acc[nA, 0] + Maa * acc[nB, 0] + T * e0
                fB1 = Mab * acc[nA, 1] + Maa * acc[nB, 1] + T * e1
                fB2 = Mab * acc[nA, 2] + Maa * acc[nB, 2] + T * e2
                cxA = 0.0
                cxB = 0.0
                cvA = 0.0
                cvB = 0.0
                if e == 0 and pd1 != 0.0:
                    # mass transport F_p (only the variable-length element has ṗ ≠ 0)
                    wA = pd1 / 3.0
                    wB = pd1 / 6.0
                    Lpdot = -pd1
                    cvA = 2.0 * rhoA * wA
                    cvB = 2.0 * rhoA * wB
                    cxA = cvA * Lpdot / Lp
                    cxB = cvB * Lpdot / Lp
                    Dd0 = vs[nB, 0] - vs[nA, 0]
                    Dd1 = vs[nB, 1] - vs[nA, 1]
                    Dd2 = vs[nB, 2] - vs[nA, 2]
                    fA0 += cvA * (-Dd0) + cxA * D0
                    fA1 += cvA * (-Dd1) + cxA * D1
                    fA2 += cvA * (-Dd2) + cxA * D2
                    fB0 += cvB * (-Dd0) + cxB * D0
                    fB1 += cvB * (-Dd1) + cxB * D1
                    fB2 += cvB * (-Dd2) + cxB * D2
                if e == 0:
                    lam[0] += fA0
                    lam[1] += fA1
                    lam[2] += fA2
                else:
                    res_a[i, nA, 0] += fA0
                    res_a[i, nA, 1] += fA1
                    res_a[i, nA, 2] += fA2
                res_a[i, nB, 0] += fB0
                res_a[i, nB, 1] += fB1
                res_a[i, nB, 2] += fB2
                if want_jac:
                    # element stiffness k = EA/L_p eeᵀ + T/L_e (I − eeᵀ) (zero when slack)
                    k = np.zeros((3, 3))
                    if eps > 0.0:
                        ev = (e0, e1, e2)
                        ka = EA / Lp
                        kb = T / Le
                        for a_ in range(3):
                            for c_ in range(3):
                                k[a_, c_] = (ka - kb) * ev[a_] * ev[c_]
                            k[a_, a_] += kb
                    if e == 0:
                        # derivatives of λ (row A) and of row B wrt moving node and node 2
                        dlam_dx1 = k - Maa * G
                        dlam_dx2 = -k - Mab * G
                        dB_dx1 = -k - Mab * G
                        for a_ in range(3):
                            dlam_dx1[a_, a_] -= cxA
                            dlam_dx2[a_, a_] += cxA
                            dB_dx1[a_, a_] -= cxB
                        Kd[i, nB] += k - Maa * G
                        for a_ in range(3):
                            Kd[i, nB, a_, a_] += cxB
                        Md[i, nB] += Maa
                        Cv2[i, nB] = -cvB
                        msum[i, nB] += Maa + Mab
                        # kinematic derivatives of the moving node
                        dx1_dTh = np.empty((3, 3))
                        dv1_dTh = np.empty((3, 3))
                        da1_dTh = np.empty((3, 3))
                        for q in range(3):
                            col = _matvec(dR[q], r)
                            colv = _matvec(dR[q], wr)
                            cola = _matvec(dR[q], a1b)
                            for a_ in range(3):
                                dx1_dTh[a_, q] = col[a_]
                                dv1_dTh[a_, q] = colv[a_]
                                da1_dTh[a_, q] = cola[a_]
                        Sr = _skew(r)
                        dv1_dOm = -(R @ Sr)
                        # ∂[ω×(ω×r)]/∂ω = ω rᵀ + (ω·r) I − 2 r ωᵀ
                        Wm = np.zeros((3, 3))
                        wdr = om[0] * r[0] + om[1] * r[1] + om[2] * r[2]
                        for a_ in range(3):
                            for c_ in range(3):
                                Wm[a_, c_] = om[a_] * r[c_] - 2.0 * r[a_] * om[c_]
                            Wm[a_, a_] += wdr
                        da1_dOm = R @ Wm
                        da1_dKom = dv1_dOm
                        # row B (node 2) wrt hub through the moving node
                        dRow_dTh[i, nB] += dB_dx1 @ dx1_dTh + cvB * dv1_dTh + Mab * da1_dTh
                        dRow_dOm[i, nB] += cvB * dv1_dOm + Mab * da1_dOm
                        dRow_dKom[i, nB] += Mab * da1_dKom
                        # anchor force on the hub F_a = −λ − ρA ṗ² D/L_p, F_h = F_a + ρA ṗ v1
                        q_ = rhoA * pd1 * pd1 / Lp
                        dFa_dx2 = -dlam_dx2
                        dFa_dx1 = -dlam_dx1
                        for a_ in range(3):
                            dFa_dx2[a_, a_] -= q_
                            dFa_dx1[a_, a_] += q_
                        dFa_dv2 = cvA  # × I
                        dFa_dv1 = -cvA  # × I
                        dFa_da2 = -Mab
                        dFa_da1 = -Maa
                        dFa_db = -(Maa + Mab)
                        dFa_dTh = dFa_dx1 @ dx1_dTh + dFa_dv1 * dv1_dTh + dFa_da1 * da1_dTh
                        dFa_dOm = dFa_dv1 * dv1_dOm + dFa_da1 * da1_dOm
                        dFa_dKom = dFa_da1 * da1_dKom
                        dFh_dTh = dFa_dTh + rhoA * pd1 * dv1_dTh
                        dFh_dOm = dFa_dOm + rhoA * pd1 * dv1_dOm
                        SrRt = Sr @ R.T
                        # r_Vs = m_s b − Σ F_h ; r_ω = … − Σ S(r) Rᵀ F_a
                        for a_ in range(3):
                            for c_ in range(3):
                                dHub_dx2[i, jt, a_, c_] -= dFa_dx2[a_, c_]
                            dHub_dv2[i, jt, a_, a_] -= dFa_dv2
                            dHub_da2[i, jt, a_, a_] -= dFa_da2
                            dHub_db[i, a_, a_] -= dFa_db
                        tq_x2 = SrRt @ dFa_dx2
                        for a_ in range(3):
                            for c_ in range(3):
                                dHub_dx2[i, jt, 6 + a_, c_] -= tq_x2[a_, c_]
                                dHub_dv2[i, jt, 6 + a_, c_] -= SrRt[a_, c_] * dFa_dv2
                                dHub_da2[i, jt, 6 + a_, c_] -= SrRt[a_, c_] * dFa_da2
                                dHub_db[i, 6 + a_, c_] -= SrRt[a_, c_] * dFa_db
                        dHub_dTh[i, 0:3] -= dFh_dTh
                        dHub_dOm[i, 0:3] -= dFh_dOm
                        dHub_dKom[i, 0:3] -= dFa_dKom
                        # torque S(r) Rᵀ F_a; its dRᵀ/dΘ part is added once λ is complete
                        dHub_dTh[i, 6:9] -= SrRt @ dFa_dTh
                        dHub_dOm[i, 6:9] -= SrRt @ dFa_dOm
                        dHub_dKom[i, 6:9] -= SrRt @ dFa_dKom
                    else:
                        Kd[i, nA] += k - Maa * G
                        Kd[i, nB] += k - Maa * G
                        Ko[i, nA] += -k - Mab * G
                        Md[i, nA] += Maa
                        Md[i, nB] += Maa
                        Mo[i, nA] += Mab
                        msum[i, nA] += Maa + Mab
                        msum[i, nB] += Maa + Mab
            # remote unit at the tip: lumped mass and tangential thrust along R Y'
            nt = n1 + ne
            Fthr = thrust[jt]
            thr = _matvec(R, yprime[jt])
            for k in range(3):
                res_a[i, nt, k] += mRU * acc[nt, k] - Fthr * thr[k]
            if want_jac:
                Md[i, nt] += mRU
                Kd[i, nt] -= mRU * G
                msum[i, nt] += mRU
                for q in range(3):
                    col = _matvec(dR[q], yprime[jt])
                    for a_ in range(3):
                        dRow_dTh[i, nt, a_, q] -= Fthr * col[a_]
            # anchor reaction on the hub
            Lp0 = p0[n1 + 1] - (p0[n1] + pd1 * c[i] * dt)
            Fa = np.empty(3)
            for k in range(3):
                D0k = xs[n1 + 1, k] - xs[n1, k]
                Fa[k] = -lam[k] - rhoA * pd1 * pd1 * D0k / Lp0
                r_Vs[k] -= Fa[k] + rhoA * pd1 * v1[k]
            RtFa = _matTvec(R, Fa)
            torque_sum += _cross(r, RtFa)
            if want_jac:
                # dRᵀ/dΘ_q part of the torque derivative
                Sr = _skew(r)
                for q in range(3):
                    colq = Sr @ _matTvec(dR[q], Fa)
                    for a_ in range(3):
                        dHub_dTh[i, 6 + a_, q] -= colq[a_]
        r_om -= torque_sum
        # control torque (and gravity gradient on the hub)
        if ctrl_mode == CONTROL_CONTINUOUS:
            th_d, thd_d, thdd_d = desired_attitude(ti, Rd0, omega_d)
            r_om -= pd_net_torque(th, om, th_d, thd_d, thdd_d, kp, kd, Hctrl)
            if want_jac:
                dTc, dOc = pd_net_torque_jacobian(th, om, th_d, thd_d, thdd_d, kp, kd, Hctrl)
                dHub_dTh[i, 6:9] -= dTc
                dHub_dOm[i, 6:9] -= dOc
        else:
            r_om -= torque_held
            r_om -= gravity_gradient_torque_body(th, Xs, H, mu)
        r_th = Kth - kinematic_matrix(th) @ om
        for k in range(3):
            res_h[i, k] = r_Vs[k]
            res_h[i, 3 + k] = r_th[k]
            res_h[i, 6 + k] = r_om[k]
        if want_jac:
            for a_ in range(3):
                dHub_db[i, a_, a_] += ms
            dHub_dKom[i, 6:9] += H
            # gyroscopic ∂(ω × Hω)/∂ω = S(ω) H − S(Hω)
            dHub_dOm[i, 6:9] += _skew(om) @ H - _skew(Hom)
            dHub_dTh[i, 3:6] -= _kinematic_rate_jacobian(th, om)
            dHub_dOm[i, 3:6] -= kinematic_matrix(th)
            for a_ in range(3):
                dHub_dKth[i, 3 + a_, a_] = 1.0

    if not want_jac:
        return
    # ---- combine local derivatives into the stage-coupled Jacobian
    for i in range(s):
        for j in range(s):
            dij = 1.0 if i == j else 0.0
            wx = dt * dt * Ab[i, j]
            wv = dt * A[i, j]
            # ∂b_i/∂K_Vs,j = δ_ij I − Δt² Ab_ij G_i
            dbdK = -wx * Gs[i]
            for a_ in range(3):
                dbdK[a_, a_] += dij
            for jt in range(m):
                n1 = node_start[jt]
                ne = node_count[jt] - 1
                for n in range(n1 + 1, n1 + ne + 1):
                    for a_ in range(3):
                        ra = 3 * i + a_
                        for c_ in range(3):
                            ca = 3 * j + c_
                            Dg[n, ra, ca] += wx * Kd[i, n, a_, c_]
                            if n < n1 + ne:
                                Up[n, ra, ca] += wx * Ko[i, n, a_, c_]
                            # hub columns: K_Vs, K_Θ, K_ω of stage j
                            Bm[n, ra, 9 * j + c_] += msum[i, n] * dbdK[a_, c_]
                            Bm[n, ra, 9 * j + 3 + c_] += wv * dRow_dTh[i, n, a_, c_]
                            Bm[n, ra, 9 * j + 6 + c_] += (wv * dRow_dOm[i, n, a_, c_]
                                                          + dij * dRow_dKom[i, n, a_, c_])
                        Dg[n, ra, 3 * j + a_] += dij * Md[i, n] + wv * Cv2[i, n]
                        if n < n1 + ne:
                            Up[n, ra, 3 * j + a_] += dij * Mo[i, n]
                # hub rows wrt node 2
                for hr in range(9):
                    for c_ in range(3):
                        Cm[jt, 9 * i + hr, 3 * j + c_] += (dij * dHub_da2[i, jt, hr, c_]
                                                          + wx * dHub_dx2[i, jt, hr, c_]
                                                          + wv * dHub_dv2[i, jt, hr, c_])
            for hr in range(9):
                for c_ in range(3):
                    acc_b = 0.0
                    for q in range(3):
                        acc_b += dHub_db[i, hr, q] * dbdK[q, c_]
                    Hh[9 * i + hr, 9 * j + c_] += acc_b
                    Hh[9 * i + hr, 9 * j + 3 + c_] += (wv * dHub_dTh[i, hr, c_]
                                                      + dij * dHub_dKth[i, hr, c_])
                    Hh[9 * i + hr, 9 * j + 6 + c_] += (wv * dHub_dOm[i, hr, c_]
                                                      + dij * dHub_dKom[i, hr, c_])


# ----------------------------------------------------------------------------
# structured solve: block Thomas per tether + Schur complement for the hub
# ----------------------------------------------------------------------------
@njit(cache=True)
def factor(Dg, Up, Bm, Cm, Hh, node_start, node_count, Dinv, Y, Sinv):
    """Factor the bordered block-tridiagonal Jacobian in place of Dinv, Y, Sinv.

    The block below the diagonal equals the one above (Lo[n] = Up[n], stage structure
    included), because element stiffness, consistent mass and tidal tensor are symmetric
    3×3 blocks and transport terms only touch the moving node, which is not an unknown.
    Returns False if a block is singular.
    """
    m = node_start.shape[0]
    S = Hh.copy()
    for jt in range(m):
        n1 = node_start[jt]
        first = n1 + 1
        last = n1 + node_count[jt] - 1
        # forward elimination
        for n in range(first, last + 1):
            Dh = Dg[n].copy()
            Yf = Bm[n].copy()
            if n > first:
                W = Up[n - 1] @ Dinv[n - 1]
                Dh -= W @ Up[n - 1]
                Yf -= W @ Y[n - 1]
            Dinv[n] = np.linalg.inv(Dh)
            Y[n] = Yf  # forward-reduced right-hand side, back-substituted below
        # back substitution
        Y[last] = Dinv[last] @ Y[last]
        for n in range(last - 1, first - 1, -1):
            Y[n] = Dinv[n] @ (Y[n] - Up[n] @ Y[n + 1])
        S -= Cm[jt] @ Y[first]
    Sinv[:] = np.linalg.inv(S)
    return True


@njit(cache=True)
def solve(res_blk, res_hub, Up, Cm, node_start, node_count, Dinv, Y, Sinv, out_blk, out_hub):
    """Solve J u = r with the factorization of `factor` (r in block layout (Nn, 3s))."""
    m = node_start.shape[0]
    z = np.zeros_like(res_blk)
    rh = res_hub.copy()
    for jt in range(m):
        n1 = node_start[jt]
        first = n1 + 1
        last = n1 + node_count[jt] - 1
        for n in range(first, last + 1):
            zf = res_blk[n].copy()
            if n > first:
                zf -= Up[n - 1] @ (Dinv[n - 1] @ z[n - 1])
            z[n] = zf
        z[last] = Dinv[last] @ z[last]
        for n in range(last - 1, first - 1, -1):
            z[n] = Dinv[n] @ (z[n] - Up[n] @ z[n + 1])
        rh -= Cm[jt] @ z[first]
    uh = Sinv @ rh
    out_hub[:] = uh
    for jt in range(m):
        n1 = node_start[jt]
        for n in range(n1 + 1, n1 + node_count[jt]):
            out_blk[n] = z[n] - Y[n] @ uh
