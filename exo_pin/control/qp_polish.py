"""An exact, run-to-run deterministic solution from a solved proxsuite dense QP (a polish).

Beyond the paper. The controller's small QPs (the allocation's, :mod:`.allocation` and
:mod:`.contact_allocation`; the balancing reference's, :mod:`.balance`) are solved by
proxsuite's dense ProxQP, warm-started (DESIGN.md section 7). ProxQP returns the solution to
its tolerance, and not always the same one: measured, the walk's first balancing QP gives
6.483336851175199e-05 or ...225e-05 in fresh processes of the same inputs (about half of each;
with the AVX2 and the plain SSE2 build, warm-started or not), so the unilateral walk was not
reproducible bit for bit, and its bits grew in the closed loop (docs/walk.md,
"Reproducibility").

:func:`polish` takes ProxQP's answer as an active set only and solves the equality problem it
defines exactly: with the inequality rows (and box bounds) whose multipliers say they bind,
held at their bounds,

    [H  E^T] [x     ]   [-g]
    [E  0  ] [lambda] = [ e]          E: the equality rows and the binding rows, e their values,

by Gaussian elimination with partial pivoting, in one compiled call
(:mod:`exo_pin._kernels.polish`; :func:`polish_reference` is the same in numpy, with LAPACK's
LU). Binding rows that depend on earlier ones (a friction cone's apex: three rows through one
point in two unknowns) are left out, in order. The active set is a discrete function of
ProxQP's answer, so two answers 1e-15 apart give the same set and the same polished x, bit for
bit, and that x solves the QP to round-off instead of to the solver's tolerance. The polished
point is kept only when it is feasible (every row within :data:`FEASIBILITY` of its bounds) and
its binding rows' multipliers have the right sign (a constraint that pushes, not pulls);
otherwise ProxQP's own x is returned (:attr:`PolishedSolution.polished` False). This is the polish of OSQP
(Stellato et al. 2020, section 4.2) on a dense problem.

Conventions (ProxQP's): ``min 1/2 x'Hx + g'x`` s.t. ``A x = b``, ``l <= C x <= u`` and, with a
box, ``l_box <= x <= u_box``; the inequality multipliers ``z`` (ProxQP's ``results.z``: the
rows' then, with a box, the box's) are positive at an upper bound and negative at a lower
bound, and ``H x + g + A'y + C'z_rows + z_box = 0``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._kernels.polish import polish_active_set as _polish_kernel

__all__ = ["PolishedSolution", "polish", "polish_reference"]

#: A multiplier of magnitude above this (relative to the problem's gradient scale) marks its
#: row as binding. The choice does not matter for determinism (any fixed threshold is a
#: discrete decision), only for which degenerate rows are held.
ACTIVE_MULTIPLIER = 1e-9
#: The polished x must meet every row to within this (relative to the row's scale).
FEASIBILITY = 1e-9


class PolishedSolution(NamedTuple):
    """What :func:`polish` returns.

    Attributes:
        x: the solution (n,): the polished one, or ProxQP's when the polish was refused.
        polished: whether ``x`` is the polished point.
        active: the number of inequality rows and box bounds held at a bound.
    """

    x: np.ndarray
    polished: bool
    active: int


def polish(
    results,
    H: np.ndarray,
    g: np.ndarray,
    A: np.ndarray | None = None,
    b: np.ndarray | None = None,
    C: np.ndarray | None = None,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    box_lower: np.ndarray | None = None,
    box_upper: np.ndarray | None = None,
) -> PolishedSolution:
    """The exact solution of a dense QP on ProxQP's active set (module docstring); one compiled
    call (:func:`exo_pin._kernels.polish.polish_active_set`; :func:`polish_reference` is its
    numpy reference).

    Args:
        results: the solved problem's ``qp.results`` (``x`` (n,), ``z`` (m,) or (m + n,) with a box).
        H: (n, n), positive definite on the equality rows' null space; g: (n,).
        A, b: the equality rows (p, n) and values (p,), or None.
        C, lower, upper: the inequality rows (m, n) and bounds (m,) (+-1e20 or inf: none), or None.
        box_lower, box_upper: the box (n,), or None.
    Returns:
        :class:`PolishedSolution`.
    """
    x_raw = _f64(results.x)
    n = x_raw.size
    empty_rows, empty = _empty(n)
    A, b = (empty_rows, empty) if A is None or not np.size(A) else (_f64(A).reshape(-1, n), _f64(b))
    if C is None or not np.size(C):
        C, lower, upper = empty_rows, empty, empty
    else:
        C, lower, upper = _f64(C).reshape(-1, n), _f64(lower), _f64(upper)
    has_box = box_lower is not None
    box_lower, box_upper = (_f64(box_lower), _f64(box_upper)) if has_box else (empty, empty)
    x = np.empty(n)
    status, active = _polish_kernel(
        _f64(H), _f64(g), A, b, C, lower, upper, has_box, box_lower, box_upper, x_raw, _f64(results.z),
        ACTIVE_MULTIPLIER, FEASIBILITY, x,
    )  # fmt: skip
    if status != 0:  # ProxQP's own answer, copied (its array is the solver's, reused next solve)
        return PolishedSolution(x_raw.copy(), False, int(active))
    return PolishedSolution(x, True, int(active))


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


_EMPTY: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _empty(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A (0, n) and a (0,) array (the kernel's "no rows"), made once per n."""
    out = _EMPTY.get(n)
    if out is None:
        out = _EMPTY[n] = (np.zeros((0, n)), np.zeros(0))
    return out


