"""The compiled closed loop (exo_pin.compiled_loop, exo_pin._kernels.loop) against the per-step
path of exo_pin.sim.simulate (``SimulationOptions(compiled_loop=False)``): the same controllers'
Python methods and the plant's ``advance`` per step. Every log signal, the final state and the
errors must agree to 1e-9 of their scale (they run the same kernels in the same order, so they
agree bit for bit today; the tolerance leaves room for a kernel summed in another order)."""

from __future__ import annotations

import importlib
import math
from dataclasses import replace

import numpy as np
import pytest
from phase_states import consistent_state

from exo_pin import phases as P
from exo_pin import sim
from exo_pin._kernels.jit import refcount_setting
from exo_pin.compiled_loop import CompiledLoop
from exo_pin.control.presets import build_controller
from exo_pin.control.supervisor import ScheduleSupervisor
from exo_pin.human import HumanSample
from exo_pin.hydraulics import HydraulicParameters
from exo_pin.interface import exo_interaction_state
from exo_pin.scenarios import build_human_motion, build_run, load_scenario

RTOL = 1e-9
SCENARIOS = __import__("pathlib").Path(__file__).resolve().parents[1] / "scenarios"


@pytest.fixture(scope="module")
def hyd():
    return HydraulicParameters.from_toml()


def _rel(a, b) -> float:
    a, b = np.nan_to_num(np.asarray(a, dtype=float)), np.nan_to_num(np.asarray(b, dtype=float))
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)) if b.size else 0.0


def _assert_same_run(fast, slow, what):
    """Two SimulationResults (or logs of failed runs): the same samples, every signal to RTOL."""
    a, b = (getattr(r, "log", r) for r in (fast, slow))
    assert a.n == b.n, f"{what}: {a.n} log samples on the compiled loop, {b.n} per step"
    assert a.names == b.names, f"{what}: log signals {a.names} vs {b.names}"
    for key in b.names:
        if key == "phase":
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{what}: phase")
            continue
        nan_a, nan_b = np.isnan(a[key]), np.isnan(b[key])
        assert np.array_equal(nan_a, nan_b), f"{what}: {key} is NaN in different samples"
        err = _rel(a[key], b[key])
        assert err <= RTOL, f"{what}: log signal {key} differs by {err:.2e} of its scale (> {RTOL:.0e})"


def _scenario_run(exo, hyd, name, controller, duration, **option_changes):
    scenario = load_scenario(SCENARIOS / f"{name}.toml").with_times(duration)
    motion = build_human_motion(scenario, exo)
    results = []
    for compiled in (True, False):
        s = build_run(scenario, controller, exo=exo, hydraulics=hyd, motion=motion)
        options = replace(s.options, compiled_loop=compiled, **option_changes)
        results.append(sim.simulate(s.plant, s.controller, s.x0, options, controller_exo=s.controller_exo))
        loop = CompiledLoop.prepare(s.plant, s.controller, None, options)  # after the run: reset
        assert (loop is not None) == compiled, f"{name} {controller}: the compiled loop should apply"
    return results


@pytest.mark.parametrize(
    ("name", "controller"),
    [
        *((f"set2_{p}", c) for p in ("lsp", "dsp") for c in ("FARC+C2", "FARC+C1")),
        ("set3_20kg_lsp", "FARC+C2"),
        *((f"set1_{p}", c) for p in ("lsp", "dsp") for c in ("C1", "C2")),
    ],
)
def test_compiled_loop_matches_the_per_step_path(exo, hyd, name, controller):
    """A short Set 1 / 2 / 3 run (0.05 s, 500 steps, the scenario's 1 kHz log; Set 1 tracks
    the human's trajectory without a human on the plant): the same log, final state and
    metrics on both paths."""
    fast, slow = _scenario_run(exo, hyd, name, controller, 0.05)
    _assert_same_run(fast, slow, f"{name} {controller}")
    assert _rel(fast.final_state, slow.final_state) <= RTOL, f"{name} {controller}: final state"
    if not name.startswith("set1"):
        assert np.abs(slow.log["F_hm"]).max() > 1e-3, "the human should load the interface"
    assert np.abs(slow.log["u"]).max() > 1e-3, "the controller should act"
    for key, value in slow.metrics.items():
        if isinstance(value, float) and "wall" not in key and "real_time" not in key and math.isfinite(value):
            assert abs(fast.metrics[key] - value) <= RTOL * max(abs(value), 1e-12), f"metric {key}"


