"""exo_pin benchmark suite: ``python benchmarks/run.py [--json FILE] [--quick]``.

Each figure is a median per call with its 10-90 % spread over repeated batches, after
warm-up, next to an anchor timed in the same run and interleaved with it (the bare
Pinocchio calls, ``pinocchio.constraintDynamics``, MuJoCo's RK4 step), so the ratios mean
something on a shared, noisy machine. Then the controller tick (benchmarks/controller_tick.py),
the FARC+C2 closed loop through the public pipeline (real-time factor), and the acceptance
goals next to the measured figures. See benchmarks/README.md for what each figure is.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

# Measure the checkout this file sits in, not whichever exo_pin the interpreter has installed.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import mujoco_model as MJ
from timing import PairTiming, Timing, summarize, time_pair_ratio

import exo_pin
from exo_pin import constrained as K
from exo_pin import phases as P
from exo_pin.model import REQUIRED_FRAMES

ROOT = Path(__file__).resolve().parent.parent


def bench_terms(exo: exo_pin.ExoModel, q: np.ndarray, v: np.ndarray, reps: dict) -> dict:
    """ExoModel.terms() against the bare Pinocchio calls it makes, same state, same run."""
    model, data = exo.model, exo.model.createData()
    ids = [exo.frame_id(n) for n in REQUIRED_FRAMES]
    zero = np.zeros(9)
    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def bare():
        pin.forwardKinematics(model, data, q, v, zero)
        for fid in ids:
            pin.getFrameClassicalAcceleration(model, data, fid, LWA)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        for fid in ids:
            pin.getFrameJacobian(model, data, fid, LWA)
        pin.crba(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, v)
        pin.computeGeneralizedGravity(model, data, q)
        pin.nonLinearEffects(model, data, q, v)

    pair = time_pair_ratio(lambda: exo.terms(q, v), bare, **reps)
    return {"terms": pair.fn, "pinocchio_calls_in_terms": pair.anchor, "pair": pair}


def bench_qp_polish(reps: dict) -> dict:
    """The QP polish (exo_pin.control.qp_polish) of the walk's first balancing QP, next to the
    warm-started ProxQP update and solve it follows (the same problem, the same run)."""
    from proxsuite import proxqp

    from exo_pin.control.qp_polish import polish

    A = np.array(
        [
            [1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0],
            [0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0],
            [0.0, -0.06, 0.0, 0.21, 0.0, 0.29, 0.0, 0.56, -1.2390845739774994],
        ]
    )
    b = np.array([0.0, 1049.67, 252.19338515872576])
    n, mu, margin, fmax = 4, 0.6, 80.0, 80.0
    nz = 2 * n + 1
    H = np.diag(2.0 * np.r_[np.full(nz - 1, 1e-6), 1.0])
    g = np.zeros(nz)
    C = np.zeros((3 * n + 1, nz))
    lo, hi = np.full(3 * n + 1, -1e20), np.full(3 * n + 1, 1e20)
    for i in range(n):
        C[3 * i, 2 * i + 1], lo[3 * i] = 1.0, margin
        C[3 * i + 1, 2 * i], C[3 * i + 1, 2 * i + 1], hi[3 * i + 1] = 1.0, -mu, 0.0
        C[3 * i + 2, 2 * i], C[3 * i + 2, 2 * i + 1], hi[3 * i + 2] = -1.0, -mu, 0.0
    C[-1, -1], lo[-1], hi[-1] = 1.0, -fmax, fmax
    qp = proxqp.dense.QP(nz, 3, 3 * n + 1)
    qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.verbose = 1e-7, 0.0, False
    qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    qp.init(H, g, A, b, C, lo, hi)
    qp.solve()

    def solve():
        qp.update(H, g, A, b, C, lo, hi)
        qp.solve()

    pair = time_pair_ratio(lambda: polish(qp.results, H, g, A, b, C, lo, hi), solve, **reps)
    return {"polish": pair.fn, "proxqp_solve": pair.anchor, "pair": pair}


def _pin_constraint_setup(exo, phase):
    models = []
    for c in phase.contacts:
        f = exo.model.frames[exo.frame_id(c.frame)]
        ct = pin.ContactType.CONTACT_6D if 5 in c.rows else pin.ContactType.CONTACT_3D
        models.append(
            pin.RigidConstraintModel(ct, exo.model, f.parentJoint, f.placement, pin.LOCAL_WORLD_ALIGNED)
        )
    datas = [cm.createData() for cm in models]
    data = exo.model.createData()
    pin.initConstraintDynamics(exo.model, data, models, datas)
    return models, datas, data, pin.ProximalSettings(1e-12, 1e-10, 50)


def bench_phases(exo: exo_pin.ExoModel, reps: dict) -> dict:
    """reduced_model and forward_dynamics per phase, next to pinocchio.constraintDynamics (same state)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from phase_states import consistent_state

    rng = np.random.default_rng(1)
    out = {"reduced_model": {}, "forward_dynamics": {}, "pin_constraint_dynamics": {}, "pairs": {}}
    for phase in P.ALL_PHASES:
        q, v, _ = consistent_state(exo, phase, rng)
        tau = rng.normal(scale=20, size=6)
        tau_full = exo.B_a @ tau
        models, datas, data, prox = _pin_constraint_setup(exo, phase)

        def anchor(models=models, datas=datas, data=data, prox=prox, q=q, v=v, tau_full=tau_full):
            pin.constraintDynamics(exo.model, data, q, v, tau_full, models, datas, prox)

        red = time_pair_ratio(lambda phase=phase, q=q, v=v: K.reduced_model(exo, phase, q, v), anchor, **reps)
        fd = time_pair_ratio(
            lambda phase=phase, q=q, v=v, tau=tau: K.forward_dynamics(exo, phase, q, v, tau), anchor, **reps
        )
        out["reduced_model"][phase.name] = red.fn
        out["forward_dynamics"][phase.name] = fd.fn
        out["pin_constraint_dynamics"][phase.name] = red.anchor
        out["pairs"][phase.name] = {"reduced_model": red, "forward_dynamics": fd}
    return out


