"""Small dense linear algebra of the compiled paths: the KKT solve of a phase's forward dynamics
and one Gaussian elimination (the plant's Delassus system, FARC's invkine Newton step).

Plain loops: the systems are at most about 15 x 15, where a LAPACK call costs more than the
arithmetic. References: :func:`exo_pin.constrained.forward_dynamics` (the KKT solve) and
``numpy.linalg.solve`` (the elimination, LAPACK's dgesv, which also pivots by rows).

:func:`lapack_solve` is ``numpy.linalg.solve`` for one square system as numba compiles it
(the same LAPACK call on the same column-major copies, so the same bits) without numba's
generic shape checks and their formatted messages: a fraction of its compile time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.np import linalg as _nblinalg  # numba's LAPACK binding (what np.linalg.solve calls)

from .jit import kernel

_nblinalg.ensure_lapack()  # scipy's LAPACK behind numba's helper
# numba's own binding of ?gesv (the one np.linalg.solve calls): info(kind, n, nrhs, a, lda, ipiv, b, ldb)
_F64P = types.CPointer(types.float64)
_XGESV = types.ExternalFunction(
    "numba_xgesv",
    types.intc(types.char, types.intp, types.intp, _F64P, types.intp, types.CPointer(_nblinalg.F_INT_nbtype), _F64P, types.intp),
)  # fmt: skip
_KIND_D = ord("d")
_F_INT = _nblinalg.F_INT_nptype


@kernel(refcounts=True)
def lapack_solve(A, b):
    """x (n,) = A^-1 b for A (n, n), b (n,) float64: ``numpy.linalg.solve`` as numba compiles
    it (LAPACK's dgesv on column-major copies; the same errors: LinAlgError for a non-finite
    entry or a singular A), bit for bit."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            if not math.isfinite(A[i, j]):
                raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    for i in range(n):
        if not math.isfinite(b[i]):
            raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    a = np.empty((n, n)).T  # column-major (the copy LAPACK overwrites)
    for i in range(n):
        for j in range(n):
            a[i, j] = A[i, j]
    x = b.copy()
    ipiv = np.empty(n, dtype=_F_INT)
    r = _XGESV(_KIND_D, n, 1, a.ctypes, n, ipiv.ctypes, x.ctypes, n)
    # a and ipiv used after the call: numba frees an array after its last use (.ctypes is not)
    if r < 0 or a.shape[0] != n or ipiv.shape[0] != n:
        raise AssertionError("dgesv: an illegal argument")
    if r > 0:
        raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
    return x


# Status codes of kkt_solve_ws (exo_pin._kernels.plant adds NON_FINITE = 1 to them).
OK, NOT_PD, SINGULAR = 0, 2, 3


@njit(cache=True, nogil=True, inline="always")
def pivot_row(A, col):
    """Partial pivoting: (p, |A[p, col]|) for the row p >= col with the largest |A[r, col]|
    (the first of equals), A (n, n)."""
    p = col
    best = abs(A[col, col])
    for r in range(col + 1, A.shape[0]):
        if abs(A[r, col]) > best:
            best = abs(A[r, col])
            p = r
    return p, best


@njit(cache=True, nogil=True, inline="always")
def solve_in_place(A, b, x):
    """x = A^-1 b (A (n, n), b and x (n,)) by Gaussian elimination with partial pivoting, as
    LAPACK's dgesv: it fails only on an exactly zero (or NaN) pivot. A and b are overwritten.
    Returns False when singular."""
    n = A.shape[0]
    for col in range(n):
        p, best = pivot_row(A, col)
        if best == 0.0 or best != best:
            return False
        if p != col:
            for j in range(n):
                A[col, j], A[p, j] = A[p, j], A[col, j]
            b[col], b[p] = b[p], b[col]
        piv = A[col, col]
        for r in range(col + 1, n):
            f = A[r, col] / piv
            for j in range(col + 1, n):
                A[r, j] -= f * A[col, j]
            b[r] -= f * b[col]
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= A[i, j] * x[j]
        x[i] = acc / A[i, i]
    return True


@njit(cache=True, nogil=True, inline="always")
def cholesky_lower(M, L):
    """The lower Cholesky factor of M (n, n) into L (n, n), ``M = L L^T``; only L's lower
    triangle is written. Returns False when M is not positive definite (or holds a NaN)."""
    n = M.shape[0]
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:  # also catches NaN
            return False
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    return True


@njit(cache=True, nogil=True, inline="always")
def forward_columns(L, rhs, J, X):
    """``X = L^-1 [rhs, J^T]`` by forward substitution of all m + 1 columns at once: L (n, n)
    lower triangular, rhs (n,), J (m, n), X (n, m + 1)."""
    n = L.shape[0]
    m = J.shape[0]
    for i in range(n):
        X[i, 0] = rhs[i]
        for r in range(m):
            X[i, r + 1] = J[r, i]
    for i in range(n):
        inv = 1.0 / L[i, i]
        for k in range(i):
            f = L[i, k]
            for c in range(m + 1):
                X[i, c] -= f * X[k, c]
        for c in range(m + 1):
            X[i, c] *= inv