def test_compiled_loop_frees_what_it_allocates(exo, hyd):
    """The compiled loop's step and tick run without reference counting
    (exo_pin._kernels.jit, ``refcounts``) and call kernels that allocate: numba's runtime
    counts as many frees as allocations over a run (a kernel returning a new array to a caller
    that does not count references would leak it)."""
    from numba.core.runtime import _nrt_python, rtsys

    _nrt_python.memsys_enable_stats()
    for name in ("set2_lsp", "set2_dsp"):
        scenario = load_scenario(SCENARIOS / f"{name}.toml").with_times(0.02)
        s = build_run(scenario, "FARC+C2", exo=exo, hydraulics=hyd)
        sim.simulate(s.plant, s.controller, s.x0, s.options, controller_exo=s.controller_exo)  # compiled
        before = rtsys.get_allocation_stats()
        s = build_run(scenario, "FARC+C2", exo=exo, hydraulics=hyd)
        sim.simulate(s.plant, s.controller, s.x0, s.options, controller_exo=s.controller_exo)
        after = rtsys.get_allocation_stats()
        allocs = after.alloc - before.alloc
        frees = after.free - before.free
        assert allocs > 1000, f"{name}: {allocs} allocations counted in 200 steps (statistics off?)"
        assert frees == allocs, f"{name}: {allocs} arrays allocated, {frees} freed"
        assert after.mi_alloc - before.mi_alloc == after.mi_free - before.mi_free, f"{name}: meminfos leaked"
    # and every kernel the loop compiled that returns an array is marked refcounts=True
    returning = []
    for module in ("allocation", "arc", "filters", "human", "hydraulics", "intent", "interface", "linalg", "loop",
                   "planar", "plant", "reduction"):  # fmt: skip
        mod = importlib.import_module(f"exo_pin._kernels.{module}")
        for fname, d in vars(mod).items():
            if getattr(getattr(d, "py_func", None), "__module__", None) != mod.__name__:
                continue
            if d.targetoptions.get("inline", "never") != "never" or refcount_setting(d) is True:
                continue
            returning += [
                f"{module}.{fname}"
                for cres in d.overloads.values()
                if _holds_array(cres.signature.return_type)
            ]
    assert not returning, f"kernels that return arrays without refcounts=True: {sorted(set(returning))}"


def _holds_array(t) -> bool:
    from numba.core import types

    if isinstance(t, types.Array):
        return True
    return isinstance(t, types.BaseTuple) and any(_holds_array(x) for x in t.types)


def test_compiled_loop_with_the_optional_plant_features(exo, hyd):
    """The packaged plant (cavitation; no valve dynamics, sliding or wearer's loads) runs the
    run_steps compiled for it (``extras`` None); valve dynamics on and cavitation off take the
    general one (every feature looked up at run time): the per-step path's run either way."""
    scenario = load_scenario(SCENARIOS / "set2_lsp.toml").with_times(0.02)
    for hydraulics, packaged in ((hyd, True), (replace(hyd, valve_dynamics=True, cavitation=False), False)):
        s = build_run(scenario, "FARC+C2", exo=exo, hydraulics=hydraulics)
        sim.simulate(s.plant, s.controller, s.x0, s.options)
        loop = CompiledLoop.prepare(s.plant, s.controller, None, s.options)  # after the run: reset
        assert loop is not None and (loop.extras is None) == packaged, f"packaged {packaged}: extras"
        if not packaged:
            fast, slow = _scenario_run(exo, hydraulics, "set2_lsp", "FARC+C2", 0.02)
            _assert_same_run(fast, slow, "valve dynamics, no cavitation")
            assert _rel(fast.final_state, slow.final_state) <= RTOL, "final state"


