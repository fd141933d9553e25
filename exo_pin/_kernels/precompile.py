"""The compiled loop's kernels compiled on two cores on a first run.

numba compiles in one process, under one lock. A cold ``exo-pin run`` of a built-in cascade
spends nearly all its time compiling the compiled loop's call tree (benchmarks/README.md, item
4). :func:`start` launches a helper process (``python -m exo_pin._kernels.precompile``) that
compiles one share of the tree, :data:`HELPER_SHARE`: the plant's simulator step and C2's
allocation. It writes them into numba's on-disk cache while this process goes on with the
run's set-up, which compiles the reduced model. :func:`finish`, called just before the loop's
kernel compiles, compiles this process's share, :data:`MAIN_SHARE` (FARC's update and
differentiator, the cascade's tick, whose C2 part calls that reduced model, and the log row),
then waits for the helper. numba then compiles the loop's kernel and loads the helper's
share from the cache.

Nothing depends on the helper. If it fails, is slow (it gets :data:`HELPER_TIMEOUT_S`) or is
not started (a warm cache, or ``EXO_PIN_PRECOMPILE=0``), this process compiles what is missing
itself, as without this module. The results do not depend on which process compiled a kernel:
both compile the same source with the same options.

The signatures are those the compiled loop compiles for the packaged plant and the built-in
cascades (one loop kernel for all of them): ``_loop_signatures.py``, written by ``python -m
exo_pin._kernels.precompile --record`` (LSP and DSP FARC+C2 runs in a fresh cache);
tests/test_precompile.py checks that runs against the helper's cache compile exactly those. A
signature that no longer matches costs time, never a result: the helper then compiles a
kernel no one loads.
"""

from __future__ import annotations

import atexit
import importlib
import os
import subprocess
import sys
import time
from pathlib import Path

from .cache import index_file

__all__ = ["HELPER_SHARE", "MAIN_SHARE", "finish", "start"]

# The helper's share, in the order it compiles them (C2's allocation first: this process's
# share calls it), with what they call. Only kernels that this process's share or the loop's
# kernel call directly: numba loads exactly those from the cache (their callees come inside
# them), which is also what makes their signatures observable to --record.
HELPER_SHARE = (
    "allocation:solve_stacked",
    "arc:_project",
    "arc:arc_after_allocation",
    "arc:_double_support_rows",
    "arc:arc_before_allocation",
    "plant:stage_views",
    "plant:planar_sim_step_in",
)
# This process's share, compiled by finish() before it waits for the helper: the cascade's
# tick with FARC's update and differentiator (here, so that the helper is done before this
# process needs it: the cold run's timeline in benchmarks/README.md), and the log row.
MAIN_SHARE = (
    "intent:farc_intent",
    "filters:filter_step",
    "filters:filtered_difference",
    "loop:cascade_tick",
    "loop:_log_row",
)
HELPER_TIMEOUT_S = 300.0
_ENV_SWITCH = "EXO_PIN_PRECOMPILE"

_helper: subprocess.Popen | None = None


def _dispatcher(name: str):
    module, function = name.split(":")
    return getattr(importlib.import_module(f"exo_pin._kernels.{module}"), function)


def _signatures(name: str) -> list:
    """The recorded numba signatures of kernel ``name`` ("module:function")."""
    from numba.core import types

    from ._loop_signatures import SIGNATURES

    return [eval(text, vars(types)) for text in SIGNATURES.get(name, ())]


def _cached(dispatcher, sig) -> bool:
    """Whether this process holds ``dispatcher`` compiled for ``sig``, or numba's on-disk cache
    holds it (its index file exists: some signature of it is cached, in practice this one)."""
    return tuple(sig) in dispatcher.overloads or index_file(dispatcher.py_func).is_file()


def _missing(names) -> list[tuple[object, object]]:
    """(dispatcher, signature) of ``names``' kernels not compiled yet, in order."""
    out = []
    for name in names:
        dispatcher = _dispatcher(name)
        out += [(dispatcher, sig) for sig in _signatures(name) if not _cached(dispatcher, sig)]
    return out


