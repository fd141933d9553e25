"""The QP polish (exo_pin.control.qp_polish): exact against an independent enumeration of
active sets, degenerate rows, refusals, and the same bits in fresh processes where ProxQP's
own answer differs."""

from __future__ import annotations

import itertools
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from proxsuite import proxqp

from exo_pin.control.qp_polish import PolishedSolution, polish, polish_reference


def _proxqp(H, g, A, b, C, lo, hi, box=None, eps=1e-6):
    n = H.shape[0]
    n_eq = 0 if A is None else A.shape[0]
    n_in = 0 if C is None else C.shape[0]
    qp = proxqp.dense.QP(n, n_eq, n_in, box is not None)
    qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.verbose = eps, 0.0, False
    if box is None:
        qp.init(H, g, A, b, C, lo, hi)
    else:
        qp.init(H, g, A, b, C, lo, hi, box[0], box[1])
    qp.solve()
    assert qp.results.info.status == proxqp.PROXQP_SOLVED
    return qp.results


def _enumerated_optimum(H, g, A, b, C, lo, hi):
    """The QP's optimum by enumerating every active set (an independent computation): the
    feasible KKT point with multipliers of the right signs; unique for H positive definite."""
    n = H.shape[0]
    rows = [(C[i], lo[i], -1.0) for i in range(C.shape[0]) if lo[i] > -1e19]
    rows += [(C[i], hi[i], 1.0) for i in range(C.shape[0]) if hi[i] < 1e19]
    best = None
    for k in range(len(rows) + 1):
        for subset in itertools.combinations(range(len(rows)), k):
            E = np.vstack([A] + [rows[j][0][None] for j in subset])
            e = np.concatenate([b, [rows[j][1] for j in subset]])
            K = np.block([[H, E.T], [E, np.zeros((E.shape[0], E.shape[0]))]])
            try:
                sol = np.linalg.solve(K, np.concatenate([-g, e]))
            except np.linalg.LinAlgError:
                continue
            x, lam = sol[:n], sol[n + A.shape[0] :]
            if any(rows[j][2] * lam[i] < -1e-12 for i, j in enumerate(subset)):
                continue
            Cx = C @ x
            if (Cx < lo - 1e-10).any() or (Cx > hi + 1e-10).any():
                continue
            f = 0.5 * x @ H @ x + g @ x
            if best is None or f < best[0] - 1e-12:
                best = (f, x)
    return best[1]


def _random_qp(seed: int):
    """A strictly convex QP with 4 unknowns, 1 equality row and 6 two-sided rows around a
    feasible point (about half of the rows bind): (H, g, A, b, C, lower, upper)."""
    rng = np.random.default_rng(seed)
    n = 4
    M = rng.standard_normal((n, n))
    H = M @ M.T + 0.5 * np.eye(n)
    g = 3.0 * rng.standard_normal(n)
    x0 = 0.5 * rng.standard_normal(n)  # a feasible point
    A = rng.standard_normal((1, n))
    C = rng.standard_normal((6, n))
    lo = C @ x0 - 0.3 * np.abs(rng.standard_normal(6))
    hi = C @ x0 + 0.3 * np.abs(rng.standard_normal(6))
    return H, g, A, A @ x0, C, lo, hi


@pytest.mark.parametrize("seed", range(12))
def test_the_polish_is_the_exact_optimum_of_an_enumeration_of_active_sets(seed):
    """Random strictly convex QPs (4 unknowns, 1 equality, 6 two-sided rows, about half of them
    binding): ProxQP solved to 1e-6; the polish equals the enumerated optimum to 1e-12, where
    ProxQP's own answer is 1e-8..1e-6 off."""
    H, g, A, b, C, lo, hi = _random_qp(seed)
    res = _proxqp(H, g, A, b, C, lo, hi)
    out = polish(res, H, g, A, b, C, lo, hi)
    exact = _enumerated_optimum(H, g, A, b, C, lo, hi)
    assert out.polished, f"seed {seed}: the polish was refused (active {out.active})"
    err = float(np.abs(out.x - exact).max())
    raw = float(np.abs(np.asarray(res.x) - exact).max())
    assert err <= 1e-12 * max(1.0, float(np.abs(exact).max())), (
        f"seed {seed}: polished x {out.x} is {err:.2e} from the enumerated optimum {exact} "
        f"(ProxQP's own x is {raw:.2e} off)"
    )


def test_a_box_bound_and_a_row_bound_are_held_exactly():
    """min (x0 - 2)^2 + (x1 + 2)^2 s.t. x0 <= 1 (a row), -1.5 <= x <= 1.5 (the box): the
    optimum is (1, -1.5) exactly; ProxQP at 1e-6 returns it to ~1e-6."""
    H, g = 2.0 * np.eye(2), np.array([-4.0, 4.0])
    C, lo, hi = np.array([[1.0, 0.0]]), np.array([-1e20]), np.array([1.0])
    box = (-1.5 * np.ones(2), 1.5 * np.ones(2))
    res = _proxqp(H, g, None, None, C, lo, hi, box=box)
    out = polish(res, H, g, None, None, C, lo, hi, *box)
    assert out.polished and out.active == 2
    assert out.x.tolist() == [1.0, -1.5], f"polished x {out.x.tolist()}, expected exactly [1, -1.5]"