def test_compiled_loop_events_match_the_per_step_path(exo, hyd):
    """Projections on every step (projection tolerance 0: the loop returns to Python each
    step and recomputes the wrench at the next tick), a control period of two steps, a log of
    one sample in three, the true velocity fed to the controller: the same run."""
    fast, slow = _scenario_run(
        exo, hyd, "set2_dsp", "FARC+C2", 0.01, projection_tolerance=0.0, control_period=2e-4,
        log_every=3, true_velocity=True,
    )  # fmt: skip
    _assert_same_run(fast, slow, "projections, control period 2 dt, true velocity")


def test_compiled_loop_fault_matches_the_per_step_path(exo, hyd):
    """An invariant violated (a constraint-residual limit the first steps exceed): the same
    error, at the same time, with the same log so far."""
    errors = []
    for compiled in (True, False):
        scenario = load_scenario(SCENARIOS / "set2_dsp.toml").with_times(0.01)
        s = build_run(scenario, "FARC+C2", exo=exo, hydraulics=hyd)
        options = replace(s.options, compiled_loop=compiled, max_constraint_residual=1e-17, log_every=1)
        with pytest.raises(sim.SimulationError) as info:
            sim.simulate(s.plant, s.controller, s.x0, options)
        errors.append(info.value)
    assert type(errors[0]) is type(errors[1]) and str(errors[0]) == str(errors[1])
    assert errors[0].log is not None and errors[0].log.n >= 1
    _assert_same_run(errors[0].log, errors[1].log, "the log of a failed run")


class _GridSway:
    """A human on a time grid (as exo_pin.human.HumanMotion: poses, velocities (n, 9),
    inv_spacing, read-only) whose interaction poses sway about x_h0 by a sin(w t)."""

    def __init__(self, poses0, amplitude, duration, spacing=1e-4, omega=2 * math.pi * 2.0):
        t = np.arange(round(duration / spacing) + 3)[:, None] * spacing
        a = np.asarray(amplitude, dtype=float)
        self.poses = np.asarray(poses0, dtype=float) + a * np.sin(omega * t)
        self.velocities = a * omega * np.cos(omega * t)
        self.poses.flags.writeable = self.velocities.flags.writeable = False
        self.inv_spacing = 1.0 / spacing

    def at(self, t):
        k = round(t * self.inv_spacing)
        assert abs(t * self.inv_spacing - k) < 1e-6, "sampled off the grid"
        return HumanSample(self.poses[k], self.velocities[k], None, None)


#: C2's fused tick (and so the compiled loop) takes the phases allocated by the square solve
#: or the ratio rule; the others allocate by a QP (Python) and run per step.
C2_FUSED = ("LSP", "RSP", "DSP")


@pytest.mark.parametrize("controller", ["FARC+C1", "FARC+C2"])
@pytest.mark.parametrize("phase", P.ALL_PHASES, ids=lambda p: p.name)
def test_compiled_loop_in_every_phase(exo, hyd, rng, phase, controller):
    """Each of the seven phases (a consistent state, a human swaying by mm and mrad, 0.005 s):
    the compiled loop runs (FARC+C1 everywhere, FARC+C2 where its fused tick does) and gives
    the per-step path's log; elsewhere the run takes the per-step path."""
    q, v, targets = consistent_state(exo, phase, rng)
    v = np.zeros(9)
    poses0 = exo_interaction_state(exo, q, v).poses
    amplitude = [1e-3, 5e-4, 2e-3, 0.0, 0.0, 0.0, 5e-4, 5e-4, 2e-3]
    runs, loops = [], []
    for compiled in (True, False):
        human = _GridSway(poses0, amplitude, 0.01)
        plant = sim.Plant(exo, hyd, phase, human=human, contact_targets=dict(targets))
        x0 = sim.static_initial_state(plant, q, v)
        ctrl = build_controller(controller)
        options = sim.SimulationOptions(duration=0.005, progress=False, compiled_loop=compiled, log_every=5)
        runs.append(sim.simulate(plant, ctrl, x0, options))
        loops.append(CompiledLoop.prepare(plant, ctrl, None, options))  # after the run: reset
    expected = controller == "FARC+C1" or phase.name in C2_FUSED
    assert (loops[0] is not None) == expected, f"{controller} {phase.name}: compiled loop applies: {expected}"
    _assert_same_run(runs[0], runs[1], f"{controller} {phase.name}")
    assert np.abs(runs[1].log["F_hm"]).max() > 1e-3


