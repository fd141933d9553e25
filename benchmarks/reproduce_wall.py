"""Wall time and peak memory of ``exo-pin reproduce``:
``python benchmarks/reproduce_wall.py [--quick] [--out DIR] [--jobs N] [--json FILE]``.

Runs the command line ``exo-pin reproduce --out DIR [--quick] [--jobs N]`` of this checkout
as a subprocess (``python -c "from exo_pin.cli import main; ..."`` with the checkout first on
``PYTHONPATH``, so it measures this tree, not whichever exo_pin the interpreter has installed)
and, while it runs, samples the memory of its whole process tree every ``--interval``
seconds (default 0.2 s) from ``/proc``:

- the tree: the process and every descendant (found from the parent pids in
  ``/proc/<pid>/stat``), so the process pool's workers count;
- ``peak_rss_sum_mb``: the largest sum over the tree of ``VmRSS`` (resident set). Shared
  pages (libraries, copy-on-write) count once per process, so this over-counts what the
  machine actually gives; ``peak_pss_sum_mb`` sums the proportional set size
  (``/proc/<pid>/smaps_rollup``), which shares those pages out, when readable;
- ``peak_single_rss_mb``: the largest ``VmRSS`` of one process in any sample, and
  ``peak_single_hwm_mb`` the largest ``VmHWM`` (the kernel's own high-water mark of a
  process's resident set, exact between samples) seen;
- ``rusage_children_maxrss_mb``: after the run, ``getrusage(RUSAGE_CHILDREN).ru_maxrss``,
  the kernel's peak resident set of the largest waited-for descendant: a cross-check of
  the single-process peak that no sampling can miss.

Sampling every 0.2 s can miss a peak of the sum shorter than that. Linux only.
Writes the figures as JSON (``--json``, default ``DIR/reproduce_wall.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _parent_pids() -> dict[int, int]:
    """pid -> parent pid of every process visible in /proc."""
    out = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as f:
                stat = f.read().decode(errors="replace")
        except OSError:
            continue
        # The command name (field 2) may hold spaces and parentheses: split after the last ')'.
        fields = stat[stat.rfind(")") + 2 :].split()
        out[int(entry.name)] = int(fields[1])
    return out


def process_tree(root: int) -> list[int]:
    """``root`` and all its descendants alive now [pids]."""
    children: dict[int, list[int]] = {}
    for pid, ppid in _parent_pids().items():
        children.setdefault(ppid, []).append(pid)
    tree, todo = [], [root]
    while todo:
        pid = todo.pop()
        tree.append(pid)
        todo += children.get(pid, [])
    return tree


def _status_kb(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM [kB] of a process (empty when it is gone)."""
    out = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(("VmRSS:", "VmHWM:")):
                    key, value = line.split(":", 1)
                    out[key] = int(value.split()[0])
    except OSError:
        return {}
    return out


