"""Small dense linear algebra for the compiled kernels: 3-vectors, 3×3 matrices and the
(3s)- and (9s)-sized blocks of the stage Jacobian.

Written as plain loops on purpose. numba's `@` and `np.linalg.inv` call BLAS/LAPACK,
which costs about a microsecond per call in argument checks, copies and workspace
allocation; for 3×3 to 18×18 matrices the loops below are 5–20× faster. An array
allocation costs about 70 ns, so 3-vector helpers return tuples (no allocation) and the
`*_into` forms write into a preallocated output. All accept complex input (the
complex-step derivatives use them).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def mv3(M, v):
    """M v for a 3×3 matrix and a 3-vector, as a tuple (no allocation)."""
    return (M[0, 0] * v[0] + M[0, 1] * v[1] + M[0, 2] * v[2],
            M[1, 0] * v[0] + M[1, 1] * v[1] + M[1, 2] * v[2],
            M[2, 0] * v[0] + M[2, 1] * v[1] + M[2, 2] * v[2])


@njit(cache=True, inline="always")
def mtv3(M, v):
    """Mᵀ v for a 3×3 matrix and a 3-vector, as a tuple."""
    return (M[0, 0] * v[0] + M[1, 0] * v[1] + M[2, 0] * v[2],
            M[0, 1] * v[0] + M[1, 1] * v[1] + M[2, 1] * v[2],
            M[0, 2] * v[0] + M[1, 2] * v[1] + M[2, 2] * v[2])


@njit(cache=True, inline="always")
def mv3_rows(M, v):
    """M v for a 3×3 matrix given as three row tuples (frames.rotation_b2g_rows), summed
    as mv3."""
    return (M[0][0] * v[0] + M[0][1] * v[1] + M[0][2] * v[2],
            M[1][0] * v[0] + M[1][1] * v[1] + M[1][2] * v[2],
            M[2][0] * v[0] + M[2][1] * v[1] + M[2][2] * v[2])


@njit(cache=True, inline="always")
def mtv3_rows(M, v):
    """Mᵀ v for a 3×3 matrix given as three row tuples, summed as mtv3."""
    return (M[0][0] * v[0] + M[1][0] * v[1] + M[2][0] * v[2],
            M[0][1] * v[0] + M[1][1] * v[1] + M[2][1] * v[2],
            M[0][2] * v[0] + M[1][2] * v[1] + M[2][2] * v[2])


@njit(cache=True, inline="always")
def cross3(a, b):
    """a × b, as a tuple."""
    return (a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def add3(a, b):
    """a + b for 3-vectors (arrays or tuples), as a tuple. (Tuples' own + concatenates.)"""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True, inline="always")
def sub3(a, b):
    """a − b for 3-vectors, as a tuple."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline="always")
def scale3(k, a):
    """k a for a scalar k and a 3-vector, as a tuple."""
    return (k * a[0], k * a[1], k * a[2])


@njit(cache=True, inline="always")
def array3(a):
    """A 3-vector tuple as a new array."""
    return np.array([a[0], a[1], a[2]])


@njit(cache=True, inline="always")
def skew3_rows(a):
    """S(a), the cross-product matrix (S(a) b = a × b), as three row tuples (no
    allocation)."""
    return ((0.0, -a[2], a[1]), (a[2], 0.0, -a[0]), (-a[1], a[0], 0.0))


@njit(cache=True, inline="always")
def mm3_into(C, A, B):
    """C = A B for 3×3 matrices, in place, each entry summed from 0.0 over l in order."""
    for i in range(3):
        for j in range(3):
            C[i, j] = 0.0
        for l in range(3):
            a = A[i, l]
            for j in range(3):
                C[i, j] += a * B[l, j]


# dst[...] = src for arrays of one shape, one function per rank, as plain nested loops:
# numba's `dst[:] = src` broadcasts (an index clamp per element, not vectorised), and a
# flat loop over reshaped views costs ~150 ns a call in the reshape (measured)
@njit(cache=True, inline="always")
def copy1_into(dst, src):
    """dst[:] = src for 1-d arrays of one length."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@njit(cache=True, inline="always")
def copy2_into(dst, src):
    """dst[:] = src for 2-d arrays of one shape."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True, inline="always")
def copy3_into(dst, src):
    """dst[:] = src for 3-d arrays of one shape."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            for k in range(dst.shape[2]):
                dst[i, j, k] = src[i, j, k]


@njit(cache=True, inline="always")
def mm_sub_into(C, A, B):
    """C −= A B (in place)."""
    n, k = A.shape
    p = B.shape[1]
    for i in range(n):
        for l in range(k):
            a = A[i, l]
            if a != 0.0:
                for j in range(p):
                    C[i, j] -= a * B[l, j]


@njit(cache=True, inline="always")
def mm_into(C, A, B):
    """C = A B (in place of C)."""
    n, k = A.shape
    p = B.shape[1]
    for i in range(n):
        for j in range(p):
            C[i, j] = 0.0
        for l in range(k):
            a = A[i, l]
            if a != 0.0:
                for j in range(p):
                    C[i, j] += a * B[l, j]


@njit(cache=True, inline="always")
def _mv_rows(y, A, x, subtract):
    """y = A x, or y −= A x with `subtract`; y must not overlap x.

    Each row is summed from 0.0 over the columns in order (so the result is the same,
    bit for bit, as one row at a time), but six (then three) rows at once: the sums of
    a row are a chain of dependent additions, whose latency, not their number, bounds a
    one-row loop over the 6- and 18-long rows of the stage blocks (s = 2); six
    independent chains fill the pipeline."""
    n, k = A.shape
    i = 0
    while i + 6 <= n:
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        a4 = 0.0
        a5 = 0.0
        for l in range(k):
            xl = x[l]
            a0 += A[i, l] * xl
            a1 += A[i + 1, l] * xl
            a2 += A[i + 2, l] * xl
            a3 += A[i + 3, l] * xl
            a4 += A[i + 4, l] * xl
            a5 += A[i + 5, l] * xl
        if subtract:
            y[i] -= a0
            y[i + 1] -= a1
            y[i + 2] -= a2
            y[i + 3] -= a3
            y[i + 4] -= a4
            y[i + 5] -= a5
        else:
            y[i] = a0
            y[i + 1] = a1
            y[i + 2] = a2
            y[i + 3] = a3
            y[i + 4] = a4
            y[i + 5] = a5
        i += 6
    while i + 3 <= n:
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        for l in range(k):
            xl = x[l]
            a0 += A[i, l] * xl
            a1 += A[i + 1, l] * xl
            a2 += A[i + 2, l] * xl
        if subtract:
            y[i] -= a0
            y[i + 1] -= a1
            y[i + 2] -= a2
        else:
            y[i] = a0
            y[i + 1] = a1
            y[i + 2] = a2
        i += 3
    while i < n:
        acc = 0.0
        for l in range(k):
            acc += A[i, l] * x[l]
        if subtract:
            y[i] -= acc
        else:
            y[i] = acc
        i += 1


@njit(cache=True, inline="always")
def mv_into(y, A, x):
    """y = A x (in place of y; y must not overlap x)."""
    _mv_rows(y, A, x, False)


@njit(cache=True, inline="always")
def mv_sub_into(y, A, x):
    """y −= A x (in place; y must not overlap x)."""
    _mv_rows(y, A, x, True)


# error_model="numpy": no zero test before each division (see model.kernels.assemble)
@njit(cache=True, error_model="numpy")
def inv_into(Ainv, A, scratch):
    """Ainv = A⁻¹ by Gauss–Jordan elimination with partial pivoting.

    scratch is an (n, n) array that is overwritten. Returns False (Ainv undefined) if
    a pivot is exactly zero or not finite.
    """
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            scratch[i, j] = A[i, j]
            Ainv[i, j] = 1.0 if i == j else 0.0
    for col in range(n):
        piv = col
        big = abs(scratch[col, col])
        for r in range(col + 1, n):
            if abs(scratch[r, col]) > big:
                big = abs(scratch[r, col])
                piv = r
        if not big > 0.0 or not np.isfinite(big):
            return False
        if piv != col:
            for j in range(n):
                t = scratch[col, j]
                scratch[col, j] = scratch[piv, j]
                scratch[piv, j] = t
                t = Ainv[col, j]
                Ainv[col, j] = Ainv[piv, j]
                Ainv[piv, j] = t
        d = 1.0 / scratch[col, col]
        for j in range(n):
            scratch[col, j] *= d
            Ainv[col, j] *= d
        for r in range(n):
            if r != col:
                f = scratch[r, col]
                if f != 0.0:
                    for j in range(n):
                        scratch[r, j] -= f * scratch[col, j]
                        Ainv[r, j] -= f * Ainv[col, j]
    return True
