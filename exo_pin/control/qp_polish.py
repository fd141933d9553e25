"""An exact, run-to-run deterministic solution from a solved proxsuite dense QP (a polish).

Beyond the paper. The controller's small QPs (the allocation's, :mod:`.allocation` and
:mod:`.contact_allocation`; the balancing reference's, :mod:`.balance`) are solved by
proxsuite's dense ProxQP, warm-started (DESIGN.md section 7). ProxQP returns the solution to
its tolerance, and not always the same one: measured, the walk's first balancing QP gives
6.483336851175199e-05 or ...225e-05 in fresh processes of the same inputs (about half of each;
with the AVX2 and the plain SSE2 build, warm-started or not), so the unilateral walk was not
reproducible bit for bit, and its bits grew in the closed loop (docs/walk.md,
"Reproducibility").

:func:`polish` takes ProxQP's answer as a starting active set only: the inequality rows (and
box bounds) whose multipliers say they bind are held at their bounds, and the equality problem
they define is solved exactly,

    [H  E^T] [x     ]   [-g]
    [E  0  ] [lambda] = [ e]          E: the equality rows and the held rows, e their values,

by Gaussian elimination with partial pivoting, in one compiled call
(:mod:`exo_pin._kernels.polish`; :func:`polish_reference` is the same in numpy, with LAPACK's
LU). Held rows that depend on earlier ones (a friction cone's apex: three rows through one
point in two unknowns) are left out, in order. The set is then refined, one row at a time: a
held row that pulls (its multiplier of the wrong sign) is freed, a free row the point violates
(by more than :data:`FEASIBILITY`) is held, until the point is feasible and every held row
pushes: the exact optimum's active set, whatever ProxQP's last bits (and its iteration count)
were. Two answers of ProxQP that differ slightly therefore give the same polished x, bit for
bit, and that x solves the QP to round-off instead of to the solver's tolerance. If the
refinement does not settle (4 (m + n) + 8 steps) or the system is singular, it starts again
from no held rows; if that fails too, ProxQP's own x is returned (a copy;
:attr:`PolishedSolution.polished` False). This is the polish of OSQP (Stellato et
al. 2020, section 4.2) on a dense problem, with the active-set refinement added.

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
#: row as binding in the starting set; the refinement corrects a row marked wrongly.
ACTIVE_MULTIPLIER = 1e-9
#: The polished x must meet every row to within this (relative to the row's scale).
FEASIBILITY = 1e-9


class PolishedSolution(NamedTuple):
    """What :func:`polish` returns.

    Attributes:
        x: the solution (n,): the polished one, or ProxQP's when the polish was refused.
        polished: whether ``x`` is the polished point.
        active: the number of inequality rows and box bounds held at a bound (0 when refused).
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
    q = _problem_arrays(results, H, g, A, b, C, lower, upper, box_lower, box_upper)
    x = np.empty(q.x_raw.size)
    status, active = _polish_kernel(
        q.H, q.g, q.A, q.b, q.C, q.lower, q.upper, q.has_box, q.box_lower, q.box_upper, q.x_raw, q.z,
        ACTIVE_MULTIPLIER, FEASIBILITY, x,
    )  # fmt: skip
    if status != 0:  # ProxQP's own answer, copied (its array is the solver's, reused next solve)
        return PolishedSolution(q.x_raw.copy(), False, int(active))
    return PolishedSolution(x, True, int(active))


class _Arrays(NamedTuple):
    """A QP's data as contiguous float64 arrays, absent rows as (0, n) and (0,) arrays."""

    x_raw: np.ndarray
    z: np.ndarray
    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    has_box: bool
    box_lower: np.ndarray
    box_upper: np.ndarray


def _problem_arrays(results, H, g, A, b, C, lower, upper, box_lower, box_upper) -> _Arrays:
    """The arguments of :func:`polish` as :class:`_Arrays` (no copy of an array that already is one)."""
    x_raw = _f64(results.x)
    n = x_raw.size
    empty_rows, empty = _empty(n)
    A, b = (
        (empty_rows, empty) if A is None or not np.size(A) else (_f64(A).reshape(-1, n), _f64(b).reshape(-1))
    )
    if C is None or not np.size(C):
        C, lower, upper = empty_rows, empty, empty
    else:
        C, lower, upper = _f64(C).reshape(-1, n), _f64(lower), _f64(upper)
    has_box = box_lower is not None
    box_lower, box_upper = (_f64(box_lower), _f64(box_upper)) if has_box else (empty, empty)
    return _Arrays(
        x_raw, _f64(results.z), _f64(H), _f64(g), A, b, C, lower, upper, has_box, box_lower, box_upper
    )


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


