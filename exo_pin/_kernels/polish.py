"""The QP polish's arithmetic (:func:`exo_pin.control.qp_polish.polish`): ProxQP's active set,
its independent rows, the KKT solve on them, and the checks, in one compiled call.

Reference: :func:`exo_pin.control.qp_polish.polish_reference` (numpy; LAPACK's LU where this
uses :func:`~exo_pin._kernels.linalg.solve_in_place`, the same partial pivoting), held
together by ``tests/test_qp_polish.py``. Plain loops: the problems have at most 9 unknowns
and about 20 rows, where numpy's per-call overhead is most of the cost.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import entry
from .linalg import solve_in_place

#: Status of :func:`polish_active_set`: the polished point is in ``x``; or refused, and why.
POLISHED, UNBOUNDED_ROW, SINGULAR, PULLS, INFEASIBLE = 0, 1, 2, 3, 4


@entry(refcounts=True)
def polish_active_set(
    H, g, A, b, C, lower, upper, has_box, box_lower, box_upper, x_raw, z, active_multiplier, feasibility, x
):
    """The polish (module docstring) of ProxQP's x_raw (n,) and z: H (n, n), g (n,), A (p, n),
    b (p,), C (m, n), lower and upper (m,), the box (n,) when ``has_box`` (z (m + n,), else
    (m,)). Writes the polished point to x (n,) and returns (status, active rows)."""
    n = g.shape[0]
    p = A.shape[0]
    m = C.shape[0]
    scale = 1.0
    for i in range(n):
        scale = max(scale, abs(g[i]))
        hx = 0.0
        for j in range(n):
            hx += H[i, j] * x_raw[j]
        scale = max(scale, abs(hx))
    threshold = active_multiplier * scale
    total = p + m + (n if has_box else 0)
    E = np.empty((total, n))
    e = np.empty(total)
    sign = np.zeros(total)
    k = 0
    for i in range(p):
        for j in range(n):
            E[k, j] = A[i, j]
        e[k] = b[i]
        k += 1
    active = 0
    for i in range(m + (n if has_box else 0)):
        zi = z[i]
        if zi > threshold:
            s = 1.0
        elif zi < -threshold:
            s = -1.0
        else:
            continue
        if i < m:
            value = upper[i] if s > 0.0 else lower[i]
            for j in range(n):
                E[k, j] = C[i, j]
        else:
            value = box_upper[i - m] if s > 0.0 else box_lower[i - m]
            for j in range(n):
                E[k, j] = 0.0
            E[k, i - m] = 1.0
        if not math.isfinite(value) or abs(value) >= 1e19:
            return UNBOUNDED_ROW, active + 1
        e[k] = value
        sign[k] = s
        k += 1
        active += 1
    # the independent rows, in order (modified Gram-Schmidt, twice)
    basis = np.empty((n, n))
    keep = np.zeros(k, dtype=np.bool_)
    r = np.empty(n)
    rank = 0
    for i in range(k):
        norm = 0.0
        for j in range(n):
            r[j] = E[i, j]
            norm += r[j] * r[j]
        norm = math.sqrt(norm)
        for _ in range(2):
            for q in range(rank):
                d = 0.0
                for j in range(n):
                    d += basis[q, j] * r[j]
                for j in range(n):
                    r[j] -= d * basis[q, j]
        rest = 0.0
        for j in range(n):
            rest += r[j] * r[j]
        rest = math.sqrt(rest)
        if norm == 0.0 or rest <= 1e-9 * norm or rank == n:
            continue
        for j in range(n):
            basis[rank, j] = r[j] / rest
        rank += 1
        keep[i] = True
    size = n + rank
    K = np.zeros((size, size))
    rhs = np.empty(size)
    sol = np.empty(size)
    for i in range(n):
        for j in range(n):
            K[i, j] = H[i, j]
        rhs[i] = -g[i]
    row = n
    kept_sign = np.empty(rank)
    for i in range(k):
        if not keep[i]:
            continue
        for j in range(n):
            K[row, j] = E[i, j]
            K[j, row] = E[i, j]
        rhs[row] = e[i]
        kept_sign[row - n] = sign[i]
        row += 1
    if not solve_in_place(K, rhs, sol):
        return SINGULAR, active
    for i in range(size):
        if not math.isfinite(sol[i]):
            return SINGULAR, active
    for i in range(rank):
        if kept_sign[i] * sol[n + i] < 0.0:  # a binding row that pulls
            return PULLS, active
    big = 0.0
    for j in range(n):
        big = max(big, abs(sol[j]))
    tol = feasibility * max(1.0, big)
    for i in range(p):
        ax = 0.0
        for j in range(n):
            ax += A[i, j] * sol[j]
        if abs(ax - b[i]) > tol * (1.0 + abs(b[i])):
            return INFEASIBLE, active
    for i in range(m):
        cx = 0.0
        for j in range(n):
            cx += C[i, j] * sol[j]
        if cx < lower[i] - tol * (1.0 + abs(lower[i])) or cx > upper[i] + tol * (1.0 + abs(upper[i])):
            return INFEASIBLE, active
    if has_box:
        for j in range(n):
            if sol[j] < box_lower[j] - tol or sol[j] > box_upper[j] + tol:
                return INFEASIBLE, active
    for j in range(n):
        x[j] = sol[j]
    return POLISHED, active
