"""The structured solve of a Newton step (integrator/block_solve.py): each tether
eliminated from its tip, the reduced border kept on the hub columns the nodes after the
first couple to (TAIL_HUB_COLUMNS). Its result must equal a dense solve of the same
block system, for random systems of that structure and for the Jacobians the model
assembles (which must have that structure)."""

from __future__ import annotations

import numpy as np
import pytest

from esail_ros.integrator import gauss
from esail_ros.integrator.block_solve import (
    TAIL_HUB_COLUMNS,
    allocate_factorization,
    allocate_solve_scratch,
    factor,
    solve,
)
from esail_ros.model.kernels import BlockJacobian, Controls, assemble
from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation


def _dense(jac, node_start, node_count, s):
    """The Jacobian as one dense matrix: the free nodes of every tether (3s each, in
    node order), then the hub's 9s unknowns; and the index of each free node's block."""
    free = [n for j in range(len(node_start))
            for n in range(node_start[j] + 1, node_start[j] + node_count[j])]
    where = {n: 3 * s * k for k, n in enumerate(free)}
    size = 3 * s * len(free) + 9 * s
    hub = 3 * s * len(free)
    J = np.zeros((size, size))
    for j in range(len(node_start)):
        first, last = node_start[j] + 1, node_start[j] + node_count[j] - 1
        for n in range(first, last + 1):
            r = where[n]
            J[r:r + 3 * s, r:r + 3 * s] = jac.Dg[n]
            J[r:r + 3 * s, hub:] = jac.Bm[n]
            if n < last:  # the block below the diagonal equals the one above
                q = where[n + 1]
                J[r:r + 3 * s, q:q + 3 * s] = jac.Up[n]
                J[q:q + 3 * s, r:r + 3 * s] = jac.Up[n]
        J[hub:, where[first]:where[first] + 3 * s] = jac.Cm[j]
    J[hub:, hub:] = jac.Hh
    return J, where, hub


def _residual_vector(res_a, res_h, where, hub, s):
    r = np.zeros(hub + 9 * s)
    for n, k in where.items():
        r[k:k + 3 * s] = res_a[:, n, :].reshape(-1)
    r[hub:] = res_h.reshape(-1)
    return r


def _check_against_dense(jac, res_a, res_h, node_start, node_count, s, rtol):
    Nn, m = jac.Dg.shape[0], len(node_start)
    fac = allocate_factorization(s, Nn, m)
    scratch = allocate_solve_scratch(s, Nn)
    assert factor(jac, node_start, node_count, fac, scratch)
    out_a, out_h = np.zeros_like(res_a), np.zeros_like(res_h)
    solve(res_a, res_h, node_start, node_count, fac, scratch, out_a, out_h)
    J, where, hub = _dense(jac, node_start, node_count, s)
    u = np.linalg.solve(J, _residual_vector(res_a, res_h, where, hub, s))
    got = _residual_vector(out_a, out_h, where, hub, s)
    # relative to the solution's size, per block (nodes and hub differ by orders)
    for k in list(where.values()) + [hub]:
        width = 9 * s if k == hub else 3 * s
        ref = u[k:k + width]
        assert np.max(np.abs(got[k:k + width] - ref)) <= rtol * np.max(np.abs(ref))


def _random_system(rng, s, counts):
    """A random, diagonally dominant bordered block-tridiagonal system with the model's
    hub structure: K_ω columns only in each tether's first free node's border."""
    node_count = np.array(counts, dtype=np.int64)
    node_start = np.concatenate(([0], np.cumsum(node_count)[:-1])).astype(np.int64)
    Nn, m, b = int(node_count.sum()), len(counts), 3 * s
    Dg = rng.normal(size=(Nn, b, b)) + 8.0 * np.eye(b)
    Up = rng.normal(size=(Nn, b, b))
    Bm = rng.normal(size=(Nn, b, 9 * s))
    for j in range(m):
        for n in range(node_start[j] + 2, node_start[j] + node_count[j]):
            for i in range(s):
                Bm[n, :, 9 * i + TAIL_HUB_COLUMNS:9 * i + 9] = 0.0
    Cm = rng.normal(size=(m, 9 * s, b))
    Hh = rng.normal(size=(9 * s, 9 * s)) + 20.0 * np.eye(9 * s)
    jac = BlockJacobian(Dg=Dg, Up=Up, Bm=Bm, Cm=Cm, Hh=Hh)
    return jac, rng.normal(size=(s, Nn, 3)), rng.normal(size=(s, 9)), node_start, node_count


@pytest.mark.parametrize("s", [1, 2, 3])
@pytest.mark.parametrize("counts", [(2, 2, 2, 2), (2, 5, 9, 3), (12,)])
def test_the_solve_equals_a_dense_solve_of_a_random_system(s, counts):
    rng = np.random.default_rng(100 * s + sum(counts))
    jac, res_a, res_h, node_start, node_count = _random_system(rng, s, counts)
    _check_against_dense(jac, res_a, res_h, node_start, node_count, s, rtol=1e-12)


def test_a_border_outside_the_structure_is_not_solved():
    # the tip elimination assumes no K_ω column beyond the first free node: a system
    # that has one is solved wrongly, so the structure test below matters
    rng = np.random.default_rng(7)
    jac, res_a, res_h, node_start, node_count = _random_system(rng, 2, (6,))
    jac.Bm[4, :, 8] = 1.0
    with pytest.raises(AssertionError):
        _check_against_dense(jac, res_a, res_h, node_start, node_count, 2, rtol=1e-12)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("case, start_s, dt_s", [("E", 400.0, 0.01), ("E", 400.0, 0.0005),
                                                 ("E", 700.0, 0.01)])
def test_the_solve_of_the_model_jacobian_equals_a_dense_solve(case, start_s, dt_s):
    # tethers of several elements, reeling out, with thrust (E: continuous control)
    params = load_parameter_file(case).replace(step_control="fixed", dt_s=0.01)
    sim = Simulation(params)
    sim.advance_periods(int(round(start_s / params.control_period_s)))
    st = gauss.kernel_state(sim.state)
    assert min(st.node_count) >= 3  # a first node, interior nodes and a tip
    work = sim._work
    s = sim.setup.tableau.A.shape[0]
    assemble(sim.setup, st, Controls(sim.last_thrust_n, sim.last_torque_body_nm), sim.t_s,
             dt_s, True, work.assembly)
    jac = work.assembly.jacobian
    for j in range(len(st.node_start)):  # the structure the elimination relies on
        for n in range(st.node_start[j] + 2, st.node_start[j] + st.node_count[j]):
            for i in range(s):
                assert not np.any(jac.Bm[n, :, 9 * i + TAIL_HUB_COLUMNS:9 * i + 9])
    _check_against_dense(jac, work.assembly.res_a, work.assembly.res_h, st.node_start,
                         st.node_count, s, rtol=1e-12)