def test_compiled_loop_refuses_what_it_cannot_run(exo, hyd):
    """A Python controller, a supervisor, the reference backends: the per-step path."""
    scenario = load_scenario(SCENARIOS / "set2_lsp.toml").with_times(0.01)
    s = build_run(scenario, "FARC+C2", exo=exo, hydraulics=hyd)
    assert CompiledLoop.prepare(s.plant, s.controller, None, s.options) is None, "not reset yet"
    sim.simulate(s.plant, s.controller, s.x0, s.options)
    assert CompiledLoop.prepare(s.plant, s.controller, None, s.options) is not None

    class Hold:
        name = "hold"

        def reset(self, context):
            pass

        def step(self, t, m):
            return np.zeros(6)

    assert CompiledLoop.prepare(s.plant, Hold(), None, s.options) is None
    schedule = ScheduleSupervisor([0.005], [P.DSP])
    assert CompiledLoop.prepare(s.plant, s.controller, schedule, s.options) is None
    ref = build_controller("FARC+C2", backend="reference")
    sim.simulate(s.plant, ref, s.x0, replace(s.options, duration=0.001))
    assert CompiledLoop.prepare(s.plant, ref, None, s.options) is None


def test_cache_directory_falls_back_when_the_install_is_read_only(tmp_path, monkeypatch):
    """numba's cache: the kernels' __pycache__ when writable; else the user's cache folder;
    else a temporary folder with a warning (never an error)."""
    import numba

    from exo_pin._kernels import cache

    src, user = tmp_path / "src", tmp_path / "user"
    assert cache.cache_directory(src, user) == (None, "source")
    folder, kind = cache.cache_directory(src, user, writable=lambda p: p == user)
    assert (folder, kind) == (user, "user")
    folder, kind = cache.cache_directory(src, user, writable=lambda p: False)
    assert kind == "temporary" and folder.is_dir()
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    monkeypatch.setattr(cache, "_writable", lambda p: False)
    with pytest.warns(RuntimeWarning, match="compile on every run"):
        assert cache.configure_cache() == "temporary"
    assert "exo_pin-numba-" in numba.config.CACHE_DIR
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert cache.configure_cache() == "environment"


def test_first_run_says_it_compiles(capsys):
    """The compile notice appears when what it guards takes over half a second, not before,
    and never with progress=False."""
    import time

    from exo_pin.sim import _compile_notice

    with _compile_notice(None):
        time.sleep(0.8)
    assert "compiling kernels (first run only)…" in capsys.readouterr().err
    with _compile_notice(None):
        pass
    with _compile_notice(False):
        time.sleep(0.8)
    time.sleep(0.6)
    assert capsys.readouterr().err == ""


def test_stale_kernel_cache_is_dropped(tmp_path):
    """numba checks a cached kernel against its own file only: when any kernel source
    changes, every cache file next to the sources' digest goes (a compiled loop built from
    another module's old code would otherwise survive the edit)."""
    from exo_pin._kernels import cache

    src = tmp_path / "src"
    src.mkdir()
    (src / "a.py").write_text("x = 1\n")
    folder = tmp_path / "numba"
    folder.mkdir()
    for name in ("a.f-1.py311.nbi", "a.f-1.py311.1.nbc"):
        (folder / name).write_text("old")
    digest = cache.sources_digest(src)
    assert cache.drop_stale(folder, digest), "no digest yet: the old files go"
    assert not list(folder.glob("*.nb?"))
    (folder / "a.f-1.py311.nbi").write_text("new")
    assert not cache.drop_stale(folder, digest), "same sources: the cache stays"
    assert (folder / "a.f-1.py311.nbi").exists()
    (src / "b.py").write_text("y = 2\n")
    assert cache.drop_stale(folder, cache.sources_digest(src)), "a source changed: the cache goes"
    assert not (folder / "a.f-1.py311.nbi").exists()