def _pss_kb(pid: int) -> int | None:
    """Proportional set size [kB] from /proc/<pid>/smaps_rollup, or None when not readable."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _name(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace").strip()[:200]
    except OSError:
        return "?"


def measure_command(
    cmd: Sequence[str], *, interval: float = 0.2, env: dict | None = None, cwd: str | Path | None = None
) -> dict:
    """Run ``cmd`` to its end, sampling its process tree's memory every ``interval`` [s].

    Returns:
        plain data: ``returncode``, ``wall_s`` [s], ``samples``, ``peak_rss_sum_mb``,
        ``peak_pss_sum_mb`` (None when smaps_rollup is not readable),
        ``peak_processes`` (largest tree size), ``peak_single_rss_mb`` and its process,
        ``peak_single_hwm_mb``, ``rusage_children_maxrss_mb`` [MiB = 1024^2 bytes]
        (the last over every child the calling process has waited for, not only this one).
    """
    t0 = time.perf_counter()
    proc = subprocess.Popen(list(cmd), env=env, cwd=cwd)
    peak_sum = peak_single = peak_hwm = 0
    peak_pss: int | None = None
    peak_single_name, peak_procs, samples, seen = "", 0, 0, set()
    while True:
        done = proc.poll() is not None
        if not done:
            tree = process_tree(proc.pid)
            seen.update(tree)
            total, pss_total, pss_ok = 0, 0, True
            for pid in tree:
                st = _status_kb(pid)
                rss = st.get("VmRSS", 0)
                total += rss
                peak_hwm = max(peak_hwm, st.get("VmHWM", 0))
                if rss > peak_single:
                    peak_single, peak_single_name = rss, _name(pid)
                pss = _pss_kb(pid)
                if pss is None:
                    pss_ok = False
                else:
                    pss_total += pss
            if pss_ok:
                peak_pss = max(peak_pss or 0, pss_total)
            peak_sum = max(peak_sum, total)
            peak_procs = max(peak_procs, len(tree))
            samples += 1
        if done:
            break
        try:
            proc.wait(timeout=interval)
        except subprocess.TimeoutExpired:
            pass
    wall = time.perf_counter() - t0
    maxrss_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # kB on Linux

    def mb(kb):
        return None if kb is None else kb / 1024.0

    return {
        "command": list(cmd),
        "returncode": proc.returncode,
        "wall_s": wall,
        "interval_s": interval,
        "samples": samples,
        "processes_seen": len(seen),
        "peak_processes": peak_procs,
        "peak_rss_sum_mb": mb(peak_sum),
        "peak_pss_sum_mb": mb(peak_pss),
        "peak_single_rss_mb": mb(peak_single),
        "peak_single_process": peak_single_name,
        "peak_single_hwm_mb": mb(peak_hwm),
        "rusage_children_maxrss_mb": mb(maxrss_kb),
    }


def reproduce_command(out: Path, *, quick: bool, jobs: int | None) -> list[str]:
    """``exo-pin reproduce --out OUT [--quick] [--jobs N]`` with this interpreter."""
    cmd = [
        sys.executable,
        "-c",
        "import sys; from exo_pin.cli import main; sys.exit(main(sys.argv[1:]))",
        "reproduce",
        "--out",
        str(out),
    ]
    if quick:
        cmd.append("--quick")
    if jobs is not None:
        cmd += ["--jobs", str(jobs)]
    return cmd


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="reproduce's output folder (default out/reproduce[-quick])")
    parser.add_argument("--quick", action="store_true", help="exo-pin reproduce --quick (1 s runs)")
    parser.add_argument("--jobs", type=int, help="exo-pin reproduce --jobs N (default: its own)")
    parser.add_argument("--interval", type=float, default=0.2, help="memory sampling period [s]")
    parser.add_argument(
        "--json", type=Path, help="where to write the figures (default OUT/reproduce_wall.json)"
    )
    args = parser.parse_args(argv)
    out = (args.out or Path("out") / ("reproduce-quick" if args.quick else "reproduce")).resolve()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    cmd = reproduce_command(out, quick=args.quick, jobs=args.jobs)
    result = measure_command(cmd, interval=args.interval, env=env, cwd=ROOT)
    result.update(
        {
            "quick": args.quick,
            "jobs": args.jobs,
            "out": str(out),
            "machine": {
                "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "platform": platform.platform(),
                "cpu_count": os.cpu_count(),
                "python": platform.python_version(),
            },
        }
    )
    print(f"exo-pin reproduce{' --quick' if args.quick else ''}: exit {result['returncode']}")
    print(f"  wall time                      {result['wall_s']:8.1f} s")
    print(
        f"  peak RSS, whole tree (sum)     {result['peak_rss_sum_mb']:8.1f} MiB"
        f"  ({result['peak_processes']} processes at most, {result['samples']} samples)"
    )
    if result["peak_pss_sum_mb"] is not None:
        print(f"  peak PSS, whole tree (sum)     {result['peak_pss_sum_mb']:8.1f} MiB")
    print(
        f"  peak RSS, one process          {result['peak_single_rss_mb']:8.1f} MiB  ({result['peak_single_process']})"
    )
    print(f"  peak VmHWM, one process        {result['peak_single_hwm_mb']:8.1f} MiB")
    print(f"  getrusage children maxrss      {result['rusage_children_maxrss_mb']:8.1f} MiB")
    path = args.json or out / "reproduce_wall.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2))
    print(f"wrote {path}")
    return int(result["returncode"] != 0)


if __name__ == "__main__":
    raise SystemExit(main())