def bench_plant(exo: exo_pin.ExoModel, reps: dict, slow_reps: dict, mj: MJ.MujocoExo | None = None) -> dict:
    """One Plant.rk4_step (hydraulics, interface, human attached, KKT forward dynamics) per
    phase, fast path and reference path, next to pinocchio.constraintDynamics on the same state,
    and (``mj`` given) next to one MuJoCo RK4 step of the welded twin, interleaved.

    The state is the human's at t = 0 (the paper's Set 1 motion), so that the interface
    forces are realistic, with the chamber pressures holding it (static_initial_state).
    """
    from exo_pin import sim
    from exo_pin.human import HumanMotion
    from exo_pin.hydraulics import HydraulicParameters

    hyd = HydraulicParameters.from_toml()
    u = np.array([0.3, -0.2, 0.1, -0.1, 0.2, -0.3])
    dt = 1e-4
    out = {}
    for name in ("LSP", "DSP"):
        human = HumanMotion.from_paper(exo, name, duration=0.01, dt=dt)
        h0 = human.at(0.0)
        plant = sim.Plant(exo, hyd, human.phase, human=human)
        x = sim.static_initial_state(plant, np.array(h0.q), np.array(h0.v))
        ref = sim.Plant(
            exo, hyd, human.phase, human=human, contact_targets=plant.contact_targets, backend="reference"
        )
        L = plant.layout
        q, v = x[L.q], x[L.v]
        outputs: dict = {}
        plant.derivative(0.0, x, u, outputs)
        tau_full = exo.B_a @ outputs["tau"]
        models, datas, data, prox = _pin_constraint_setup(exo, human.phase)

        def anchor(models=models, datas=datas, data=data, prox=prox, q=q, v=v, tau_full=tau_full):
            pin.constraintDynamics(exo.model, data, q, v, tau_full, models, datas, prox)

        pairs = {
            "plant_step": time_pair_ratio(
                lambda plant=plant, x=x: plant.rk4_step(0.001, x, u, dt), anchor, **reps
            ),
            "plant_step_with_outputs": time_pair_ratio(
                lambda plant=plant, x=x, o=outputs: plant.rk4_step(0.001, x, u, dt, o), anchor, **reps
            ),
            "plant_derivative": time_pair_ratio(
                lambda plant=plant, x=x: plant.derivative(0.001, x, u), anchor, **reps
            ),
            "plant_step_reference": time_pair_ratio(
                lambda ref=ref, x=x: ref.rk4_step(0.001, x, u, dt), anchor, **slow_reps
            ),
            "plant_derivative_reference": time_pair_ratio(
                lambda ref=ref, x=x: ref.derivative(0.001, x, u), anchor, **slow_reps
            ),
        }
        out[name] = {k: p.fn for k, p in pairs.items()}
        out[name]["pin_constraint_dynamics"] = pairs["plant_step"].anchor
        if mj is not None:
            pairs["plant_step_vs_mujoco"] = _time_plant_vs_mujoco(plant, x, u, dt, mj, reps)
            out[name]["mujoco_rk4_step"] = pairs["plant_step_vs_mujoco"].anchor
        out[name]["pairs"] = pairs
    return out


