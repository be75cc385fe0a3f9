"""The structured linear solve of a Newton step (docs/model.md §7): block Thomas
elimination per tether and a Schur complement for the hub.

The Jacobian (`model.kernels.BlockJacobian`) is, per tether, block tridiagonal in the
free nodes (diagonal blocks Dg[n], upper blocks Up[n], 3s × 3s), bordered by hub
columns Bm[n] (3s × 9s) in every node row and hub rows Cm[j] (9s × 3s) against each
tether's first free node only, with the hub block Hh (9s × 9s). The block below the
diagonal equals the one above (Lo[n] = Up[n], stage structure included), because
element stiffness, consistent mass and the tidal tensor are symmetric 3×3 blocks and
transport terms only touch the moving node, which is not an unknown. Cost: linear in
the node count; all loops, no BLAS calls (see model/dense.py for why).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..model.dense import inv_into, mm_into, mm_sub_into, mv_into, mv_sub_into


class Factorization(NamedTuple):
    """A factored Jacobian: Dinv[n] the inverted reduced diagonal blocks, Y[n] the
    back-substituted border columns (tether block⁻¹ Bm), Sinv the inverted Schur
    complement of the hub, and the copies of the blocks Up, Cm that a solve also
    needs (so that a factorization is complete on its own: it outlives the Jacobian's
    scratch arrays, across periods and into forks)."""

    Dinv: np.ndarray  # (Nn, 3s, 3s)
    Y: np.ndarray  # (Nn, 3s, 9s)
    Sinv: np.ndarray  # (9s, 9s)
    Up: np.ndarray  # (Nn, 3s, 3s)
    Cm: np.ndarray  # (m, 9s, 3s)


class SolveScratch(NamedTuple):
    """Scratch arrays of factor/solve (no content survives a call)."""

    node_a: np.ndarray  # (3s, 3s)
    node_b: np.ndarray  # (3s, 3s)
    node_c: np.ndarray  # (3s, 3s)
    border: np.ndarray  # (3s, 9s)
    schur: np.ndarray  # (9s, 9s)
    schur_b: np.ndarray  # (9s, 9s)
    z: np.ndarray  # (Nn, 3s)
    vec_node: np.ndarray  # (3s,)
    vec_hub: np.ndarray  # (9s,)
    hub_correction: np.ndarray  # (9s,) the hub unknowns' correction of a solve


def allocate_factorization(stages: int, node_total: int,
                           tether_count: int) -> Factorization:
    s, Nn, m = stages, node_total, tether_count
    return Factorization(np.zeros((Nn, 3 * s, 3 * s)), np.zeros((Nn, 3 * s, 9 * s)),
                         np.zeros((9 * s, 9 * s)), np.zeros((Nn, 3 * s, 3 * s)),
                         np.zeros((m, 9 * s, 3 * s)))


def allocate_solve_scratch(stages: int, node_total: int) -> SolveScratch:
    s, Nn = stages, node_total
    z = np.zeros
    return SolveScratch(z((3 * s, 3 * s)), z((3 * s, 3 * s)), z((3 * s, 3 * s)),
                        z((3 * s, 9 * s)), z((9 * s, 9 * s)), z((9 * s, 9 * s)),
                        z((Nn, 3 * s)), z(3 * s), z(9 * s), z(9 * s))


# error_model="numpy": no zero test before each division (see model.kernels.assemble)
@njit(cache=True, error_model="numpy")
def factor(jac, node_start, node_count, fac, scratch):
    """Factor the bordered block-tridiagonal Jacobian `jac` (a BlockJacobian) into `fac`.

    Returns False if a block is singular (the factorization is then unusable).
    """
    Dg, Up, Bm, Cm = jac.Dg, jac.Up, jac.Bm, jac.Cm
    Dinv, Y = fac.Dinv, fac.Y
    fac.Up[:] = Up
    fac.Cm[:] = Cm
    Dh, W, gj = scratch.node_a, scratch.node_b, scratch.node_c
    S = scratch.schur
    S[:] = jac.Hh
    tmp = scratch.border
    for jt in range(node_start.shape[0]):
        first = node_start[jt] + 1
        last = node_start[jt] + node_count[jt] - 1
        # forward elimination
        for n in range(first, last + 1):
            Dh[:] = Dg[n]
            Y[n] = Bm[n]
            if n > first:
                mm_into(W, Up[n - 1], Dinv[n - 1])
                mm_sub_into(Dh, W, Up[n - 1])
                mm_sub_into(Y[n], W, Y[n - 1])
            if not inv_into(Dinv[n], Dh, gj):
                return False
        # back substitution of the border columns
        tmp[:] = Y[last]
        mm_into(Y[last], Dinv[last], tmp)
        for n in range(last - 1, first - 1, -1):
            tmp[:] = Y[n]
            mm_sub_into(tmp, Up[n], Y[n + 1])
            mm_into(Y[n], Dinv[n], tmp)
        mm_sub_into(S, Cm[jt], Y[first])
    return inv_into(fac.Sinv, S, scratch.schur_b)


# error_model="numpy": no zero test before each division (see model.kernels.assemble)
@njit(cache=True, error_model="numpy")
def solve(res_a, res_h, node_start, node_count, fac, scratch, out_a, out_h):
    """Solve J u = r for the residual res_a (s, Nn, 3), res_h (s, 9) with the
    factorization `fac`.

    out_a (s, Nn, 3) and out_h (s, 9) receive the correction in the residual's layout
    (the moving nodes' entries are left untouched).
    """
    s = res_a.shape[0]
    Up, Cm = fac.Up, fac.Cm
    Dinv, Y = fac.Dinv, fac.Y
    z = scratch.z
    t = scratch.vec_node
    rh = scratch.vec_hub
    for i in range(s):
        for k in range(9):
            rh[9 * i + k] = res_h[i, k]
    for jt in range(node_start.shape[0]):
        first = node_start[jt] + 1
        last = node_start[jt] + node_count[jt] - 1
        for n in range(first, last + 1):
            for i in range(s):
                for k in range(3):
                    z[n, 3 * i + k] = res_a[i, n, k]
            if n > first:
                mv_into(t, Dinv[n - 1], z[n - 1])
                mv_sub_into(z[n], Up[n - 1], t)
        t[:] = z[last]
        mv_into(z[last], Dinv[last], t)
        for n in range(last - 1, first - 1, -1):
            t[:] = z[n]
            mv_sub_into(t, Up[n], z[n + 1])
            mv_into(z[n], Dinv[n], t)
        mv_sub_into(rh, Cm[jt], z[first])
    uh = scratch.hub_correction
    mv_into(uh, fac.Sinv, rh)
    for i in range(s):
        for k in range(9):
            out_h[i, k] = uh[9 * i + k]
    for jt in range(node_start.shape[0]):
        first = node_start[jt] + 1
        last = node_start[jt] + node_count[jt] - 1
        for n in range(first, last + 1):
            mv_sub_into(z[n], Y[n], uh)
            for i in range(s):
                for k in range(3):
                    out_a[i, n, k] = z[n, 3 * i + k]
