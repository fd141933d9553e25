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


def _clock():
    """clock_gettime(CLOCK_MONOTONIC) callable from numba's nopython mode (through ctypes):
    ``now(buf)`` [ns] with buf an int64 array (2,)."""
    import ctypes

    from numba import njit

    libc = ctypes.CDLL(None)
    gettime = libc.clock_gettime
    gettime.argtypes = [ctypes.c_int, ctypes.c_void_p]
    gettime.restype = ctypes.c_int

    @njit
    def now(buf):
        gettime(1, buf.ctypes)  # CLOCK_MONOTONIC
        return buf[0] * 1e9 + buf[1]

    return now


_TIMED = None


def _timed_ticks_kernel():
    """A compiled loop of ``warmup + n`` control periods, each the compiled loop's tick
    (``cascade_tick``, timed with a monotonic clock inside the kernel, ~20 ns per reading)
    then the plant's simulator step (not timed): the tick as the compiled loop runs it,
    without Python's call overhead."""
    global _TIMED
    if _TIMED is not None:
        return _TIMED
    from numba import njit

    from exo_pin._kernels import loop as kl
    from exo_pin._kernels import plant as kp

    now = _clock()

    @njit
    def timed(
        n, warmup, ic, fc, x, F, u, pc, Hh, HP, HV, T0, T1, out, farc, flt, c2h, c2s, c1, grid, buf, costs,
        extras,
    ):  # fmt: skip
        JT, JI, FT, FP, KS, fr, W, si, K, xs, aux0, info, F27 = pc
        views = kp.stage_views(W, si, kp.state_nv(x.shape[0], si), JT.shape[0])
        dt = fc[kl.FC_DT]
        for k in range(warmup + n):
            t = k * dt
            a = now(buf)
            status = kl.cascade_tick(
                ic, x[0:9], x[9:18], x[18:24], x[24:30], F, farc, flt, c2h, c2s, c1, grid, t, u
            )
            b = now(buf)
            if status != kl.TICK_DONE:
                return k
            if k >= warmup:
                costs[k - warmup] = (b - a) * 1e-3
            st, _ = kp.planar_sim_step_in(
                x, u, t, (k + 1) * dt, dt, Hh, HP.shape[0] > 1, HP, HV, fc[kl.FC_INV_SPACING], T0, T1, out,
                JT, JI, FT, FP, KS, fr, W, si, K, xs, aux0, info, F27, views, extras,
            )  # fmt: skip
            if st != 0:
                return k
            for i in range(x.shape[0]):
                x[i] = out[i]
            for i in range(9):
                F[i] = F27[i]
        return -1

    _TIMED = timed
    return timed


def tick_costs(
    phase_name: str, controller_name: str, ticks: int, warmup: int = 300, compiled: bool = False
) -> dict:
    """Median and p99 [µs] of one tick. ``compiled``: the tick as the compiled loop runs it
    (``exo_pin._kernels.loop.cascade_tick`` inside a compiled loop with the plant's step,
    timed there: :func:`_timed_ticks_kernel`); else ``controller.step`` (the protocol, per
    step, timed from Python)."""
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
    if compiled:  # the tick inside a compiled loop, timed there
        from exo_pin.compiled_loop import CompiledLoop

        options = sim.SimulationOptions(duration=(ticks + warmup) * dt, progress=False)
        loop = CompiledLoop.prepare(plant, ctrl, None, options)
        assert loop is not None, f"{controller_name} {phase_name}: the compiled loop does not apply"
        a = loop.arguments(x, plant.interaction(0.0, x[L.q], x[L.v])[0])
        costs = np.empty(ticks)
        buf = np.zeros(2, dtype=np.int64)
        stop = _timed_ticks_kernel()(ticks, warmup, *a[:12], *a[14:20], buf, costs, a[21])
        assert stop == -1, f"{controller_name} {phase_name}: the tick or the plant stopped at tick {stop}"
        return {"median": float(np.median(costs)), "p99": float(np.percentile(costs, 99)), "ticks": ticks}
    costs = np.empty(ticks)
    for k in range(warmup + ticks):
        t = k * dt
        m = measure(t, x)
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