def _time_plant_vs_mujoco(plant, x, u, dt, mj: MJ.MujocoExo, reps: dict) -> PairTiming:
    """The plant step interleaved with MuJoCo's mj_step. MuJoCo's state stands still in its
    welds (gravity held by qfrc_applied, :func:`mujoco_model.rk4_step_batch`)."""
    import mujoco

    MJ.rk4_step_batch(mj, 1)  # reset to the stance at rest, gravity held
    m, d = mj.model, mj.data
    return time_pair_ratio(lambda: plant.rk4_step(0.001, x, u, dt), lambda: mujoco.mj_step(m, d), **reps)


# ----------------------------------------------------------------------------- controller, closed loop
def bench_controller_ticks(ticks: int, warmup: int) -> dict:
    """Per-tick cost [µs] (median, p99) of FARC+C2 and FARC+C1 in LSP and DSP, from
    benchmarks/controller_tick.py (each tick timed alone, the plant advancing between ticks):
    the compiled loop's tick, and (``protocol``) ``controller.step`` through Python."""
    from controller_tick import tick_costs

    out: dict = {}
    for ctrl in ("FARC+C2", "FARC+C1"):
        out[ctrl] = {}
        for phase in ("LSP", "DSP"):
            r = tick_costs(phase, ctrl, ticks, warmup=warmup, compiled=True)
            r["protocol"] = tick_costs(phase, ctrl, ticks, warmup=warmup)
            out[ctrl][phase] = r
    return out


SCENARIOS = ROOT / "scenarios"


def bench_closed_loop(
    exo: exo_pin.ExoModel,
    *,
    duration: float,
    repeats: int,
    warmup_duration: float,
    mj: MJ.MujocoExo | None,
    mj_batches: int,
    mj_steps: int,
    motions: dict | None = None,
) -> dict:
    """FARC+C2 closed loop at 10 kHz with the RK4 plant, through the public pipeline
    (:func:`exo_pin.scenarios.build_run` + :func:`exo_pin.sim.simulate`, as ``exo-pin run``
    does) on scenarios/set2_lsp.toml and set2_dsp.toml, cut to ``duration`` [s].

    Per phase: one warm-up run of ``warmup_duration`` [s] (numba, caches), then ``repeats``
    timed runs, each built afresh (setup not timed). After each timed run, ``mj_batches``
    batches of ``mj_steps`` MuJoCo RK4 steps (``mj`` given), so the closed loop and its
    MuJoCo anchor share the machine's state.

    Returns:
        ``{"LSP": {...}, "DSP": {...}, "mujoco_batches_us": [...]}``: per phase the wall time
        of each run [s], the simulated time (steps x dt) [s] and the last logged time [s],
        the number of 1e-4 s steps, the step cost [µs] (Timing over runs) and the real-time
        factor (simulated / median wall).
    """
    from dataclasses import replace

    from exo_pin import sim
    from exo_pin.hydraulics import HydraulicParameters
    from exo_pin.scenarios import build_human_motion, build_run, load_scenario

    hyd = HydraulicParameters.from_toml()
    out: dict = {"mujoco_batches_us": [], "mujoco_batches_cpu_us": [], "by_controller": {}}
    for key, controller, compiled in CLOSED_LOOPS:
        out["by_controller"][key] = {}
        for phase in ("LSP", "DSP"):
            scenario = load_scenario(SCENARIOS / f"set2_{phase.lower()}.toml").with_times(duration)
            motion = (motions or {}).get(phase) or build_human_motion(scenario, exo)

            def run(sc, motion=motion, controller=controller, compiled=compiled):
                s = build_run(sc, controller, exo=exo, hydraulics=hyd, motion=motion, progress=False)
                options = replace(s.options, compiled_loop=compiled)
                c0 = time.process_time()
                t0 = time.perf_counter()
                result = sim.simulate(s.plant, s.controller, s.x0, options, controller_exo=s.controller_exo)
                wall = time.perf_counter() - t0
                cpu = time.process_time() - c0
                return wall, options.n_steps, options.n_steps * options.dt, float(result.log["t"][-1]), cpu

            run(scenario.with_times(warmup_duration))
            walls, cpus, simulated, n_steps, last_log_t = [], [], 0.0, 0, 0.0
            for _ in range(repeats):
                wall, n_steps, simulated, last_log_t, cpu = run(scenario)
                walls.append(wall)
                cpus.append(cpu)
                if mj is not None and key == "FARC+C2":
                    cpu_batches = out["mujoco_batches_cpu_us"]
                    out["mujoco_batches_us"] += [
                        MJ.rk4_step_batch(mj, mj_steps, cpu_batches) for _ in range(mj_batches)
                    ]
            step = summarize(np.array(walls) / n_steps * 1e6)
            figures = {
                "wall_s": walls,
                "simulated_s": simulated,
                "last_log_t_s": last_log_t,
                "duration_s": duration,
                "steps": n_steps,
                "step": step,
                "real_time_factor": simulated / float(np.median(walls)),
                "cpu_step_us": float(np.median(cpus)) / n_steps * 1e6,
            }
            out["by_controller"][key][phase] = figures
            if key == "FARC+C2":
                out[phase] = figures
    return out