def start() -> bool:
    """Launch the helper process when the helper's share is not cached (and
    ``EXO_PIN_PRECOMPILE`` is not ``0``); returns whether it was launched. Idempotent."""
    global _helper
    if _helper is not None or os.environ.get(_ENV_SWITCH, "1") == "0":
        return False
    try:
        if not _missing(HELPER_SHARE):
            return False
        import numba

        env = dict(os.environ)
        if numba.config.CACHE_DIR:
            env["NUMBA_CACHE_DIR"] = str(numba.config.CACHE_DIR)
        env[_ENV_SWITCH] = "0"
        _helper = subprocess.Popen(
            [sys.executable, "-m", "exo_pin._kernels.precompile"],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=str(Path(__file__).resolve().parents[2]),  # this exo_pin first on the helper's path
        )
        atexit.register(_stop_helper)
    except Exception:
        _helper = None
        return False
    return True


def finish() -> None:
    """Compile this process's share, then wait for the helper (if one was launched)."""
    global _helper
    helper, _helper = _helper, None
    if helper is None:
        return
    _compile_share(MAIN_SHARE)
    try:
        helper.wait(timeout=HELPER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        helper.kill()
        helper.wait()


def _stop_helper() -> None:
    """At exit: stop a helper this process no longer waits for (a run that failed before its
    loop compiled). numba writes a cache file under a temporary name and renames it, so a
    stopped helper leaves no partial kernel behind."""
    global _helper
    helper, _helper = _helper, None
    if helper is not None and helper.poll() is None:
        helper.kill()
        helper.wait()


def _compile_share(names) -> None:
    for dispatcher, sig in _missing(names):
        dispatcher.compile(sig)


def _record(path: Path) -> None:
    """Write ``_loop_signatures.py`` from this process's compiled kernels."""
    lines = [
        '"""The numba signatures the compiled loop compiles (packaged plant, built-in cascades).',
        "",
        "Written by ``python -m exo_pin._kernels.precompile --record`` after a run; do not edit.",
        '"""',
        "",
        "SIGNATURES = {",
    ]
    for name in (*HELPER_SHARE, *MAIN_SHARE):
        sigs = _dispatcher(name).signatures
        lines.append(f"    {name!r}: (")
        lines += [f"        {repr(tuple(sig))!r}," for sig in sigs]
        lines.append("    ),")
    lines.append("}")
    path.write_text("\n".join(lines) + "\n")


def main(argv: list[str]) -> int:
    """``python -m exo_pin._kernels.precompile``: compile the helper's share (what :func:`start`
    runs); ``--record [FILE]``: write the signatures the compiled loop compiles (LSP and DSP
    FARC+C2 runs in a process with an empty cache of its own, so that every kernel compiles
    there) to FILE (default: this package's ``_loop_signatures.py``)."""
    if argv[:1] == ["--record"]:
        import tempfile

        out = argv[1] if len(argv) > 1 else str(Path(__file__).with_name("_loop_signatures.py"))
        with tempfile.TemporaryDirectory(prefix="exo_pin-record-") as scratch:
            env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(scratch) / "numba"), _ENV_SWITCH: "0"}
            cmd = [sys.executable, "-m", "exo_pin._kernels.precompile", "--record-here", out, scratch]
            done = subprocess.run(cmd, env=env, cwd=str(Path(__file__).resolve().parents[2]))
        if done.returncode == 0:
            print(f"wrote {out}")
        return done.returncode
    if argv[:1] == ["--record-here"]:
        from exo_pin.cli import main as cli

        out, scratch = argv[1], Path(argv[2])
        for scenario in ("set2_lsp", "set2_dsp"):
            args = ["run", scenario, "--controller", "FARC+C2", "--set", "duration_s=0.01", "--no-progress"]
            if cli([*args, "--out", str(scratch / scenario)]) != 0:
                return 1
        _record(Path(out))
        return 0
    t0 = time.perf_counter()
    _compile_share(HELPER_SHARE)
    print(f"compiled in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