_EMPTY: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _empty(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A (0, n) and a (0,) array (the kernel's "no rows"), made once per n."""
    out = _EMPTY.get(n)
    if out is None:
        out = _EMPTY[n] = (np.zeros((0, n)), np.zeros(0))
    return out


def polish_reference(results, *problem: np.ndarray | None) -> PolishedSolution:
    """The numpy reference of :func:`polish`: the same arguments (``problem``: H, g, A, b, C,
    lower, upper, box_lower, box_upper), steps and result, with LAPACK's LU
    (``numpy.linalg.solve``) for the KKT system."""
    q = _problem_arrays(results, *problem, *(None,) * (9 - len(problem)))
    n = q.x_raw.size
    x_raw, z, H, g, A, b = q.x_raw, q.z, q.H, q.g, q.A, q.b
    R = np.vstack([q.C, np.eye(n)]) if q.has_box else q.C
    lo = np.concatenate([q.lower, q.box_lower])
    up = np.concatenate([q.upper, q.box_upper])
    rows = R.shape[0]
    scale = max(1.0, float(np.abs(g).max(initial=0.0)), float(np.abs(H @ x_raw).max(initial=0.0)))
    threshold = ACTIVE_MULTIPLIER * scale
    start = np.where(z[:rows] > threshold, 1.0, np.where(z[:rows] < -threshold, -1.0, 0.0))
    for state in (start, np.zeros(rows)):  # from ProxQP's active set, then (if that fails) from none
        x = _refine(H, g, A, b, R, lo, up, state, scale)
        if x is not None:
            return PolishedSolution(x, True, int(np.count_nonzero(state)))
    return PolishedSolution(x_raw.copy(), False, 0)


def _refine(H, g, A, b, R, lo, up, state, scale) -> np.ndarray | None:
    """The refinement of :func:`polish_reference` from the held rows ``state`` (updated in
    place): the polished x, or None when it does not settle."""
    n, rows = H.shape[0], R.shape[0]
    for _ in range(4 * rows + 8):
        held = np.flatnonzero(state)
        values = np.where(state[held] > 0.0, up[held], lo[held])
        if not np.isfinite(values).all() or (np.abs(values) >= 1e19).any():
            return None
        E = np.vstack([A, R[held]])
        e = np.concatenate([b, values])
        which = np.concatenate([np.full(A.shape[0], -1), held])
        keep = _independent_rows(E)  # e.g. a friction cone's apex: three held rows in two unknowns
        E, e, which = E[keep], e[keep], which[keep]
        k = E.shape[0]
        K = np.zeros((n + k, n + k))
        K[:n, :n], K[:n, n:], K[n:, :n] = H, E.T, E
        try:
            sol = np.linalg.solve(K, np.concatenate([-g, e]))
        except np.linalg.LinAlgError:
            return None
        if not np.isfinite(sol).all():
            return None
        x, lam = sol[:n], sol[n:]
        pull = np.array([state[i] * lam[t] if i >= 0 else np.inf for t, i in enumerate(which)])
        if pull.size and pull.min() < -1e-12 * scale:  # a held row that pulls: free the worst
            state[which[int(np.argmin(pull))]] = 0.0
            continue
        tol = FEASIBILITY * max(1.0, float(np.abs(x).max(initial=0.0)))
        Rx = R @ x
        target = np.where(state > 0.0, up, lo)
        off = np.flatnonzero((state != 0.0) & (np.abs(Rx - target) > tol * (1.0 + np.abs(target))))
        if off.size:  # a held row left out as dependent misses its bound: free it
            state[off[0]] = 0.0
            continue
        below = np.where(state == 0.0, (lo - Rx) - tol * (1.0 + np.abs(lo)), -np.inf)
        above = np.where(state == 0.0, (Rx - up) - tol * (1.0 + np.abs(up)), -np.inf)
        worst = np.maximum(below, above)
        if rows and worst.max() > 0.0:  # a free row the point violates: hold the worst
            i = int(np.argmax(worst))
            state[i] = -1.0 if below[i] >= above[i] else 1.0
            continue
        if (np.abs(A @ x - b) > tol * (1.0 + np.abs(b))).any():
            return None
        return x
    return None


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
