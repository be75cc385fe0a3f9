"""The analytic Jacobian of the stage equations against central finite differences
(the test oracle), for deployment with thrust and the continuous PD law."""

import numpy as np
import pytest

from esail_ros.integrator.gauss import kernel_state
from esail_ros.model import kernels
from esail_ros.model.parameters import ModelParameters
from esail_ros.model.tether import divide_first_element
from esail_ros.simulation import Simulation


def _assemble(sim, st, Ua, Uh, want_jac):
    s = sim.tableau.stages
    work = kernels.allocate_workspace(s, st.x.shape[0], st.tether_count)
    state = kernel_state(st)._replace(Ua=Ua, Uh=Uh)
    controls = kernels.Controls(thrust_n=np.full(st.tether_count, 0.005),
                                torque_body_nm=np.zeros(3))
    kernels.assemble(sim.setup, state, controls, st.t_s, sim.dt_s * 20, want_jac, work)
    return work.res_a, work.res_h, tuple(work.jacobian)


def _dense(st, s, blocks):
    """Dense Jacobian in the unknown ordering (free nodes, stage-major per node; hub)."""
    Dg, Up, Bm, Cm, Hh = blocks
    free = [n for j in range(st.tether_count)
            for n in range(st.node_start[j] + 1, st.node_start[j] + st.node_count[j])]
    idx = {n: 3 * s * q for q, n in enumerate(free)}
    N = 3 * s * len(free) + 9 * s
    J = np.zeros((N, N))
    h0 = 3 * s * len(free)
    for n in free:
        r = idx[n]
        J[r:r + 3 * s, r:r + 3 * s] = Dg[n]
        J[r:r + 3 * s, h0:] = Bm[n]
        if n + 1 in idx and n + 1 - 1 in idx and _same_tether(st, n, n + 1):
            c = idx[n + 1]
            J[r:r + 3 * s, c:c + 3 * s] = Up[n]
            J[c:c + 3 * s, r:r + 3 * s] = Up[n]
    for j in range(st.tether_count):
        n2 = st.node_start[j] + 1
        J[h0:, idx[n2]:idx[n2] + 3 * s] = Cm[j]
    J[h0:, h0:] = Hh
    return J, free, idx, h0


def _same_tether(st, a, b):
    for j in range(st.tether_count):
        lo, hi = st.node_start[j], st.node_start[j] + st.node_count[j]
        if lo <= a < hi and lo <= b < hi:
            return True
    return False


def _flat_res(st, s, free, res_a, res_h):
    out = [res_a[:, n, :].reshape(-1) for n in free]
    return np.concatenate(out + [res_h.reshape(-1)])


@pytest.mark.parametrize("stages", [1, 2, 3])
def test_jacobian_matches_finite_differences(stages):
    params = ModelParameters(stages=stages, sun_gravity=True)
    sim = Simulation(params)
    for _ in range(3):
        sim.advance()
    st = sim.state
    # make the tethers multi-element so free-free couplings are exercised
    st = divide_first_element(st, 0, 4.0)
    st = divide_first_element(st, 0, 2.0)
    st = divide_first_element(st, 2, 3.0)
    s = stages
    rng = np.random.default_rng(1)
    Ua = st.Ua + 1e-3 * rng.standard_normal(st.Ua.shape)
    Uh = st.Uh + 1e-6 * rng.standard_normal(st.Uh.shape)
    res_a, res_h, blocks = _assemble(sim, st, Ua, Uh, True)
    J, free, idx, h0 = _dense(st, s, blocks)
    J_fd = np.zeros_like(J)
    for n in free:
        for i in range(s):
            for k in range(3):
                col = idx[n] + 3 * i + k
                h = 3e-3
                Up_, Um_ = Ua.copy(), Ua.copy()
                Up_[i, n, k] += h
                Um_[i, n, k] -= h
                rp = _flat_res(st, s, free, *_assemble(sim, st, Up_, Uh, False)[:2])
                rm = _flat_res(st, s, free, *_assemble(sim, st, Um_, Uh, False)[:2])
                J_fd[:, col] = (rp - rm) / (2 * h)
    for i in range(s):
        for k in range(9):
            col = h0 + 9 * i + k
            h = 1e-7
            Up_, Um_ = Uh.copy(), Uh.copy()
            Up_[i, k] += h
            Um_[i, k] -= h
            rp = _flat_res(st, s, free, *_assemble(sim, st, Ua, Up_, False)[:2])
            rm = _flat_res(st, s, free, *_assemble(sim, st, Ua, Um_, False)[:2])
            J_fd[:, col] = (rp - rm) / (2 * h)
    scale = np.abs(J_fd).max(axis=0) + 1e-300
    err = np.abs(J - J_fd) / scale
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < 1e-5, f"Jacobian mismatch {err.max():.2e} at {worst}"
