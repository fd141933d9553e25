"""The cold start's two mechanisms (exo_pin._kernels.jit, exo_pin._kernels.precompile):
kernels compiled without wrappers (a Python call goes to a twin, the same bits), and the
compiled loop's kernels compiled by a helper process on the second core. The helper's
signatures must be the loop's (else it compiles kernels no one loads); kernels the helper
compiled must give the same run, bit for bit."""

from __future__ import annotations

import os
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from exo_pin._kernels import precompile
from exo_pin._kernels._loop_signatures import SIGNATURES
from exo_pin._kernels.cache import index_file
from exo_pin._kernels.jit import KernelDispatcher, entry, kernel
from exo_pin.results import SimulationLog
from exo_pin.scenarios import build_run, load_scenario
from exo_pin.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def _run(name: str, duration: float):
    scenario = load_scenario(SCENARIOS / f"{name}.toml").with_times(duration)
    built = build_run(scenario, "FARC+C2")
    return simulate(built.plant, built.controller, built.x0, built.options)


@kernel
def _scaled_sum(x, out):
    s = 0.0
    for i in range(x.shape[0]):
        out[i] = 2.0 * x[i]
        s += x[i] / 3.0
    return s


@entry
def _through_kernel(x, out):
    return _scaled_sum(x, out)


def test_a_kernel_called_from_python_goes_to_its_twin_with_the_same_bits():
    assert isinstance(_scaled_sum, KernelDispatcher)
    assert _scaled_sum.targetoptions["no_cpython_wrapper"] is True
    x = np.random.default_rng(3).normal(size=7)
    out_kernel, out_twin = np.empty(7), np.empty(7)
    s_kernel = _through_kernel(x, out_kernel)  # the wrapper-less kernel, inside a jitted caller
    s_twin = _scaled_sum(x, out_twin)  # from Python: the twin
    assert s_kernel == s_twin and np.array_equal(out_kernel, out_twin)
    assert s_twin == _scaled_sum.py_func(x, np.empty(7))  # and the plain Python function agrees here
    twin = _scaled_sum.twin
    assert twin.py_func.__qualname__ == "_scaled_sum__py", "the twin needs its own cache files"
    assert twin.targetoptions.get("no_cpython_wrapper") is None
    assert len(twin.signatures) == 1


@kernel
def _checked_root(x):
    if x < 0.0:
        raise ValueError("negative argument")
    return np.sqrt(x)


@entry
def _root_through_kernel(x):
    return _checked_root(x) + 1.0


def test_a_kernel_is_optimized_and_made_machine_code_in_its_caller_only():
    """A kernel's own library skips numba's module passes and machine code (jit._KernelLibrary):
    the engine defines none of its functions, only its environment globals; the caller links its
    code, optimizes it (the kernel is inlined: no call to it is left) and runs it. Compiled here
    without numba's disk cache: a library loaded from the cache is numba's own kind."""
    from numba import njit
    from numba.core.caching import NullCache

    from exo_pin._kernels.jit import _ENV_PREFIX, _KernelLibrary

    fresh_kernel = kernel(_scaled_sum.py_func)
    fresh_kernel._cache = NullCache()
    caller = njit(lambda x, out: fresh_kernel(x, out) + 1.0)
    x = np.linspace(-1.0, 1.0, 5)
    out = np.empty(5)
    assert caller(x, out) == _scaled_sum.py_func(x, np.empty(5)) + 1.0
    assert np.array_equal(out, 2.0 * x)
    (kernel_result,) = fresh_kernel.overloads.values()
    library = kernel_result.library
    assert type(library) is _KernelLibrary
    name = kernel_result.fndesc.mangled_name
    assert library.get_pointer_to_function(name) == 0, "the kernel's own machine code was generated"
    assert not library._get_module_for_linking().get_function(name).is_declaration, (
        "the module callers link has no body for the kernel"
    )
    stub = library._environment_module
    assert [f.name for f in stub.functions if not f.is_declaration] == []
    envs = {g.name for g in library._final_module.global_variables if g.name.startswith(_ENV_PREFIX)}
    assert envs and {g.name for g in stub.global_variables} == envs
    (caller_sig,) = caller.signatures
    calls = [
        line for line in caller.inspect_llvm(caller_sig).splitlines() if "call " in line and name in line
    ]
    assert calls == [], f"the caller's module was not optimized: it still calls the kernel: {calls}"


def test_an_error_raised_in_a_kernel_reaches_python_through_its_caller():
    assert _root_through_kernel(4.0) == 3.0
    with pytest.raises(ValueError, match="negative argument"):
        _root_through_kernel(-1.0)


def test_after_a_run_the_cache_holds_the_helpers_share_and_no_helper_starts():
    for name in ("set2_lsp", "set2_dsp"):
        assert _run(name, 0.002).log.n > 0
    for name in (*precompile.HELPER_SHARE, *precompile.MAIN_SHARE, "loop:run_steps"):
        index = index_file(precompile._dispatcher(name).py_func)
        assert index.is_file(), f"{name}: no cache index at {index} after a run"
    assert precompile._missing(precompile.HELPER_SHARE) == []
    assert precompile.start() is False, "everything is compiled: no helper should start"


def test_the_helper_is_off_with_the_switch(monkeypatch):
    monkeypatch.setenv("EXO_PIN_PRECOMPILE", "0")
    assert precompile.start() is False
    precompile.finish()  # no helper: nothing to wait for


@pytest.mark.slow
def test_kernels_the_helper_compiled_give_the_same_run(tmp_path):
    """A fresh cache: the helper compiles its share into it; runs that load those kernels
    (EXO_PIN_PRECOMPILE=0: no other helper) compile the recorded signatures and log what this
    process's run logs, every signal bit for bit."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "EXO_PIN_PRECOMPILE": "0"}
    helper = subprocess.run(
        [sys.executable, "-m", "exo_pin._kernels.precompile"],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert helper.returncode == 0, helper.stderr[-2000:]
    check = subprocess.run(
        [sys.executable, "-c", "from exo_pin._kernels import precompile as p; print(len(p._missing(p.HELPER_SHARE)))"],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert check.stdout.strip() == "0", (
        f"the helper left kernels out of the cache: {check.stdout} {check.stderr[-500:]}"
    )
    # LSP and DSP runs in a process that loads the helper's share from that cache and compiles
    # the rest: the signatures it compiles or loads are the recorded ones, and its LSP log is
    # this process's, bit for bit
    scratch = tmp_path / "runs"
    recorded = subprocess.run(
        [sys.executable, "-m", "exo_pin._kernels.precompile", "--record-here", str(tmp_path / "signatures.py"),
         str(scratch)],
        env=env, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert recorded.returncode == 0, recorded.stderr[-2000:]
    now = runpy.run_path(str(tmp_path / "signatures.py"))["SIGNATURES"]
    assert set(now) == set(SIGNATURES)
    for name, sigs in SIGNATURES.items():
        assert now[name] == sigs, (
            f"{name}: the compiled loop compiles {now[name]}, exo_pin/_kernels/_loop_signatures.py records "
            f"{sigs}; run `python -m exo_pin._kernels.precompile --record`"
        )
    theirs = SimulationLog.load_npz(scratch / "set2_lsp" / "log_FARC_C2.npz")
    ours = _run("set2_lsp", 0.01).log
    assert theirs.n == ours.n and theirs.names == ours.names
    for key in ours.names:
        np.testing.assert_array_equal(theirs[key], ours[key], err_msg=f"log signal {key}")
