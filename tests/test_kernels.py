"""The compiled kernels' map (exo_pin._kernels.KERNELS) and the kernels' dense linear algebra.

The map lists every kernel another module calls with its reference and the test that holds
them together; here: that it misses no public compiled function of exo_pin._kernels, and that
every kernel, reference and test it names exists. Then the linear algebra of
exo_pin._kernels.linalg against numpy.
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

import exo_pin._kernels as kernels
from exo_pin._kernels import linalg

ROOT = Path(__file__).resolve().parent.parent


def _compiled_functions() -> dict[str, object]:
    """``module.function`` -> the numba dispatcher, for every function compiled in exo_pin._kernels."""
    out = {}
    for info in pkgutil.iter_modules(kernels.__path__):
        module = importlib.import_module(f"{kernels.__name__}.{info.name}")
        for name, obj in vars(module).items():
            if hasattr(obj, "py_func") and obj.py_func.__module__ == module.__name__:
                out[f"{info.name}.{name}"] = obj
    return out


def _resolve(dotted: str):
    """The object at a dotted path: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


def test_every_public_kernel_is_in_the_map():
    """Each public compiled function of exo_pin._kernels has a KERNELS entry, once."""
    listed = [e.kernel for e in kernels.KERNELS]
    assert len(listed) == len(set(listed)), (
        f"listed twice: {sorted({k for k in listed if listed.count(k) > 1})}"
    )
    public = {k for k in _compiled_functions() if not k.rpartition(".")[2].startswith("_")}
    missing = sorted(public - set(listed))
    assert not missing, f"kernels missing from exo_pin._kernels.KERNELS: {missing}"


@pytest.mark.parametrize("entry", kernels.KERNELS, ids=lambda e: e.kernel)
def test_map_entry_names_a_kernel_a_reference_and_a_test_that_exist(entry):
    """The entry's kernel is a compiled function, its reference resolves, its test is defined."""
    compiled = _compiled_functions()
    assert entry.kernel in compiled, f"{entry.kernel}: not a compiled function of exo_pin._kernels"
    try:
        _resolve(entry.reference)
    except (ImportError, AttributeError) as err:
        pytest.fail(f"{entry.kernel}: reference {entry.reference} does not resolve ({err})")
    path, _, name = entry.test.partition("::")
    file = ROOT / path
    assert file.is_file(), f"{entry.kernel}: test file {path} does not exist"
    tree = ast.parse(file.read_text(encoding="utf-8"))
    tests = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert name in tests, f"{entry.kernel}: {path} defines no {name}"


# ----------------------------------------------------------------------------- linear algebra
def test_linear_algebra_matches_numpy(rng):
    """solve_in_place == numpy.linalg.solve (and refuses a singular matrix); kkt_solve solves the
    KKT system of forward dynamics as a dense numpy solve does (and flags a non-SPD M and a
    rank-deficient J), to 1e-12 relative; row_dot is a row times a vector, pivot_row picks the
    largest entry below the diagonal, nan_max is max with a sticky NaN; cholesky_lower and
    forward_columns (the KKT solves' two stages) match numpy's Cholesky and scipy's triangular
    solve."""
    for n in (1, 3, 9):
        A = rng.normal(size=(n, n)) + n * np.eye(n)
        b = rng.normal(size=n)
        x = np.empty(n)
        assert linalg.solve_in_place(A.copy(), b.copy(), x)
        want = np.linalg.solve(A, b)
        assert np.abs(x - want).max() <= 1e-12 * np.abs(want).max(), f"solve_in_place, n = {n}"
    singular = np.ones((3, 3))
    singular[1] = 2.0 * singular[0]
    singular[2] = 0.0
    assert not linalg.solve_in_place(singular, np.ones(3), np.empty(3))
    assert not linalg.solve_in_place(np.full((2, 2), np.nan), np.ones(2), np.empty(2))

    for m in (0, 2, 5):
        n = 9
        R = rng.normal(size=(n, n))
        M = R @ R.T + n * np.eye(n)
        J = rng.normal(size=(m, n))
        rhs, gamma = rng.normal(size=n), rng.normal(size=m)
        qdd, lam = np.empty(n), np.empty(m)
        assert linalg.kkt_solve(M, rhs, J, gamma, qdd, lam) == linalg.OK
        K = np.block([[M, -J.T], [J, np.zeros((m, m))]])
        want = np.linalg.solve(K, np.concatenate((rhs, -gamma)))
        got = np.concatenate((qdd, lam))
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max(), f"kkt_solve, m = {m}"
    n = 4
    assert linalg.kkt_solve(
        -np.eye(n), np.ones(n), np.ones((1, n)), np.zeros(1), np.empty(n), np.empty(1)
    ) == (linalg.NOT_PD)
    J = np.ones((2, n))  # two equal rows: a singular Delassus matrix
    assert (
        linalg.kkt_solve(np.eye(n), np.ones(n), J, np.zeros(2), np.empty(n), np.empty(2)) == linalg.SINGULAR
    )
    A = rng.normal(size=(4, 7))
    x = rng.normal(size=7)
    for r in range(4):
        assert abs(linalg.row_dot(A, r, x) - A[r] @ x) <= 1e-14 * np.abs(A[r] * x).sum(), "row_dot"
        p, best = linalg.pivot_row(A[:, :4].copy(), r)
        col = np.abs(A[r:4, r])
        assert p == r + int(np.argmax(col)) and best == col.max(), "pivot_row"
    R = rng.normal(size=(6, 6))
    M = R @ R.T + 6 * np.eye(6)
    L = np.zeros((6, 6))
    assert linalg.cholesky_lower(M, L)
    assert np.abs(L - np.linalg.cholesky(M)).max() <= 1e-12 * np.abs(L).max(), "cholesky_lower"
    assert not linalg.cholesky_lower(-M, np.zeros((6, 6))), "cholesky_lower accepted -M"
    assert not linalg.cholesky_lower(np.full((6, 6), np.nan), np.zeros((6, 6))), "cholesky_lower, NaN"
    J, rhs, X = rng.normal(size=(3, 6)), rng.normal(size=6), np.empty((6, 4))
    linalg.forward_columns(L, rhs, J, X)
    want = scipy.linalg.solve_triangular(L, np.column_stack((rhs, J.T)), lower=True)
    assert np.abs(X - want).max() <= 1e-12 * np.abs(want).max(), "forward_columns"
    assert linalg.nan_max(1.0, 2.0) == 2.0 and linalg.nan_max(2.0, 1.0) == 2.0
    assert np.isnan(linalg.nan_max(1.0, np.nan)) and np.isnan(linalg.nan_max(np.nan, 1.0))


