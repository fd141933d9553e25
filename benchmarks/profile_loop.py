"""Where a compiled closed-loop step spends its time, by compiled function (Linux ``perf``).

``python benchmarks/profile_loop.py [--phase DSP] [--duration 4] [--top 30] [--json FILE]``

Runs the FARC+C2 closed loop of ``scenarios/set2_<phase>.toml`` (``exo-pin run``'s pipeline:
``build_run`` + ``simulate``) under ``perf record`` (cpu-clock samples, 4 kHz) and prints the
share of the loop's samples per function: numba's functions by name, the C libraries'
(libm's sin/cos, numba's helpers) by symbol. Only the samples between the loop's start and
end count (a 0.05 s run first compiles or loads the kernels; perf's clock is
CLOCK_MONOTONIC).

perf cannot name code that numba generates at run time, so this script writes perf's map
file for it (``/tmp/perf-<pid>.map``: address, size, name of every function numba compiled
in this process), which needs the kernels compiled in this process: it runs with a fresh
``NUMBA_CACHE_DIR`` (about a minute of compiling first). A function's size in the map is the
distance to the next function's address, so a share is by code region, and a function LLVM
inlined into its caller counts as the caller's. The map is made from numba's internals
(``codegen()._engine``, a library's ``_final_module``): a profiling aid, not a public API.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = """
import gc, os, sys, time
from pathlib import Path
sys.path.insert(0, {root!r})
from exo_pin import sim
from exo_pin.hydraulics import HydraulicParameters
from exo_pin.scenarios import build_run, load_scenario
sc = load_scenario(Path({root!r}) / "scenarios" / "set2_{phase}.toml")
hyd = HydraulicParameters.from_toml()
warm = build_run(sc.with_times(0.05), "FARC+C2", hydraulics=hyd, progress=False)
sim.simulate(warm.plant, warm.controller, warm.x0, warm.options, controller_exo=warm.controller_exo)
run = build_run(sc.with_times({duration}), "FARC+C2", hydraulics=hyd, progress=False)
t0 = time.monotonic()
sim.simulate(run.plant, run.controller, run.x0, run.options, controller_exo=run.controller_exo)
t1 = time.monotonic()
from numba.core.dispatcher import Dispatcher
from numba.core.registry import cpu_target
engine = cpu_target.target_context.codegen()._engine._ee
names = {{}}
for obj in gc.get_objects():
    if isinstance(obj, Dispatcher):
        for cres in obj.overloads.values():
            module = getattr(cres.library, "_final_module", None)
            for f in module.functions if module is not None else ():
                if not f.is_declaration:
                    address = engine.get_function_address(f.name)
                    if address:
                        names[address] = f.name
addresses = sorted(names)
with open(f"/tmp/perf-{{os.getpid()}}.map", "w") as fh:
    for i, a in enumerate(addresses):
        size = min(addresses[i + 1] - a if i + 1 < len(addresses) else 4096, 1 << 20)
        fh.write(f"{{a:x}} {{size:x}} {{names[a]}}\\n")
print(f"LOOP {{t0:.6f}} {{t1:.6f}} {{run.options.n_steps}} {{os.getpid()}}", flush=True)
"""

_MANGLED = re.compile(r"_ZN7exo_pin8_kernels\d+([a-z_]+)\d+([A-Za-z_]\w*?)B\d+v\d+B")


def _short(symbol: str) -> str:
    """``module.function`` for a numba-mangled exo_pin kernel name, else the symbol."""
    m = _MANGLED.search(symbol)
    return f"{m.group(1)}.{m.group(2)}" if m else symbol


def profile(phase: str, duration: float) -> dict:
    """{"us_per_step", "samples", "functions": [(name, share), ...]} of one profiled run."""
    if shutil.which("perf") is None:
        raise SystemExit("profile_loop: needs Linux perf (apt-get install linux-perf)")
    with tempfile.TemporaryDirectory(prefix="exo_pin-profile-") as tmp:
        data = Path(tmp) / "perf.data"
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp, "EXO_PIN_PRECOMPILE": "0"}
        code = _CHILD.format(root=str(ROOT), phase=phase.lower(), duration=duration)
        rec = subprocess.run(
            ["perf", "record", "-k", "CLOCK_MONOTONIC", "-F", "4000", "-o", str(data), sys.executable, "-c", code],
            capture_output=True, text=True, env=env, check=False,
        )  # fmt: skip
        line = next((ln for ln in rec.stdout.splitlines() if ln.startswith("LOOP ")), None)
        if rec.returncode != 0 or line is None:
            raise SystemExit(f"profile_loop: the profiled run failed:\n{rec.stderr[-2000:]}")
        _, t0, t1, n_steps, _pid = line.split()
        report = subprocess.run(
            ["perf", "report", "-i", str(data), "--time", f"{t0},{t1}", "--no-children", "--sort", "symbol",
             "--stdio", "-q", "--percent-limit", "0.01"],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
    shares: Counter[str] = Counter()
    for row in report.stdout.splitlines():
        m = re.match(r"\s*([\d.]+)%\s+\[[.k]\]\s+(\S+)", row)
        if m:
            shares[_short(m.group(2))] += float(m.group(1))
    wall = float(t1) - float(t0)
    return {"us_per_step": wall / int(n_steps) * 1e6, "functions": shares.most_common()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phase", default="DSP", choices=["LSP", "DSP"])
    parser.add_argument("--duration", type=float, default=4.0, help="simulated seconds profiled")
    parser.add_argument("--top", type=int, default=30)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    t = time.perf_counter()
    out = profile(args.phase, args.duration)
    print(
        f"FARC+C2 {args.phase}, {args.duration} s simulated: {out['us_per_step']:.1f} us a step (under perf)"
    )
    print(f"{'share %':>8}  function")
    for name, share in out["functions"][: args.top]:
        print(f"{share:8.2f}  {name}")
    print(f"({time.perf_counter() - t:.0f} s)")
    if args.json:
        args.json.write_text(json.dumps({"phase": args.phase, "duration_s": args.duration, **out}, indent=1))


if __name__ == "__main__":
    main()