#: The closed loops timed: (key, controller, compiled loop). FARC+C2 on the compiled loop is
#: the figure of the goals; the per-step path (SimulationOptions(compiled_loop=False)) is what
#: a supervisor or a Python controller around the built-in ones runs.
CLOSED_LOOPS = (
    ("FARC+C2", "FARC+C2", True),
    ("FARC+C1", "FARC+C1", True),
    ("FARC+C2 per step", "FARC+C2", False),
)


def bench_cold_start(timeout: float = 600.0) -> dict:
    """The first run with an empty numba cache: ``exo-pin run set2_lsp --controller FARC+C2
    --set duration_s=0.2`` in a subprocess with NUMBA_CACHE_DIR a fresh folder [s wall], then
    the same command again (the cache warm), and whether the first printed the compile notice;
    ``cold_one_process_s``: the first run again with another fresh cache and
    ``EXO_PIN_PRECOMPILE=0`` (no helper process compiling on the second core,
    :mod:`exo_pin._kernels.precompile`); ``*_cpu_s``: the subprocess's CPU time (user + system,
    the helper's included) [s], which other jobs on the machine do not inflate."""
    import tempfile

    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for key in ("cold_s", "warm_s", "cold_one_process_s"):
            cache = Path(tmp) / ("numba_one" if key == "cold_one_process_s" else "numba")
            env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
            env["EXO_PIN_PRECOMPILE"] = "0" if key == "cold_one_process_s" else "1"
            cmd = [sys.executable, "-m", "exo_pin.cli", "run", "set2_lsp", "--controller", "FARC+C2"]
            cmd += ["--set", "duration_s=0.2", "--out", str(Path(tmp) / key)]
            import resource

            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
            out[key] = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            out[key.replace("_s", "_cpu_s")] = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
            if done.returncode != 0:
                raise RuntimeError(f"cold-start run failed ({done.returncode}): {done.stderr[-2000:]}")
            if key == "cold_s":
                out["notice"] = "compiling kernels (first run only)" in done.stderr
    return out


SWEEP_SPEC = """scenario = "set2_lsp"
controllers = ["FARC+C2"]
mode = "grid"
[fixed]
duration_s = {duration}
[parameters]
"payload.mass_kg" = [0.0, 1.0, 2.0, 2.72]
"interface.damping_translational_Ns_per_m" = [0.0, 10.0]
"""


def bench_sweep(duration: float, workers: tuple[int, ...] = (1, 2)) -> dict:
    """Sweep throughput: 8 runs of set2_lsp FARC+C2 (``duration`` [s] each) through
    :func:`exo_pin.sweep.run_sweep` with 1 and 2 worker processes: the wall time [s] and runs
    per minute of each (workers start with the numba cache warm)."""
    import tempfile

    from exo_pin.sweep import run_sweep

    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(SWEEP_SPEC.format(duration=duration))
        for n in workers:
            t0 = time.perf_counter()
            result = run_sweep(spec, Path(tmp) / f"w{n}", workers=n, progress=False)
            wall = time.perf_counter() - t0
            runs = len(result.ran)
            out[str(n)] = {"wall_s": wall, "runs": runs, "runs_per_minute": 60.0 * runs / wall}
    return out


# ----------------------------------------------------------------------------- reporting
def _machine(load_start: tuple[float, float, float]) -> dict:
    """Platform, versions, git commit, and the load average [runnable processes, 1/5/15 min]
    at the start and the end of the run: a load above the core count means every figure
    shared its core with something else."""
    import numba

    info = {
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average_start": list(load_start),
        "load_average_end": list(os.getloadavg()),
        "python": platform.python_version(),
        "exo_pin": exo_pin.__version__,
        "pinocchio": pin.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "mujoco": None,
    }
    try:
        import mujoco

        info["mujoco"] = mujoco.__version__
    except ImportError:
        pass
    try:
        info["git_commit"] = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        info["git_commit"] = None
    return info


