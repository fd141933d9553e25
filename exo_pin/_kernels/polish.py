"""The QP polish's arithmetic (:func:`exo_pin.control.qp_polish.polish`): ProxQP's active set,
refined to the exact optimum's, its independent rows, and the KKT solve on them, in one
compiled call.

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
POLISHED, UNBOUNDED_ROW, SINGULAR, NOT_CONVERGED, INFEASIBLE = 0, 1, 2, 3, 4


@entry(refcounts=True)
def polish_active_set(
    H, g, A, b, C, lower, upper, has_box, box_lower, box_upper, x_raw, z, active_multiplier, feasibility, x
):
    """The polish (module docstring) of ProxQP's x_raw (n,) and z: H (n, n), g (n,), A (p, n),
    b (p,), C (m, n), lower and upper (m,), the box (n,) when ``has_box`` (z (m + n,), else
    (m,)). Writes the polished point to x (n,) and returns (status, the number of rows held at
    a bound; 0 when refused)."""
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
    rows = m + (n if has_box else 0)
    R = np.zeros((rows, n))  # every inequality row, the box's as unit rows
    lo = np.empty(rows)
    up = np.empty(rows)
    for i in range(m):
        for j in range(n):
            R[i, j] = C[i, j]
        lo[i], up[i] = lower[i], upper[i]
    for j in range(rows - m):
        R[m + j, j] = 1.0
        lo[m + j], up[m + j] = box_lower[j], box_upper[j]
    state = np.zeros(rows)  # +1 held at its upper bound, -1 at its lower, 0 free
    E = np.empty((p + rows, n))
    e = np.empty(p + rows)
    which = np.empty(p + rows, dtype=np.int64)  # the inequality row of each E row (-1: equality)
    basis = np.empty((n, n))
    r = np.empty(n)
    K = np.empty((2 * n, 2 * n))
    rhs = np.empty(2 * n)
    sol = np.empty(2 * n)
    kept = np.empty(n, dtype=np.int64)
    status = NOT_CONVERGED
    for attempt in range(2):  # from ProxQP's active set, then (if that does not settle) from none
        for i in range(rows):
            state[i] = 0.0
            if attempt == 0 and z[i] > threshold:
                state[i] = 1.0
            elif attempt == 0 and z[i] < -threshold:
                state[i] = -1.0
        status = NOT_CONVERGED
        for _step in range(4 * rows + 8):
            # the equality rows and the held rows, in order; those in the span of earlier ones left out
            k = 0
            for i in range(p):
                for j in range(n):
                    E[k, j] = A[i, j]
                e[k] = b[i]
                which[k] = -1
                k += 1
            for i in range(rows):
                if state[i] == 0.0:
                    continue
                value = up[i] if state[i] > 0.0 else lo[i]
                if not math.isfinite(value) or abs(value) >= 1e19:
                    status = UNBOUNDED_ROW
                    break
                for j in range(n):
                    E[k, j] = R[i, j]
                e[k] = value
                which[k] = i
                k += 1
            if status != NOT_CONVERGED:
                break
            rank = 0
            for i in range(k):
                norm = 0.0
                for j in range(n):
                    r[j] = E[i, j]
                    norm += r[j] * r[j]
                norm = math.sqrt(norm)
                if rank < n:
                    for _ in range(2):  # modified Gram-Schmidt, twice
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
                if norm == 0.0 or rank == n or rest <= 1e-9 * norm:
                    continue
                for j in range(n):
                    basis[rank, j] = r[j] / rest
                kept[rank] = i
                rank += 1
            size = n + rank
            for i in range(size):
                for j in range(size):
                    K[i, j] = 0.0
            for i in range(n):
                for j in range(n):
                    K[i, j] = H[i, j]
                rhs[i] = -g[i]
            for t in range(rank):
                i = kept[t]
                for j in range(n):
                    K[n + t, j] = E[i, j]
                    K[j, n + t] = E[i, j]
                rhs[n + t] = e[i]
            if not solve_in_place(K[:size, :size], rhs[:size], sol[:size]):
                status = SINGULAR
                break
            for i in range(size):
                if not math.isfinite(sol[i]):
                    status = SINGULAR
            if status != NOT_CONVERGED:
                break
            # a held row that pulls (its multiplier of the wrong sign): free the worst one
            worst, worst_value = -1, -1e-12 * scale
            for t in range(rank):
                i = which[kept[t]]
                if i >= 0 and state[i] * sol[n + t] < worst_value:
                    worst, worst_value = i, state[i] * sol[n + t]
            if worst >= 0:
                state[worst] = 0.0
                continue
            # a free row the point violates: hold the worst one at the bound it passes
            big = 1.0
            for j in range(n):
                big = max(big, abs(sol[j]))
            tol = feasibility * big
            worst, worst_value, worst_side = -1, 0.0, 0.0
            for i in range(rows):
                rx = 0.0
                for j in range(n):
                    rx += R[i, j] * sol[j]
                if state[i] != 0.0:  # a held row left out as dependent must meet its bound too
                    value = up[i] if state[i] > 0.0 else lo[i]
                    if abs(rx - value) > tol * (1.0 + abs(value)):
                        worst, worst_value, worst_side = i, math.inf, 0.0
                        break
                    continue
                below = (lo[i] - rx) - tol * (1.0 + abs(lo[i]))
                above = (rx - up[i]) - tol * (1.0 + abs(up[i]))
                if below > worst_value:
                    worst, worst_value, worst_side = i, below, -1.0
                if above > worst_value:
                    worst, worst_value, worst_side = i, above, 1.0
            if worst >= 0:  # hold it at the bound it passes (free an inconsistent held row)
                state[worst] = worst_side
                continue
            for i in range(p):  # the equality rows (one dropped as dependent must still hold)
                ax = 0.0
                for j in range(n):
                    ax += A[i, j] * sol[j]
                if abs(ax - b[i]) > tol * (1.0 + abs(b[i])):
                    status = INFEASIBLE
            if status != NOT_CONVERGED:
                break
            for j in range(n):
                x[j] = sol[j]
            held = 0
            for i in range(rows):
                held += state[i] != 0.0
            return POLISHED, held
    return status, 0