@kernel(refcounts=True)
def kkt_solve(M, rhs, Jc, gamma, qdd, lam):
    """:func:`kkt_solve_ws` with its scratch allocated here."""
    n = M.shape[0]
    m = Jc.shape[0]
    return kkt_solve_ws(
        M,
        rhs,
        Jc,
        gamma,
        qdd,
        lam,
        np.empty((n, n)),
        np.empty((n, m + 1)),
        np.empty(n),
        np.empty((m, m)),
        np.empty(m),
    )


@kernel
def kkt_solve_ws(M, rhs, Jc, gamma, qdd, lam, L, X, y, A, b):
    """``[M -J^T; J 0][qdd; lam] = [rhs; -gamma]`` by the range-space method.

    With ``M = L L^T``: ``V = L^-1 J^T``, ``w = L^-1 rhs``, the Delassus matrix
    ``A = J M^-1 J^T = V^T V``, ``A lam = -gamma - V^T w``, ``qdd = L^-T (w + V lam)``.
    M (n, n) SPD, rhs (n,), Jc (m, n), gamma (m,). Writes qdd (n,) and lam (m,).
    Returns OK, NOT_PD (M not positive definite) or SINGULAR (A singular: a zero or NaN pivot).
    Scratch: L (n, n), X (n, m + 1), y (n,), A (m, m), b (m,).
    """
    n = M.shape[0]
    m = Jc.shape[0]
    if not cholesky_lower(M, L):
        return NOT_PD
    forward_columns(L, rhs, Jc, X)  # column 0 of X is w, columns 1.. are V
    for i in range(n):
        y[i] = X[i, 0]
    if m > 0:
        for r in range(m):
            for c in range(r, m):
                acc = 0.0
                for i in range(n):
                    acc += X[i, r + 1] * X[i, c + 1]
                A[r, c] = acc
                A[c, r] = acc
            acc = 0.0
            for i in range(n):
                acc += X[i, r + 1] * X[i, 0]
            b[r] = -gamma[r] - acc
        if not solve_in_place(A, b, lam):
            return SINGULAR
        for i in range(n):
            acc = 0.0
            for r in range(m):
                acc += X[i, r + 1] * lam[r]
            y[i] += acc
    for i in range(n - 1, -1, -1):  # backward substitution L^T qdd = y
        acc = y[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * qdd[k]
        qdd[i] = acc / L[i, i]
    return OK


@kernel
def kkt_solve_force_ws(M, rhs, Jc, Jforce, gamma, qdd, lam, L, X, y, A, b):
    """``[M -J_f^T; J 0][qdd; lam] = [rhs; -gamma]``: the KKT system of a phase with sliding
    contacts, whose force Jacobian J_f differs from J_c on their normal rows
    (:meth:`exo_pin.constrained.PhaseData.force_jacobian`).

    With ``M = L L^T``: ``X = M^-1 [rhs, J_f^T]`` (forward and backward substitution), the
    Delassus matrix ``A = J X[:, 1:]`` (not symmetric), ``A lam = -gamma - J X[:, 0]``,
    ``qdd = X[:, 0] + X[:, 1:] lam``. Shapes and scratch as :func:`kkt_solve_ws`; returns OK,
    NOT_PD or SINGULAR.
    """
    n = M.shape[0]
    m = Jc.shape[0]
    if not cholesky_lower(M, L):
        return NOT_PD
    forward_columns(L, rhs, Jforce, X)  # L Y = [rhs, J_f^T]
    for i in range(n - 1, -1, -1):  # L^T X = Y
        inv = 1.0 / L[i, i]
        for k in range(i + 1, n):
            f = L[k, i]
            for c in range(m + 1):
                X[i, c] -= f * X[k, c]
        for c in range(m + 1):
            X[i, c] *= inv
    for r in range(m):
        for c in range(m):
            acc = 0.0
            for i in range(n):
                acc += Jc[r, i] * X[i, c + 1]
            A[r, c] = acc
        acc = 0.0
        for i in range(n):
            acc += Jc[r, i] * X[i, 0]
        b[r] = -gamma[r] - acc
    if m > 0 and not solve_in_place(A, b, lam):
        return SINGULAR
    for i in range(n):
        acc = X[i, 0]
        for r in range(m):
            acc += X[i, r + 1] * lam[r]
        qdd[i] = acc
    return OK


@njit(cache=True, nogil=True, inline="always")
def row_dot(A, r, x):
    """``sum_i A[r, i] x[i]`` (in index order), A (m, n), x (n,)."""
    acc = 0.0
    for i in range(x.shape[0]):
        acc += A[r, i] * x[i]
    return acc


@njit(cache=True, nogil=True, inline="always")
def nan_max(best, a):
    """max(best, a) where a NaN sticks, as with numpy's max."""
    if a != a or a > best:
        return a
    return best