def _mujoco_twin(exo: exo_pin.ExoModel, stance_q: np.ndarray) -> tuple[MJ.MujocoExo | None, str]:
    """The MuJoCo twin at the DSP stance, or None and why not."""
    if not MJ.mujoco_available():
        return None, "not installed (pip install -e .[bench])"
    mj = MJ.build_mujoco_exo(exo.model, stance_q)
    MJ.rk4_step_batch(mj, 2000)  # warm-up
    return mj, ""


GOALS_TEXT = {
    "real_time_factor": "RTF >= 4",
    "tick_p99": "p99 <= 30 µs",
    "reduced_model_ratio": "<= 3x constraintDynamics",
    "closed_loop_vs_mujoco": "<= 1.5x MuJoCo RK4 step",
    "cold_start": "<= 30 s wall",
}


def _goals(results: dict) -> list[dict]:
    """Each acceptance goal with the measured figure and whether it is met (None: not measured)."""
    goals = []
    cpu = results.get("closed_loop_step_cpu_us", {})
    mj_cpu = results.get("mujoco_rk4_step_cpu_us")
    for phase, rtf in results["real_time_factor"].items():
        goals.append(
            {
                "figure": f"real-time factor, FARC+C2 closed loop {phase}",
                "value": rtf,
                "cpu_value": 100.0 / cpu[phase] if phase in cpu else None,
                "unit": "",
                "goal": GOALS_TEXT["real_time_factor"],
                "met": rtf >= 4.0,
            }
        )
    for ctrl, by_phase in results["controller_tick_us"].items():
        for phase, r in by_phase.items():
            goals.append(
                {
                    "figure": f"controller tick p99, {ctrl} {phase}",
                    "value": r["p99"],
                    "unit": "µs",
                    "goal": GOALS_TEXT["tick_p99"],
                    "met": r["p99"] <= 30.0,
                }
            )
    for phase, ratio in results["ratios"]["reduced_model_vs_constraint_dynamics"].items():
        goals.append(
            {
                "figure": f"reduced_model / constraintDynamics {phase}",
                "value": ratio,
                "unit": "x",
                "goal": GOALS_TEXT["reduced_model_ratio"],
                "met": ratio <= 3.0,
            }
        )
    for phase, ratio in results["ratios"]["closed_loop_step_vs_mujoco_rk4_step"].items():
        goals.append(
            {
                "figure": f"closed-loop step / MuJoCo RK4 step {phase}",
                "value": ratio,
                "cpu_value": cpu[phase] / mj_cpu if phase in cpu and mj_cpu else None,
                "unit": "x",
                "goal": GOALS_TEXT["closed_loop_vs_mujoco"],
                "met": None if ratio is None else ratio <= 1.5,
            }
        )
    cold = results.get("cold_start")
    goals.append(
        {
            "figure": "cold start, exo-pin run set2_lsp FARC+C2 0.2 s",
            "value": None if cold is None else cold["cold_s"],
            "cpu_value": None if cold is None else cold["cold_cpu_s"],
            "unit": " s",
            "goal": GOALS_TEXT["cold_start"],
            "met": None if cold is None else cold["cold_s"] <= 30.0,
        }
    )
    return goals