def test_a_friction_cone_apex_with_three_binding_rows_in_two_unknowns():
    """A point's force (f_t, f_n) with f_n >= 0 and |f_t| <= mu f_n, pulled below the ground:
    the optimum is the apex (0, 0), where three rows bind in two unknowns (dependent rows, the
    walk's balancing QP at a point that leaves the ground). The polish keeps two of them and
    lands on the apex, to round-off (ProxQP at 1e-9: to its tolerance)."""
    mu = 0.6
    H = np.diag([2.0, 2.0])
    g = np.array([-0.1, 4.0])  # unconstrained optimum (0.05, -2): below the ground
    C = np.array([[0.0, 1.0], [1.0, -mu], [-1.0, -mu]])
    lo = np.array([0.0, -1e20, -1e20])
    hi = np.array([1e20, 0.0, 0.0])
    res = _proxqp(H, g, None, None, C, lo, hi, eps=1e-9)
    out = polish(res, H, g, None, None, C, lo, hi)
    assert out.polished, f"refused at the apex (active {out.active}, ProxQP z {np.asarray(res.z)})"
    assert np.abs(out.x).max() <= 1e-15, f"polished x {out.x}, expected the apex (0, 0) to round-off"


class _Results:
    def __init__(self, x, z):
        self.x, self.z = np.asarray(x, dtype=float), np.asarray(z, dtype=float)


def test_a_row_wrongly_marked_binding_is_freed():
    """A multiplier that says a row binds where the optimum is inside it: the point held on it
    would pull on the row, so the refinement frees it and lands on the true optimum."""
    H, g = 2.0 * np.eye(2), np.array([-1.0, 0.0])  # optimum (0.5, 0), inside x0 <= 1
    C, lo, hi = np.array([[1.0, 0.0]]), np.array([-1e20]), np.array([1.0])
    wrong = _Results([0.9, 0.0], [3.0])  # claims x0 <= 1 binds
    out = polish(wrong, H, g, None, None, C, lo, hi)
    ref = polish_reference(wrong, H, g, None, None, C, lo, hi)
    assert isinstance(out, PolishedSolution)
    assert out.polished and out.active == 0 and out.x.tolist() == [0.5, 0.0], out
    assert ref.polished and ref.x.tolist() == [0.5, 0.0], ref


def test_a_binding_row_the_solver_missed_is_held():
    """An active set that misses a row the optimum needs: the point violates it, so the
    refinement holds it at the bound it passes."""
    H, g = 2.0 * np.eye(2), np.array([-4.0, -4.0])  # unconstrained optimum (2, 2)
    C = np.array([[1.0, 0.0], [0.0, 1.0]])
    lo, hi = np.full(2, -1e20), np.ones(2)
    missed = _Results([1.0, 1.1], [2.0, 0.0])  # only x0 <= 1 marked binding
    out = polish(missed, H, g, None, None, C, lo, hi)
    assert out.polished and out.active == 2 and out.x.tolist() == [1.0, 1.0], out


def test_a_row_held_at_an_infinite_bound_is_dropped_and_the_optimum_found_from_no_rows():
    """A multiplier that holds a row at a bound that is not there (-1e20: none): that start is
    discarded and the refinement from no held rows finds the optimum."""
    H, g = 2.0 * np.eye(2), np.array([-1.0, 0.0])
    C, lo, hi = np.array([[1.0, 0.0]]), np.array([-1e20]), np.array([1.0])
    odd = _Results([0.4, 0.0], [-3.0])  # "binds at its lower bound", which is -1e20
    out = polish(odd, H, g, None, None, C, lo, hi)
    assert out.polished and out.x.tolist() == [0.5, 0.0], out


def test_a_singular_problem_is_refused_and_the_solvers_answer_kept():
    """H singular with no row to fix the free direction: no KKT solve, so refused, and the
    solver's x returned unchanged, as a copy."""
    H, g = np.zeros((2, 2)), np.array([1.0, 0.0])
    raw = _Results([0.3, -0.2], np.zeros(0))
    out = polish(raw, H, g)
    ref = polish_reference(raw, H, g)
    assert not out.polished and out.x.tolist() == [0.3, -0.2] and out.x is not raw.x, out
    assert not ref.polished and ref.x.tolist() == [0.3, -0.2], ref


def test_the_polish_does_not_depend_on_the_solvers_last_digits():
    """The random QPs of the enumeration test, ProxQP's x and multipliers perturbed by 1e-6
    relative and by 1e-10 of the gradient scale absolute (far more than the last bits that
    differ between processes; the absolute part marks some free rows as binding, which the
    refinement frees): the polished x is the same, bit for bit."""
    rng = np.random.default_rng(7)
    for seed in range(12):
        H, g, A, b, C, lo, hi = _random_qp(seed)
        n = g.size
        res = _proxqp(H, g, A, b, C, lo, hi)
        base = polish(res, H, g, A, b, C, lo, hi)
        z = np.asarray(res.z)
        scale = max(1.0, float(np.abs(g).max()))
        for _ in range(20):
            noisy = _Results(
                np.asarray(res.x) * (1.0 + 1e-6 * rng.standard_normal(n)),
                z * (1.0 + 1e-6 * rng.standard_normal(z.size)) + 1e-10 * scale * rng.standard_normal(z.size),
            )
            out = polish(noisy, H, g, A, b, C, lo, hi)
            assert out.polished and np.array_equal(out.x, base.x), (
                f"seed {seed}: perturbed answer polished to {out.x}, unperturbed to {base.x}"
            )


