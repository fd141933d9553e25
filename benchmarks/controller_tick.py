"""Controller tick cost: FARC+C2 and FARC+C1 in LSP and DSP, median and p99 [µs].

``python benchmarks/controller_tick.py [--ticks N] [--json FILE]``

Each tick is timed alone (perf_counter_ns) while the plant advances between ticks (not
timed), so the controller sees a realistic, evolving measurement: the tick the compiled loop
runs (one compiled call, the figure of the goal: p99 <= 30 µs) and ``controller.step``
through the Python protocol (the per-step path: a supervisor, a Python controller around it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import exo_pin
from exo_pin import human, sim
from exo_pin import hydraulics as hy
from exo_pin import phases as P
from exo_pin.control.controller import ControllerContext, Measurement
from exo_pin.control.presets import build_controller


def tick_costs(
    phase_name: str, controller_name: str, ticks: int, warmup: int = 300, compiled: bool = False
) -> dict:
    """Median and p99 [µs] of one tick. ``compiled``: the tick the compiled loop runs
    (:meth:`exo_pin.compiled_loop.CompiledLoop.compiled_tick`: one call of
    ``exo_pin._kernels.loop.cascade_tick``); else ``controller.step`` (the protocol, per step)."""
    exo = exo_pin.ExoModel.from_urdf()
    hyd = hy.HydraulicParameters.from_toml()
    phase = P.phase_by_name(phase_name)
    dt = 1e-4
    motion = human.HumanMotion.from_paper(exo, phase_name, duration=(ticks + warmup) * dt + 0.01)
    plant = sim.Plant(exo, hyd, phase, human=motion)
    x = sim.static_initial_state(plant, motion.at(0.0).q)
    L = plant.layout
    ctrl = build_controller(controller_name)

    def measure(t, x):
        F, _ = plant.interaction(t, x[L.q], x[L.v])
        return Measurement(
            t, x[L.q].copy(), x[L.P1].copy(), x[L.P2].copy(), F.copy(), phase.foot_switches, phase
        )

    ctrl.reset(ControllerContext(exo, hyd, phase, dt, measure(0.0, x), dict(plant.contact_targets)))
    step = ctrl.step
    if compiled:
        from exo_pin.compiled_loop import CompiledLoop

        options = sim.SimulationOptions(duration=(ticks + warmup) * dt, progress=False)
        loop = CompiledLoop.prepare(plant, ctrl, None, options)
        assert loop is not None, f"{controller_name} {phase_name}: the compiled loop does not apply"
        tick = loop.compiled_tick()
    costs = np.empty(ticks)
    for k in range(warmup + ticks):
        t = k * dt
        m = measure(t, x)
        if compiled:
            xk, F = x, m.F_hm
            t0 = time.perf_counter_ns()
            u = tick(t, xk, F)
            t1 = time.perf_counter_ns()
        else:
            t0 = time.perf_counter_ns()
            u = step(t, m)
            t1 = time.perf_counter_ns()
        if k >= warmup:
            costs[k - warmup] = (t1 - t0) * 1e-3
        x = plant.rk4_step(t, x, u, dt)
    return {"median": float(np.median(costs)), "p99": float(np.percentile(costs, 99)), "ticks": ticks}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    out: dict = {}
    print(f"{'controller':<10} {'phase':<5} {'path':<9} {'median µs':>10} {'p99 µs':>9}")
    for name in ("FARC+C2", "FARC+C1"):
        out[name] = {}
        for phase_name in ("LSP", "DSP"):
            r = tick_costs(phase_name, name, args.ticks, compiled=True)
            r["protocol"] = tick_costs(phase_name, name, args.ticks)
            out[name][phase_name] = r
            print(f"{name:<10} {phase_name:<5} {'compiled':<9} {r['median']:10.1f} {r['p99']:9.1f}")
            p = r["protocol"]
            print(f"{name:<10} {phase_name:<5} {'protocol':<9} {p['median']:10.1f} {p['p99']:9.1f}")
    if args.json:
        args.json.write_text(json.dumps({"controller_tick_us": out}, indent=2))
    return 0


if __name__ == "__main__":
    import exo_pin

    with exo_pin.limited_blas_threads():  # as inside simulate(): the hot path's setting
        raise SystemExit(main())