def polish_reference(
    results,
    H: np.ndarray,
    g: np.ndarray,
    A: np.ndarray | None = None,
    b: np.ndarray | None = None,
    C: np.ndarray | None = None,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    box_lower: np.ndarray | None = None,
    box_upper: np.ndarray | None = None,
) -> PolishedSolution:
    """The numpy reference of :func:`polish`: the same arguments and result, with LAPACK's LU
    (``numpy.linalg.solve``) for the KKT system."""
    x_raw = np.asarray(results.x, dtype=float)
    n = x_raw.size
    z = np.asarray(results.z, dtype=float)
    rows, values = [], []
    if A is not None and np.size(A):
        rows.append(np.asarray(A, dtype=float).reshape(-1, n))
        values.append(np.asarray(b, dtype=float).reshape(-1))
    p = sum(r.shape[0] for r in rows)
    g = np.asarray(g, dtype=float)
    scale = max(1.0, float(np.abs(g).max(initial=0.0)), float(np.abs(H @ x_raw).max(initial=0.0)))
    threshold = ACTIVE_MULTIPLIER * scale
    signs: list[float] = []
    m = 0
    if C is not None and np.size(C):
        C = np.asarray(C, dtype=float).reshape(-1, n)
        m = C.shape[0]
    bounds = [] if not m else [(C[i], z[i], lower[i], upper[i]) for i in range(m)]
    if box_lower is not None:
        eye = np.eye(n)
        bounds += [(eye[j], z[m + j], box_lower[j], box_upper[j]) for j in range(n)]
    for row, zi, lo_i, up_i in bounds:  # rows and box bounds in order, each held at the bound it binds
        if zi > threshold:
            rows.append(row[None])
            values.append(np.array([float(up_i)]))
            signs.append(1.0)
        elif zi < -threshold:
            rows.append(row[None])
            values.append(np.array([float(lo_i)]))
            signs.append(-1.0)
    active = len(signs)
    E = np.vstack(rows) if rows else np.zeros((0, n))
    e = np.concatenate(values) if values else np.zeros(0)
    keep = _independent_rows(E)  # e.g. a friction cone's apex: three binding rows in two unknowns
    if not keep.all():
        E, e = E[keep], e[keep]
        signs = [sign for sign, kept in zip(signs, keep[p:], strict=True) if kept]
        p = int(keep[:p].sum())
    k = E.shape[0]
    if k > n or not np.isfinite(e).all() or (np.abs(e) >= 1e19).any():
        return PolishedSolution(x_raw, False, active)
    K = np.zeros((n + k, n + k))
    K[:n, :n] = H
    K[:n, n:] = E.T
    K[n:, :n] = E
    rhs = np.concatenate([-g, e])
    try:
        sol = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:  # dependent binding rows: keep ProxQP's answer
        return PolishedSolution(x_raw, False, active)
    x = sol[:n]
    if not np.isfinite(sol).all():
        return PolishedSolution(x_raw, False, active)
    if active and (np.asarray(signs) * sol[n + p :] < 0.0).any():  # a binding row that pulls
        return PolishedSolution(x_raw, False, active)
    if not _feasible(x, A, b, C, lower, upper, box_lower, box_upper):
        return PolishedSolution(x_raw, False, active)
    return PolishedSolution(x, True, active)


def _independent_rows(E: np.ndarray) -> np.ndarray:
    """Which rows of E (k, n) to keep, in order, so that the kept ones are linearly independent
    (a row is dropped when it lies in the span of the rows kept before it, to 1e-9 of its norm;
    Gram-Schmidt twice). A fixed order and an exact dependence make this a deterministic choice."""
    keep = np.ones(E.shape[0], dtype=bool)
    basis: list[np.ndarray] = []
    for i, row in enumerate(E):
        norm = float(np.linalg.norm(row))
        r = row.copy()
        for _ in range(2):
            for q in basis:
                r -= (q @ r) * q
        rest = float(np.linalg.norm(r))
        if norm == 0.0 or rest <= 1e-9 * norm:
            keep[i] = False
        else:
            basis.append(r / rest)
    return keep


def _feasible(x, A, b, C, lower, upper, box_lower, box_upper) -> bool:
    """Whether x meets every row within :data:`FEASIBILITY` of its scale."""
    tol = FEASIBILITY * max(1.0, float(np.abs(x).max(initial=0.0)))
    if A is not None and np.size(A):
        A = np.asarray(A, dtype=float).reshape(-1, x.size)
        if (np.abs(A @ x - np.asarray(b, dtype=float)) > tol * (1.0 + np.abs(b))).any():
            return False
    if C is not None and np.size(C):
        Cx = np.asarray(C, dtype=float).reshape(-1, x.size) @ x
        if (Cx < np.asarray(lower, dtype=float) - tol * (1.0 + np.abs(lower))).any():
            return False
        if (Cx > np.asarray(upper, dtype=float) + tol * (1.0 + np.abs(upper))).any():
            return False
    if box_lower is not None:
        if (x < np.asarray(box_lower, dtype=float) - tol).any() or (
            x > np.asarray(box_upper, dtype=float) + tol
        ).any():
            return False
    return True