#: The walk's first balancing QP (exo-pin walk --steps 1, t = 0): ProxQP's answer to it
#: differed in the last bits between fresh processes (6.483336851175199e-05 or ...225e-05).
_WALK_QP = textwrap.dedent(
    """
    import numpy as np
    from proxsuite import proxqp
    from exo_pin.control.qp_polish import polish
    A = np.array([[1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0],
                  [0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0],
                  [0.0, -0.06, 0.0, 0.21, 5.551115123125783e-17, 0.29, 5.551115123125783e-17,
                   0.5599999999999999, -1.2390845739774994]])
    b = np.array([-1.4210854715202004e-14, 1049.67, 252.19338515872576])
    n, mu, margin, fmax = 4, 0.6, 80.0, 80.0
    nz = 2 * n + 1
    H = np.diag(2.0 * np.r_[np.full(nz - 1, 1e-6), 1.0])
    g = np.zeros(nz)
    C = np.zeros((3 * n + 1, nz)); lo = np.full(3 * n + 1, -1e20); hi = np.full(3 * n + 1, 1e20)
    for i in range(n):
        C[3 * i, 2 * i + 1] = 1.0; lo[3 * i] = margin
        C[3 * i + 1, 2 * i], C[3 * i + 1, 2 * i + 1] = 1.0, -mu; hi[3 * i + 1] = 0.0
        C[3 * i + 2, 2 * i], C[3 * i + 2, 2 * i + 1] = -1.0, -mu; hi[3 * i + 2] = 0.0
    C[-1, -1] = 1.0; lo[-1], hi[-1] = -fmax, fmax
    qp = proxqp.dense.QP(nz, 3, 3 * n + 1)
    qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.max_iter = 1e-7, 0.0, 200
    qp.settings.verbose = False
    qp.init(H, g, A, b, C, lo, hi)
    qp.solve()
    out = polish(qp.results, H, g, A, b, C, lo, hi)
    print(repr(float(qp.results.x[-1])), repr(float(out.x[-1])), out.polished)
    """
)


def test_the_polish_gives_the_same_bits_in_fresh_processes():
    """The walk's first balancing QP in 8 fresh processes: the polished answer is one number
    (ProxQP's own took two values, about half the time each, when this was measured), and it
    agrees with ProxQP's to ProxQP's tolerance (1e-7)."""
    answers = []
    for _ in range(8):
        run = subprocess.run([sys.executable, "-c", _WALK_QP], capture_output=True, text=True, check=True)
        raw, polished, ok = run.stdout.split()
        answers.append((float(raw), float(polished), ok == "True"))
    polished = {a[1] for a in answers}
    raws = {a[0] for a in answers}
    assert all(a[2] for a in answers), f"the polish was refused in some processes: {answers}"
    assert len(polished) == 1, (
        f"polished answers differ between processes: {sorted(polished)} (ProxQP's: {sorted(raws)})"
    )
    assert abs(next(iter(polished)) - answers[0][0]) <= 1e-7, answers


@pytest.mark.parametrize("seed", range(8))
def test_the_kernel_matches_the_numpy_reference(seed):
    """The compiled polish (exo_pin._kernels.polish, Gaussian elimination) against its numpy
    reference (LAPACK's LU) on random QPs with equality rows, two-sided rows and a box: the
    same decision and the same x to 1e-13."""
    rng = np.random.default_rng(100 + seed)
    n = 5
    M = rng.standard_normal((n, n))
    H = M @ M.T + 0.2 * np.eye(n)
    g = 3.0 * rng.standard_normal(n)
    x0 = np.clip(0.3 * rng.standard_normal(n), -0.5, 0.5)  # inside the box
    A = rng.standard_normal((2, n))
    b = A @ x0
    C = rng.standard_normal((4, n))
    lo = C @ x0 - 0.2 * np.abs(rng.standard_normal(4))
    hi = C @ x0 + 0.2 * np.abs(rng.standard_normal(4))
    box = (-0.6 * np.ones(n), 0.6 * np.ones(n))
    res = _proxqp(H, g, A, b, C, lo, hi, box=box)
    fast = polish(res, H, g, A, b, C, lo, hi, *box)
    ref = polish_reference(res, H, g, A, b, C, lo, hi, *box)
    assert fast.polished and ref.polished, f"seed {seed}: refused (kernel {fast}, reference {ref})"
    err = float(np.abs(fast.x - ref.x).max())
    assert err <= 1e-13, f"seed {seed}: kernel {fast.x} vs reference {ref.x} ({err:.1e})"