def _print_table(rows: list[tuple[str, Timing, PairTiming | None]]) -> None:
    """One line per figure: median [p10 .. p90] per call, and (with a pair) its ratio to the
    anchor it was interleaved with: median over batch pairs [p10 .. p90]."""
    print(f"{'figure':<50} {'median per call':>16}  {'[p10 .. p90]':<22} ratio to anchor [p10 .. p90]")
    for name, timing, pair in rows:
        print(f"{name:<50} {timing!s:<40} {pair.ratio_str() if pair else ''}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the figures to this JSON file")
    parser.add_argument("--quick", action="store_true", help="few repeats, short runs (smoke run, ~30 s)")
    parser.add_argument(
        "--cold-start", action="store_true", help="with --quick: time the cold start too (about 30 s)"
    )
    args = parser.parse_args(argv)
    quick = args.quick
    reps = (
        {"repeats": 5, "number": 50, "warmup": 20} if quick else {"repeats": 30, "number": 200, "warmup": 200}
    )
    slow_reps = (  # the reference plant step costs about 0.5 ms
        {"repeats": 3, "number": 10, "warmup": 5} if quick else {"repeats": 15, "number": 40, "warmup": 20}
    )
    ticks = {"ticks": 300, "warmup": 100} if quick else {"ticks": 3000, "warmup": 300}
    loop = (
        {"duration": 0.05, "repeats": 2, "warmup_duration": 0.01, "mj_batches": 3, "mj_steps": 500}
        if quick
        else {"duration": 0.5, "repeats": 3, "warmup_duration": 0.05, "mj_batches": 10, "mj_steps": 1000}
    )

    load_start = os.getloadavg()
    exo = exo_pin.ExoModel.from_urdf()
    rng = np.random.default_rng(0)
    q = exo.configuration(exo_pin.joints_from_paper([-2.0, 0.5, -0.3, 0.3, -0.5, 2.0]))
    v = rng.uniform(-1, 1, 9)

    from exo_pin.scenarios import build_human_motion, load_scenario

    # The human motions of the closed loop; the DSP one's start is MuJoCo's welded stance.
    motions = {
        phase: build_human_motion(
            load_scenario(SCENARIOS / f"set2_{phase.lower()}.toml").with_times(loop["duration"]), exo
        )
        for phase in ("LSP", "DSP")
    }
    stance_q = np.array(motions["DSP"].at(0.0).q)
    mj, mj_missing = _mujoco_twin(exo, stance_q)

    t = bench_terms(exo, q, v, reps)
    ph = bench_phases(exo, reps)
    qpp = bench_qp_polish(reps)
    pl = bench_plant(exo, reps, slow_reps, mj)
    tk = bench_controller_ticks(**ticks)
    cl = bench_closed_loop(exo, **loop, mj=mj, motions=motions)
    sw = bench_sweep(0.05 if quick else 2.0)
    cold = None if quick and not args.cold_start else bench_cold_start()
    mj_step = summarize(cl["mujoco_batches_us"]) if mj is not None else None

    # ------------------------------------------------------------------ the table
    rows: list[tuple[str, Timing, PairTiming | None]] = [
        ("ExoModel.terms()", t["terms"], t["pair"]),
        ("  anchor: its bare Pinocchio calls", t["pinocchio_calls_in_terms"], None),
    ]
    rows.append(("QP polish (the walk's balancing QP)", qpp["polish"], qpp["pair"]))
    rows.append(("  anchor: its warm-started ProxQP update + solve", qpp["proxqp_solve"], None))
    for name, pairs in ph["pairs"].items():
        rows.append((f"reduced_model {name}", ph["reduced_model"][name], pairs["reduced_model"]))
        rows.append((f"forward_dynamics {name}", ph["forward_dynamics"][name], pairs["forward_dynamics"]))
        rows.append(
            (f"  anchor: pinocchio.constraintDynamics {name}", ph["pin_constraint_dynamics"][name], None)
        )
    for name, f in pl.items():
        pairs = f["pairs"]
        rows.append((f"plant step (RK4, human) {name}", f["plant_step"], pairs["plant_step"]))
        rows.append(
            (
                f"  the same, with outputs {name}",
                f["plant_step_with_outputs"],
                pairs["plant_step_with_outputs"],
            )
        )
        rows.append((f"  plant derivative {name}", f["plant_derivative"], pairs["plant_derivative"]))
        rows.append(
            (f"  reference path: plant step {name}", f["plant_step_reference"], pairs["plant_step_reference"])
        )
        rows.append(
            (
                f"  reference path: plant derivative {name}",
                f["plant_derivative_reference"],
                pairs["plant_derivative_reference"],
            )
        )
        rows.append((f"  anchor: pinocchio.constraintDynamics {name}", f["pin_constraint_dynamics"], None))
        if "plant_step_vs_mujoco" in pairs:
            mp = pairs["plant_step_vs_mujoco"]
            rows.append((f"  plant step {name}, next to MuJoCo", mp.fn, mp))
            rows.append((f"  anchor: MuJoCo RK4 step (DSP welds), next to {name}", mp.anchor, None))
    _print_table(rows)

    print(
        f"\ncontroller tick [µs] ({ticks['ticks']} ticks after {ticks['warmup']}, benchmarks/controller_tick.py)"
    )
    print(
        f"{'controller':<10} {'phase':<5} {'path':<9} {'median':>9} {'p99':>9}   goal: p99 <= 30 µs (compiled)"
    )
    for ctrl, by_phase in tk.items():
        for phase, r in by_phase.items():
            p = r["protocol"]
            print(f"{ctrl:<10} {phase:<5} {'compiled':<9} {r['median']:9.1f} {r['p99']:9.1f}")
            print(f"{ctrl:<10} {phase:<5} {'protocol':<9} {p['median']:9.1f} {p['p99']:9.1f}")

    mj_text = (
        f"{mj_step.median_us:.2f} µs  [{mj_step.p10_us:.2f} .. {mj_step.p90_us:.2f}]"
        if mj_step
        else mj_missing
    )
    print(
        f"\nclosed loop FARC+C2, 10 kHz, RK4 plant, set2_*.toml, {loop['duration']} s simulated x {loop['repeats']} runs"
    )
    mj_cpu = float(np.median(cl["mujoco_batches_cpu_us"])) if cl["mujoco_batches_cpu_us"] else None
    print(f"MuJoCo RK4 step (same chain, both soles welded, dt 1e-4 s): {mj_text}")
    if mj_cpu:
        print(f"  its CPU time per step: {mj_cpu:.2f} µs (the CPU columns below: process time, load-free)")
    print(f"{'loop':<17} {'phase':<5} {'step µs':>9}  {'[min .. max]':<20} {'RTF':>6}  {'/ MuJoCo step':>13}")
    for key, by_phase in cl["by_controller"].items():
        for phase in ("LSP", "DSP"):
            c = by_phase[phase]
            step = c["step"]
            walls = np.array(c["wall_s"]) / c["steps"] * 1e6
            ratio = f"{step.median_us / mj_step.median_us:12.2f}x" if mj_step else f"{'n/a':>13}"
            cpu_ratio = f"{c['cpu_step_us'] / mj_cpu:6.2f}x" if mj_cpu else "n/a"
            print(
                f"{key:<17} {phase:<5} {step.median_us:9.1f}  [{walls.min():.1f} .. {walls.max():.1f}]{'':<4} "
                f"{c['real_time_factor']:6.2f}  {ratio}   CPU {c['cpu_step_us']:5.1f} µs ({cpu_ratio})"
            )
    print("\nsweep throughput (8 runs of set2_lsp FARC+C2, exo_pin.sweep.run_sweep)")
    for n, r in sw.items():
        print(f"  {n} worker(s): {r['wall_s']:6.1f} s wall, {r['runs_per_minute']:6.1f} runs/min")
    if cold is not None:
        print(
            f"\ncold start (empty numba cache, exo-pin run set2_lsp --controller FARC+C2 --set duration_s=0.2): "
            f"{cold['cold_s']:.1f} s wall ({cold['cold_cpu_s']:.1f} s CPU), warm {cold['warm_s']:.1f} s; "
            f"notice printed: {cold['notice']}; without the helper process "
            f"{cold['cold_one_process_s']:.1f} s wall ({cold['cold_one_process_cpu_s']:.1f} s CPU)"
        )

    # ------------------------------------------------------------------ JSON
    phases = list(ph["reduced_model"])
    results: dict = {
        "quick": quick,
        "terms_us": t["terms"].median_us,
        "pinocchio_calls_in_terms_us": t["pinocchio_calls_in_terms"].median_us,
        "reduced_model_us": {n: ph["reduced_model"][n].median_us for n in phases},
        "forward_dynamics_us": {n: ph["forward_dynamics"][n].median_us for n in phases},
        # One figure for the anchor: the median over the seven phases of its per-phase medians.
        "pin_constraint_dynamics_us": float(
            np.median([ph["pin_constraint_dynamics"][n].median_us for n in phases])
        ),
        "pin_constraint_dynamics_us_by_phase": {
            n: ph["pin_constraint_dynamics"][n].median_us for n in phases
        },
        "plant_step_us": pl["LSP"]["plant_step"].median_us,
        "plant_step_us_by_phase": {n: f["plant_step"].median_us for n, f in pl.items()},
        "pin_constraint_dynamics_plant_state_us": pl["LSP"]["pin_constraint_dynamics"].median_us,
        "controller_tick_us": tk,
        "closed_loop_step_us": {p: cl[p]["step"].median_us for p in ("LSP", "DSP")},
        "closed_loop_by_controller": {
            key: {
                p: {
                    "step_us": f[p]["step"].median_us,
                    "real_time_factor": f[p]["real_time_factor"],
                    "cpu_step_us": f[p]["cpu_step_us"],
                }
                for p in ("LSP", "DSP")
            }
            for key, f in cl["by_controller"].items()
        },
        "sweep_throughput": sw,
        "cold_start": cold,
        "real_time_factor": {p: cl[p]["real_time_factor"] for p in ("LSP", "DSP")},
        "closed_loop": {
            p: {
                "controller": "FARC+C2",
                "scenario": f"set2_{p.lower()}",
                "duration_s": cl[p]["duration_s"],
                "simulated_s": cl[p]["simulated_s"],
                "last_log_t_s": cl[p]["last_log_t_s"],
                "steps": cl[p]["steps"],
                "wall_s": cl[p]["wall_s"],
                "step": cl[p]["step"].spread(),
            }
            for p in ("LSP", "DSP")
        },
        "mujoco_rk4_step_us": mj_step.median_us if mj_step else None,
        "mujoco_rk4_step_cpu_us": mj_cpu,
        "closed_loop_step_cpu_us": {p: cl[p]["cpu_step_us"] for p in ("LSP", "DSP")},
        "mujoco": (
            {
                "step": mj_step.spread(),
                "steps_per_batch": loop["mj_steps"],
                "stance_q": stance_q.tolist(),
                "timestep_s": float(mj.model.opt.timestep),
                "nv": int(mj.model.nv),
                "welds": list(MJ.WELD_FRAMES),
            }
            if mj_step
            else {"installed": False, "note": mj_missing}
        ),
        "spread": {
            "terms": t["terms"].spread(),
            "pinocchio_calls_in_terms": t["pinocchio_calls_in_terms"].spread(),
            **{f"reduced_model_{n}": ph["reduced_model"][n].spread() for n in phases},
            **{f"forward_dynamics_{n}": ph["forward_dynamics"][n].spread() for n in phases},
            **{f"pin_constraint_dynamics_{n}": ph["pin_constraint_dynamics"][n].spread() for n in phases},
        },
        # Ratios of interleaved pairs: the median over batch pairs (timing.PairTiming).
        "ratios": {
            "terms_vs_pinocchio_calls": t["pair"].ratio,
            "qp_polish_vs_proxqp_solve": qpp["pair"].ratio,
            "reduced_model_vs_constraint_dynamics": {
                n: ph["pairs"][n]["reduced_model"].ratio for n in phases
            },
            "forward_dynamics_vs_constraint_dynamics": {
                n: ph["pairs"][n]["forward_dynamics"].ratio for n in phases
            },
            "plant_step_vs_constraint_dynamics": pl["LSP"]["pairs"]["plant_step"].ratio,
            # Not one pair per batch: the closed-loop runs' median step / the median of the
            # MuJoCo batches run between them.
            "closed_loop_step_vs_mujoco_rk4_step": {
                p: (cl[p]["step"].median_us / mj_step.median_us if mj_step else None) for p in ("LSP", "DSP")
            },
            "plant_step_vs_mujoco_rk4_step": {
                n: (
                    f["pairs"]["plant_step_vs_mujoco"].ratio if "plant_step_vs_mujoco" in f["pairs"] else None
                )
                for n, f in pl.items()
            },
        },
        "ratio_spread": {
            "terms_vs_pinocchio_calls": t["pair"].spread(),
            "qp_polish_vs_proxqp_solve": qpp["pair"].spread(),
            **{
                f"{k}_vs_constraint_dynamics_{n}": ph["pairs"][n][k].spread()
                for n in phases
                for k in ("reduced_model", "forward_dynamics")
            },
            **{f"{k}_{n}": pair.spread() for n, f in pl.items() for k, pair in f["pairs"].items()},
        },
        "plant": {
            name: {
                **{f"{k}_us": timing.median_us for k, timing in f.items() if k != "pairs"},
                "step_vs_constraint_dynamics": f["pairs"]["plant_step"].ratio,
                "speedup_vs_reference": f["plant_step_reference"].median_us / f["plant_step"].median_us,
                "spread": {k: timing.spread() for k, timing in f.items() if k != "pairs"},
            }
            for name, f in pl.items()
        },
        "repetitions": {"reps": reps, "slow_reps": slow_reps, "ticks": ticks, "closed_loop": loop},
        "machine": _machine(load_start),
    }
    results["goals"] = _goals(results)

    print(f"\n{'acceptance goal':<50} {'measured':>10}  {'goal':<26} status   (on CPU time)")
    for g in results["goals"]:
        value = (
            "n/a"
            if g["value"] is None
            else f"{g['value']:.2f}{(' ' + g['unit']) if g['unit'] == 'µs' else g['unit']}"
        )
        status = {True: "met", False: "NOT met", None: "not measured"}[g["met"]]
        on_cpu = f"   ({g['cpu_value']:.2f})" if g.get("cpu_value") is not None else ""
        print(f"{g['figure']:<50} {value:>10}  {g['goal']:<26} {status}{on_cpu}")
    load = results["machine"]["load_average_end"][0]
    cores = results["machine"]["cpu_count"] or 1
    print(
        f"\nload average (1 min) {results['machine']['load_average_start'][0]:.2f} at the start, "
        f"{load:.2f} at the end, on {cores} cores"
        + (
            "  <- busy machine: the figures (their tails above all) include waiting for a core"
            if load > cores
            else ""
        )
    )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    import exo_pin

    with exo_pin.limited_blas_threads():  # as inside simulate(): the hot path's setting
        raise SystemExit(main())
