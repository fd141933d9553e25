"""Kernels of the torque allocation (:mod:`exo_pin.control.allocation`, paper Eq. 40).

Gauss-Jordan inverses with row equilibration and a condition estimate, the stacked square
solve ``[B h; R h] P = [tau; 0]``, the ratio rows of Eq. 40, the legs' back Jacobians, and
the normalised QP data. The tests hold them against numpy.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import entry, kernel
from .reduction import invert_small

__all__ = [
    "inverse_equilibrated",
    "leg_jacobians",
    "qp_data",
    "ratio_rows",
    "relative_columns",
    "solve_stacked",
]


@kernel(refcounts=True)
def inverse_equilibrated(A):
    """(A^-1, cond) of a small square A by Gauss-Jordan with partial pivoting.

    The rows are equilibrated first (A = D A_s, each row of A_s has max |entry| 1);
    ``cond = n max|A_s^-1|``, a scale-free condition estimate (inf when a pivot vanishes).
    The elimination is :func:`exo_pin._kernels.reduction.invert_small`.
    """
    n = A.shape[0]
    A_s = np.empty((n, n))
    s = np.empty(n)
    for i in range(n):
        m = 0.0
        for j in range(n):
            m = max(m, abs(A[i, j]))
        if not m > 0.0:  # zero row (or NaN)
            return np.zeros((n, n)), np.inf
        s[i] = m
        for j in range(n):
            A_s[i, j] = A[i, j] / m
    X_s, ok = invert_small(A_s)
    if not ok:
        return X_s, np.inf
    X = np.empty((n, n))
    big = 0.0
    for i in range(n):
        for j in range(n):
            X[i, j] = X_s[i, j] / s[j]  # A^-1 = A_s^-1 D^-1
            big = max(big, abs(X_s[i, j]))
    return X, n * big


@kernel(refcounts=True)
def solve_stacked(B, R, h, tau):
    """(P, cond): solve ``[B h; R h] P = [tau; 0]`` (k + r = 6 rows)."""
    k = B.shape[0]
    r = R.shape[0]
    A = np.empty((k + r, 6))
    for i in range(k):
        for j in range(6):
            A[i, j] = B[i, j] * h[j]
    for i in range(r):
        for j in range(6):
            A[k + i, j] = R[i, j] * h[j]
    X, cond = inverse_equilibrated(A)
    P = np.zeros(6)
    for i in range(6):
        acc = 0.0
        for j in range(k):
            acc += X[i, j] * tau[j]
        P[i] = acc
    return P, cond


@kernel(refcounts=True)
def ratio_rows(J_L, J_R, w_L, w_R):
    """(R, cond_L, cond_R): ``R = [w_L J_L^-T, -w_R J_R^-T]`` (3, 6)."""
    X_L, cond_L = inverse_equilibrated(J_L)
    X_R, cond_R = inverse_equilibrated(J_R)
    R = np.empty((3, 6))
    for i in range(3):
        for j in range(3):
            R[i, j] = w_L * X_L[j, i]
            R[i, 3 + j] = -w_R * X_R[j, i]
    return R, cond_L, cond_R


@kernel(refcounts=True)
def relative_columns(J_b, J_s, p_b, p_s, first):
    """Columns first..first+2 of the planar Jacobian (3, 3) of point b relative to body s.

    ``v_rel = v_b - v_s - w_s x (p_b - p_s)``, ``w_rel = w_b - w_s`` (world axes): the motion
    of b seen with the body carrying frame s held still. J_b, J_s are LOCAL_WORLD_ALIGNED
    spatial Jacobians (6, nv); the planar rows are 0 (vx), 1 (vy), 5 (wz).
    """
    rx = p_b[0] - p_s[0]
    ry = p_b[1] - p_s[1]
    J = np.empty((3, 3))
    for j in range(3):
        c = first + j
        w_s = J_s[5, c]
        J[0, j] = J_b[0, c] - J_s[0, c] + ry * w_s  # -(w_s x r)_x = +w_s r_y
        J[1, j] = J_b[1, c] - J_s[1, c] - rx * w_s  # -(w_s x r)_y = -w_s r_x
        J[2, j] = J_b[5, c] - w_s
    return J


@entry(refcounts=True)  # returns arrays: see exo_pin._kernels.jit
def leg_jacobians(J_b, J_l, J_r, p_b, p_l, p_r):
    """(J_ubL, J_ubR): the back relative to the left sole over q1..q3 (v 3..5) and relative
    to the right sole over q4..q6 (v 6..8)."""
    return relative_columns(J_b, J_l, p_b, p_l, 3), relative_columns(J_b, J_r, p_b, p_r, 6)


@entry(refcounts=True)
def qp_data(B, h, tau, c, d, R, W, w_reg, p_pref):
    """(H, g, A, b) of the normalised QP of :class:`exo_pin.control.allocation.QPAllocator` (see its docstring)."""
    k = B.shape[0]
    r = R.shape[0]
    A = np.empty((k, 6))
    b = np.empty(k)
    for i in range(k):  # B h (c + d p) = tau, row scaled to unit norm
        acc = 0.0
        bi = tau[i]
        for j in range(6):
            A[i, j] = B[i, j] * h[j] * d[j]
            acc += A[i, j] * A[i, j]
            bi -= B[i, j] * h[j] * c[j]
        scale = 1.0 / math.sqrt(acc) if acc > 0.0 else 1.0
        for j in range(6):
            A[i, j] *= scale
        b[i] = bi * scale
    H = np.zeros((6, 6))
    g = np.zeros(6)
    if r == 0:
        for i in range(6):
            H[i, i] = W[i]
            g[i] = -W[i] * p_pref[i]
        return H, g, A, b
    M = np.empty((r, 6))
    r0 = np.zeros(r)
    sigma = 0.0
    for i in range(r):  # R h (c + d p) = M p + r0
        for j in range(6):
            M[i, j] = R[i, j] * h[j] * d[j]
            r0[i] += R[i, j] * h[j] * c[j]
            sigma += M[i, j] * M[i, j]
    sigma /= 6.0
    if sigma == 0.0:
        sigma = 1.0
    for a in range(6):
        for e in range(a, 6):
            acc = 0.0
            for i in range(r):
                acc += M[i, a] * M[i, e]
            H[a, e] = acc / sigma
            H[e, a] = H[a, e]
        acc = 0.0
        for i in range(r):
            acc += M[i, a] * r0[i]
        g[a] = acc / sigma
    for i in range(6):
        H[i, i] += w_reg * W[i]
        g[i] -= w_reg * W[i] * p_pref[i]
    return H, g, A, b
