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

from ..model.dense import (
    copy1_into,
    copy2_into,
    copy3_into,
    inv_into,
    mm_into,
    mm_sub_into,
    mv_into,
    mv_sub_into,
)


class Factorization(NamedTuple):
    """A factored Jacobian, each tether eliminated from its tip: Dinv[n] the inverted
    reduced diagonal blocks, W[n] = Up[n] Dinv[n + 1] (the multiplier that eliminates
    node n + 1 from row n), Y[n] the reduced border columns (Bm[n] − W[n] Y[n + 1], not
    back-substituted), Sinv the inverted Schur complement of the hub, and the copies of
    the blocks Up, Cm that a solve also needs (so that a factorization is complete on
    its own: it outlives the Jacobian's scratch arrays, across periods and into forks)."""

    Dinv: np.ndarray  # (Nn, 3s, 3s)
    Y: np.ndarray  # (Nn, 3s, 9s)
    Sinv: np.ndarray  # (9s, 9s)
    Up: np.ndarray  # (Nn, 3s, 3s)
    Cm: np.ndarray  # (m, 9s, 3s)
    W: np.ndarray  # (Nn, 3s, 3s)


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
                         np.zeros((m, 9 * s, 3 * s)), np.zeros((Nn, 3 * s, 3 * s)))


def allocate_solve_scratch(stages: int, node_total: int) -> SolveScratch:
    s, Nn = stages, node_total
    z = np.zeros
    return SolveScratch(z((3 * s, 3 * s)), z((3 * s, 3 * s)), z((3 * s, 3 * s)),
                        z((3 * s, 9 * s)), z((9 * s, 9 * s)), z((9 * s, 9 * s)),
                        z((Nn, 3 * s)), z(3 * s), z(9 * s), z(9 * s))


#: of the 9 hub unknowns of a stage (K_Vs, K_Θ, K_ω), the nodes after a tether's first
#: free node couple to the first TAIL_HUB_COLUMNS only: K_Vs through b (every node) and
#: K_Θ through the thrust direction (the tip); K_ω only through the moving node, i.e.
#: the first free node's row (model.kernels._first_element_derivatives). Eliminated
#: from the tip, the reduced border of those nodes keeps that structure.
TAIL_HUB_COLUMNS = 6


@njit(cache=True, inline="always")
def _mm_sub_tail_into(C, A, B):
    """C −= A B over the hub columns 9 j + k, k < TAIL_HUB_COLUMNS, of every stage j (C,
    B: (3s, 9s); the other columns of C untouched)."""
    n, k = A.shape
    stages = B.shape[1] // 9
    for i in range(n):
        for l in range(k):
            a = A[i, l]
            if a != 0.0:
                for j in range(stages):
                    for c in range(TAIL_HUB_COLUMNS):
                        C[i, 9 * j + c] -= a * B[l, 9 * j + c]


# error_model="numpy": no zero test before each division (see model.kernels.assemble)
@njit(cache=True, error_model="numpy")
def factor(jac, node_start, node_count, fac, scratch):
    """Factor the bordered block-tridiagonal Jacobian `jac` (a BlockJacobian) into `fac`.

    Each tether is eliminated from its tip towards its first free node, the only node
    the hub rows couple to: the Schur complement then needs only the first node's
    reduced blocks (no back substitution of the border), and the reduced border of the
    other nodes keeps their hub structure (TAIL_HUB_COLUMNS).
    Returns False if a block is singular (the factorization is then unusable).
    """
    Dg, Up, Bm, Cm = jac.Dg, jac.Up, jac.Bm, jac.Cm
    Dinv, Y, W = fac.Dinv, fac.Y, fac.W
    copy3_into(fac.Up, Up)
    copy3_into(fac.Cm, Cm)
    Dh, gj = scratch.node_a, scratch.node_c
    S = scratch.schur
    copy2_into(S, jac.Hh)
    tmp = scratch.border
    for jt in range(node_start.shape[0]):
        first = node_start[jt] + 1
        last = node_start[jt] + node_count[jt] - 1
        # elimination from the tip: W[n] = Up[n] D̃[n+1]⁻¹, D̃[n] = Dg[n] − W[n] Up[n]
        # (the block of row n + 1 against node n equals Up[n]), Y[n] = Bm[n] − W[n] Y[n+1]
        for n in range(last, first - 1, -1):
            copy2_into(Dh, Dg[n])
            copy2_into(Y[n], Bm[n])
            if n < last:
                mm_into(W[n], Up[n], Dinv[n + 1])
                mm_sub_into(Dh, W[n], Up[n])
                if n > first:
                    _mm_sub_tail_into(Y[n], W[n], Y[n + 1])
                else:  # every hub column of the first node
                    mm_sub_into(Y[n], W[n], Y[n + 1])
            if not inv_into(Dinv[n], Dh, gj):
                return False
        # the hub's Schur complement: S −= Cm D̃[first]⁻¹ Y[first]
        mm_into(tmp, Dinv[first], Y[first])
        mm_sub_into(S, Cm[jt], tmp)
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
    Dinv, Y, W = fac.Dinv, fac.Y, fac.W
    z = scratch.z
    t = scratch.vec_node
    rh = scratch.vec_hub
    for i in range(s):
        for k in range(9):
            rh[9 * i + k] = res_h[i, k]
    for jt in range(node_start.shape[0]):
        first = node_start[jt] + 1
        last = node_start[jt] + node_count[jt] - 1
        # the reduced residual from the tip: z[n] = r[n] − W[n] z[n+1]
        for n in range(last, first - 1, -1):
            for i in range(s):
                for k in range(3):
                    z[n, 3 * i + k] = res_a[i, n, k]
            if n < last:
                mv_sub_into(z[n], W[n], z[n + 1])
        # the hub's right-hand side: rh −= Cm D̃[first]⁻¹ z[first]
        mv_into(t, Dinv[first], z[first])
        mv_sub_into(rh, Cm[jt], t)
    uh = scratch.hub_correction
    mv_into(uh, fac.Sinv, rh)
    for i in range(s):
        for k in range(9):
            out_h[i, k] = uh[9 * i + k]
    for jt in range(node_start.shape[0]):
        first = node_start[jt] + 1
        last = node_start[jt] + node_count[jt] - 1
        # from the first node to the tip: u[n] = D̃[n]⁻¹ (z[n] − Y[n] uh − Up[n−1] u[n−1]),
        # u[n] kept in z[n]. Y[n] uh over all 9s columns: the ones outside the tail are
        # zero, and a sum over the tail's columns alone measured slower (a 12-long
        # strided sum per row against 18 contiguous)
        for n in range(first, last + 1):
            copy1_into(t, z[n])
            mv_sub_into(t, Y[n], uh)
            if n > first:
                mv_sub_into(t, Up[n - 1], z[n - 1])
            mv_into(z[n], Dinv[n], t)
            for i in range(s):
                for k in range(3):
                    out_a[i, n, k] = z[n, 3 * i + k]
