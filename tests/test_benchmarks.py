"""The benchmark suite (benchmarks/): its MuJoCo twin is the same multibody as our Pinocchio
model, run.py writes every figure, reproduce_wall.py's memory sampler sees a process tree,
profile_loop.py names numba's kernels.
Structure and equivalence only: no timing is asserted (the machine is shared and noisy)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import exo_pin
from exo_pin.phases import ALL_PHASES

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import mujoco_model as MJ  # noqa: E402
import profile_loop  # noqa: E402
import reproduce_wall  # noqa: E402
from timing import summarize, time_pair, time_pair_ratio  # noqa: E402

needs_mujoco = pytest.mark.skipif(
    not MJ.mujoco_available(), reason="mujoco is not installed (pip install -e .[bench])"
)

#: Agreement of MuJoCo's and Pinocchio's terms [kg, kg m, kg m^2; N, N m].
TOL = 1e-9


@pytest.fixture(scope="module")
def exo():
    return exo_pin.ExoModel.from_urdf()


@pytest.fixture(scope="module")
def stance(exo):
    """The DSP stance the benchmark welds (Set 2 DSP scenario, t = 0), shape (9,)."""
    return MJ.stance_from_scenario(exo, ROOT / "scenarios" / "set2_dsp.toml")


@pytest.fixture(scope="module")
def twin(exo, stance):
    pytest.importorskip("mujoco", reason="mujoco is not installed (pip install -e .[bench])")
    return MJ.build_mujoco_exo(exo.model, stance)


def _pin_mass_matrix(model, q):
    M = pin.crba(model, model.createData(), q)
    return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle


def _random_configurations(exo, n=6, seed=3):
    rng = np.random.default_rng(seed)
    lo = np.r_[-1.0, -1.0, -math.pi, exo.lower_limits]
    hi = np.r_[1.0, 1.0, math.pi, exo.upper_limits]
    return [rng.uniform(lo, hi) for _ in range(n)]


# ----------------------------------------------------------------------------- the MuJoCo twin
def test_mjcf_has_the_same_chain_without_mujoco(exo, stance):
    """The MJCF text (built without mujoco) has the nine joints in Pinocchio's order, one body
    per moving link with its mass, and both sole welds."""
    xml = MJ.mjcf_from_pinocchio(exo.model, stance)
    joints = [line.split('name="')[1].split('"')[0] for line in xml.splitlines() if "<joint " in line]
    assert joints == list(exo.coordinate_names)
    masses = [
        float(line.split('mass="')[1].split('"')[0]) for line in xml.splitlines() if "<inertial " in line
    ]
    assert math.isclose(sum(masses), exo.total_mass(), rel_tol=1e-12)
    assert xml.count("<weld ") == 2 and 'integrator="RK4"' in xml and 'timestep="0.0001"' in xml
    assert 'gravity="0.0 -9.81 0.0"' in xml


def test_mjcf_rejects_a_bad_stance(exo):
    with pytest.raises(ValueError, match=r"stance_q: expected shape \(9,\)"):
        MJ.mjcf_from_pinocchio(exo.model, np.zeros(8))


@needs_mujoco
def test_mujoco_mass_matrix_equals_crba(exo, twin):
    """mj_mulM column by column (Pinocchio's joint order, mapped by name) equals crba at random
    configurations, and the total mass is the same."""
    import mujoco

    assert twin.dofs.tolist() == list(range(9)), "the root joints and the chain keep Pinocchio's order"
    assert math.isclose(mujoco.mj_getTotalmass(twin.model), exo.total_mass(), rel_tol=1e-12)
    for q in _random_configurations(exo):
        M_mj, M_pin = twin.mass_matrix(q), _pin_mass_matrix(exo.model, q)
        err = np.abs(M_mj - M_pin).max()
        assert err <= TOL, f"mass matrices differ by {err:.3g} at q = {q}"


@needs_mujoco
def test_mujoco_bias_at_rest_equals_generalized_gravity(exo, twin):
    """qfrc_bias at zero velocity is G(q); at a random velocity it is nle(q, v) = C v + G."""
    data = exo.model.createData()
    rng = np.random.default_rng(4)
    for q in _random_configurations(exo):
        G = pin.computeGeneralizedGravity(exo.model, data, q)
        err = np.abs(twin.bias(q) - G).max()
        assert err <= TOL, f"gravity differs by {err:.3g} at q = {q}"
        v = rng.uniform(-2, 2, 9)
        nle = pin.nonLinearEffects(exo.model, data, q, v)
        err = np.abs(twin.bias(q, v) - nle).max()
        assert err <= TOL, f"bias forces differ from nle by {err:.3g} at q = {q}, v = {v}"


@needs_mujoco
def test_mujoco_welds_hold_the_soles_at_the_stance(exo, twin, stance):
    """At the stance the weld residuals vanish and the sites sit on Pinocchio's frames; away
    from it the welds are violated (they constrain something)."""
    import mujoco

    m, d = twin.model, twin.data
    twin.set_state(stance)
    mujoco.mj_forward(m, d)
    assert d.nefc == 12, "two 6-row welds, nothing else (no contacts, no limits)"
    assert np.abs(d.efc_pos[: d.nefc]).max() < 1e-12
    data = exo.model.createData()
    pin.framesForwardKinematics(exo.model, data, stance)
    for name in MJ.SITE_FRAMES:
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        pos = data.oMf[exo.model.getFrameId(name)].translation
        assert np.abs(d.site_xpos[sid] - pos).max() < 1e-12, name
    twin.set_state(stance + 0.02)
    mujoco.mj_forward(m, d)
    assert np.abs(d.efc_pos[: d.nefc]).max() > 1e-3


@needs_mujoco
def test_mujoco_twin_follows_a_payload(exo, stance):
    """The MJCF comes from the Pinocchio model, so a payload (Set 3) is in it too."""
    heavy = exo.with_added_mass("r_shank", 2.72, (0.0, -0.2, 0.0))
    twin = MJ.build_mujoco_exo(heavy.model, stance)
    q = _random_configurations(exo, n=1, seed=9)[0]
    assert np.abs(twin.mass_matrix(q) - _pin_mass_matrix(heavy.model, q)).max() <= TOL


@needs_mujoco
def test_mujoco_step_batch_stands_still(twin, stance):
    """A timed batch starts at the stance and gravity is held: the state barely moves."""
    assert MJ.rk4_step_batch(twin, 200) > 0
    assert np.abs(twin.data.qpos[twin.dofs] - stance).max() < 1e-6
    assert twin.data.time == pytest.approx(200 * 1e-4)


# ----------------------------------------------------------------------------- run.py, timing
def test_timing_helpers_report_medians_and_spread():
    t = summarize([1.0, 2.0, 3.0, 4.0, 100.0])
    assert t.median_us == 3.0 and t.p10_us <= t.median_us <= t.p90_us <= t.p99_us and t.samples == 5
    a, b = time_pair(lambda: None, lambda: sum(range(50)), repeats=3, number=5, warmup=1)
    assert a.samples == b.samples == 3 and a.median_us > 0 and b.median_us > 0
    pair = time_pair_ratio(lambda: sum(range(20)), lambda: sum(range(50)), repeats=5, number=5, warmup=1)
    assert pair.ratio_p10 <= pair.ratio <= pair.ratio_p90 and pair.ratio > 0
    assert set(pair.spread()) == {"ratio", "ratio_p10", "ratio_p90"}


REQUIRED_KEYS = {
    "terms_us",
    "reduced_model_us",
    "forward_dynamics_us",
    "pin_constraint_dynamics_us",
    "plant_step_us",
    "controller_tick_us",
    "closed_loop_step_us",
    "real_time_factor",
    "mujoco_rk4_step_us",
}


def _positive(x) -> bool:
    return isinstance(x, float | int) and math.isfinite(x) and x > 0


@pytest.mark.slow
def test_run_quick_writes_every_figure(tmp_path):
    """``benchmarks/run.py --quick --json F`` writes every required key with positive figures
    (mujoco_rk4_step_us: a number when mujoco imports, else null)."""
    path = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "run.py"), "--quick", "--json", str(path)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(path.read_text())
    assert REQUIRED_KEYS <= set(out), f"missing {REQUIRED_KEYS - set(out)}"
    phases = {p.name for p in ALL_PHASES}
    for key in ("reduced_model_us", "forward_dynamics_us"):
        assert set(out[key]) == phases and all(_positive(v) for v in out[key].values()), key
    for key in ("terms_us", "pin_constraint_dynamics_us", "plant_step_us"):
        assert _positive(out[key]), key
    assert set(out["controller_tick_us"]) == {"FARC+C2", "FARC+C1"}
    for by_phase in out["controller_tick_us"].values():
        assert set(by_phase) == {"LSP", "DSP"}
        for r in by_phase.values():
            assert _positive(r["median"]) and _positive(r["p99"]) and r["p99"] >= r["median"]
    for key in ("closed_loop_step_us", "real_time_factor"):
        assert set(out[key]) == {"LSP", "DSP"} and all(_positive(v) for v in out[key].values()), key
    for p in ("LSP", "DSP"):  # RTF and step cost are two views of the same wall time
        step_s = out["closed_loop_step_us"][p] * 1e-6
        assert out["real_time_factor"][p] == pytest.approx(1e-4 / step_s, rel=1e-9)
        run = out["closed_loop"][p]
        assert run["simulated_s"] == pytest.approx(run["steps"] * 1e-4)
        assert 0 < run["last_log_t_s"] <= run["simulated_s"], "the run reached its end"
    if MJ.mujoco_available():
        assert _positive(out["mujoco_rk4_step_us"])
    else:
        assert out["mujoco_rk4_step_us"] is None and "pip install -e .[bench]" in proc.stdout
    assert {g["goal"] for g in out["goals"]} >= {"RTF >= 4", "p99 <= 30 µs", "<= 1.5x MuJoCo RK4 step"}
    assert set(out["closed_loop_by_controller"]) == {"FARC+C2", "FARC+C1", "FARC+C2 per step"}
    for by_phase in out["closed_loop_by_controller"].values():
        assert all(_positive(r["step_us"]) and _positive(r["real_time_factor"]) for r in by_phase.values())
    assert set(out["sweep_throughput"]) == {"1", "2"}
    assert all(r["runs"] == 8 and _positive(r["runs_per_minute"]) for r in out["sweep_throughput"].values())
    assert out["cold_start"] is None, "--quick leaves the cold start out"
    assert "acceptance goal" in proc.stdout
    assert _positive(out["ratios"]["qp_polish_vs_proxqp_solve"]), "the QP polish's ratio"


# ----------------------------------------------------------------------------- reproduce_wall.py
def test_memory_sampler_sees_the_whole_process_tree():
    """measure_command sums the tree: a parent holding ~40 MiB and a child holding ~80 MiB
    give a peak sum above both and a single-process peak near the child's."""
    child = "import time; b = bytearray(80 << 20); time.sleep(1.2)"
    parent = (
        "import subprocess, sys, time; a = bytearray(40 << 20); "
        f"p = subprocess.Popen([sys.executable, '-c', {child!r}]); p.wait()"
    )
    r = reproduce_wall.measure_command([sys.executable, "-c", parent], interval=0.1)
    assert r["returncode"] == 0 and r["samples"] >= 3 and r["peak_processes"] == 2
    assert r["peak_rss_sum_mb"] > 120, r
    assert 80 < r["peak_single_rss_mb"] < r["peak_rss_sum_mb"], r
    assert r["peak_single_hwm_mb"] >= r["peak_single_rss_mb"]
    assert r["rusage_children_maxrss_mb"] > 40  # the largest child ever waited for by pytest
    assert r["wall_s"] > 1.0


def test_reproduce_command_runs_this_checkout(tmp_path):
    cmd = reproduce_wall.reproduce_command(tmp_path, quick=True, jobs=2)
    assert cmd[0] == sys.executable and cmd[3:] == [
        "reproduce",
        "--out",
        str(tmp_path),
        "--quick",
        "--jobs",
        "2",
    ]


def test_profile_loop_names_numba_kernels_and_reads_perf_rows():
    """benchmarks/profile_loop.py: a compiled kernel's mangled symbol (as perf shows it through
    the map) reads back as module.function, other symbols pass through."""
    from exo_pin._kernels.linalg import lapack_solve

    lapack_solve(np.eye(2), np.ones(2))  # compiles (or loads) the Python-callable twin
    (cres,) = lapack_solve.twin.overloads.values()
    assert profile_loop._short(cres.fndesc.mangled_name) == "linalg.lapack_solve__py"
    assert profile_loop._short("__sincos_fma") == "__sincos_fma"