def test_lapack_solve_is_numpys_solve_bit_for_bit(rng):
    """lapack_solve == numpy.linalg.solve exactly (the same dgesv on the same copies), over sizes
    and scales, C and non-contiguous inputs, and == np.linalg.solve compiled by numba (what it
    replaces in C2's observer); the same LinAlgError as numba's for a singular matrix and for a
    non-finite entry of A or of b; A and b are left untouched."""
    from numba import njit

    numba_solve = njit(lambda A, b: np.linalg.solve(A, b))
    for trial in range(300):
        n = 1 + trial % 9
        A = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 3)
        b = rng.normal(size=n)
        if trial % 2:
            A = np.asfortranarray(A)  # a non-C input takes the generic layout
        A0, b0 = A.copy(), b.copy()
        x = linalg.lapack_solve(A, b)
        assert np.array_equal(x, np.linalg.solve(A, b)) and np.array_equal(x, numba_solve(A, b)), f"n = {n}"
        assert np.array_equal(A, A0) and np.array_equal(b, b0)
    cases = [(np.ones((3, 3)), np.ones(3)), (np.full((2, 2), np.nan), np.ones(2))]
    cases.append((np.eye(2), np.array([1.0, np.inf])))
    for A, b in cases:
        with pytest.raises(np.linalg.LinAlgError) as want:
            numba_solve(A, b)
        with pytest.raises(np.linalg.LinAlgError, match=r"singular|infs or NaNs") as got:
            linalg.lapack_solve(A, b)
        assert str(got.value) == str(want.value)


_ALLOCATING_CALLS = {
    "empty",
    "zeros",
    "ones",
    "eye",
    "array",
    "full",
    "empty_like",
    "zeros_like",
    "ascontiguousarray",
}


def _allocates(func) -> bool:
    """Whether a kernel's own source makes a new array (np.empty & co., np.linalg, .copy())."""
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
            continue
        owner = node.func.value
        if node.func.attr == "copy":
            return True
        if isinstance(owner, ast.Name) and owner.id == "np" and node.func.attr in _ALLOCATING_CALLS:
            return True
        if isinstance(owner, ast.Attribute) and owner.attr == "linalg":
            return True
    return False


def test_every_allocating_kernel_counts_references():
    """A kernel that allocates an array is marked ``refcounts=True`` (exo_pin._kernels.jit), so
    that it still allocates and frees on numba's runtime when a kernel compiled without
    reference counting calls it; the compiled loop's step and tick are compiled without."""
    from exo_pin._kernels.jit import refcount_setting

    compiled = _compiled_functions()
    unmarked = sorted(
        name
        for name, d in compiled.items()
        if d.targetoptions.get("inline", "never") == "never"
        and _allocates(d.py_func)
        and refcount_setting(d) is not True
    )
    assert not unmarked, f"kernels that allocate but are not marked refcounts=True: {unmarked}"
    assert _allocates(linalg.kkt_solve.py_func) and not _allocates(
        linalg.kkt_solve_ws.py_func
    )  # the check sees
    uncounted = {"loop.run_steps", "loop.cascade_tick", "plant.planar_sim_step_in", "plant._stages"}
    got = {name for name, d in compiled.items() if refcount_setting(d) is False}
    assert got == uncounted, (
        f"kernels compiled without reference counting: {sorted(got)}, expected {sorted(uncounted)}"
    )
