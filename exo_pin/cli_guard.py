"""What the ``exo-pin`` command line does around its commands: the checks of paths and number
options before any work (each message names the option and echoes what was typed), the
signals, and the exit codes.

Exit codes (:func:`exit_code`): 0 done; 1 a run failed, or a file could not be written (what
was written before is kept); 2 bad input (one line ``exo-pin: error: ...``, no traceback);
128 + the signal number when a signal stopped the command: 130 for Ctrl-C (SIGINT), 143 for
SIGTERM, 129 for SIGHUP. :func:`signals_as_interrupts` makes SIGTERM and SIGHUP behave like
Ctrl-C (they raise :class:`~exo_pin.exceptions.TerminationSignal`, a KeyboardInterrupt): the
simulator keeps its log, metrics.json says ``"status": "interrupted"``, a pool stops its
workers.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
from collections.abc import Iterator
from pathlib import Path

from . import limits
from .exceptions import (
    ExoPinError,
    FileMissingError,
    NotAFileError,
    ParameterError,
    SimulationInterrupted,
    TerminationSignal,
)

__all__ = [
    "MAX_CADENCE",
    "add_hydraulics_option",
    "add_sweep_limit_options",
    "add_urdf_option",
    "add_walk_load_options",
    "cadence_option",
    "check_input_file",
    "check_output_file",
    "check_output_folder",
    "check_walk_options",
    "exit_code",
    "fraction_option",
    "interrupt_message",
    "nonnegative_float",
    "nonnegative_int",
    "payload_option",
    "positive_float",
    "positive_int",
    "run_plan_summary",
    "signals_as_interrupts",
    "sweep_plan_summary",
    "sweep_with_urdf",
    "urdf_path",
    "walk_models",
    "with_urdf",
    "worker_count_option",
]

#: The fastest walk ``exo-pin walk --cadence`` accepts [steps/min] (racewalking is ~200).
MAX_CADENCE = 240.0
_HANDLED = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s)


def _raise_termination(signum, _frame) -> None:
    raise TerminationSignal(signum)


@contextlib.contextmanager
def signals_as_interrupts() -> Iterator[None]:
    """While the block runs, SIGTERM and SIGHUP raise :class:`TerminationSignal` in the main
    thread (outside it, or where signals cannot be set, nothing changes)."""
    previous = {}
    try:
        for sig in _HANDLED:
            previous[sig] = signal.signal(sig, _raise_termination)
    except ValueError:  # not the main thread
        pass
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def exit_code(err: BaseException) -> int:
    """The exit code of an error that ended a command (see the module docstring)."""
    if isinstance(err, KeyboardInterrupt) or hasattr(err, "signum"):
        return 128 + int(getattr(err, "signum", signal.SIGINT))
    if isinstance(err, ExoPinError):
        if err.exit_code is not None:
            return err.exit_code
        return 2 if isinstance(err, (ValueError, KeyError, FileNotFoundError)) else 1
    return 1


def interrupt_message(err: BaseException) -> str:
    """One line: which signal stopped the command (and, for a simulation, when and where its
    log so far is)."""
    if isinstance(err, SimulationInterrupted):
        return " ".join(str(err).split())  # "interrupted by SIGTERM at t=... s (log so far: ...)"
    return f"interrupted by {signal.Signals(int(getattr(err, 'signum', signal.SIGINT))).name}"


def check_output_folder(text: str | None, default: Path, option: str = "--out") -> Path:
    """The output folder of ``--out`` (``default`` when not given), checked before any work:
    not empty, not a file, and inside a folder that exists or can be created and written.

    Raises:
        ParameterError: naming the option and what was typed.
    """
    if text is None:
        path = default
    elif not str(text).strip():
        raise ParameterError(f"{option} {text!r}: expected a folder name, got an empty string")
    else:
        path = Path(text)
    if path.exists() and not path.is_dir():
        raise ParameterError(f"{option} {str(path)!r}: is a file; expected a folder (existing or new)")
    _check_writable_ancestor(option, path)
    return path


def check_output_file(text: str | None, option: str) -> Path | None:
    """The file of an option such as ``--html`` (None when not given): not empty, not a
    folder, its folder writable or creatable.

    Raises:
        ParameterError: naming the option and what was typed.
    """
    if text is None:
        return None
    if not str(text).strip():
        raise ParameterError(f"{option} {text!r}: expected a file name, got an empty string")
    path = Path(text)
    if path.is_dir():
        raise ParameterError(f"{option} {str(path)!r}: is a folder; expected a file name")
    _check_writable_ancestor(option, path.parent)
    return path


def _check_writable_ancestor(option: str, path: Path) -> None:
    """``path`` exists as a writable folder, or its nearest existing ancestor is one."""
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ParameterError(f"{option} {str(path)!r}: {probe} is a file, so the folder cannot be created")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ParameterError(f"{option} {str(path)!r}: {probe} is not writable")


def check_input_file(what: str, path: Path) -> Path:
    """``path`` names a file, not a folder (a missing one is the loader's to report)."""
    if path.is_dir():
        raise NotAFileError(what, path)
    return path


def check_walk_options(steps: int, cadence: float | None, pattern, dt: float) -> None:
    """``walk --steps/--cadence`` within the resource limits, before anything is built.

    Raises:
        ParameterError: naming the options as typed, the walk's length and the limit.
    """
    estimate = limits.estimate_walk(pattern.duration, dt)
    problem = estimate.problem()
    if problem is not None:
        typed = f"--steps {steps}" + (f" --cadence {cadence:g}" if cadence is not None else "")
        raise ParameterError(
            f"{typed}: a walk of {pattern.duration:.4g} s simulated ({estimate.plant_steps:.3g} plant steps) "
            f"{problem}"
        )


def add_sweep_limit_options(parser: argparse.ArgumentParser) -> None:
    """``exo-pin sweep``'s ``--max-runs``, ``--worker-timeout`` and ``--dry-run``."""
    most = f"(default {limits.MAX_SWEEP_RUNS}; at most {limits.HARD_MAX_SWEEP_RUNS})"
    number_option(parser, "--max-runs", positive_int, None, "N", f"allow a sweep of up to N runs {most}")
    number_option(
        parser, "--worker-timeout", _seconds, 60.0, "S", "dask: seconds to wait for a worker (default 60)"
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="check the spec and the options, count the runs; run nothing"
    )


def run_plan_summary(scenario, out: Path) -> str:
    """``exo-pin run --dry-run``'s line: what would run, where, and what each run costs."""
    cost = limits.estimate_run(scenario.duration_s, scenario.dt_s, scenario.log_every)
    return f"{scenario.name}: would run {', '.join(scenario.controllers)} into {out}; each {cost.summary()}"


def sweep_plan_summary(spec_text: str, spec, out: Path, scheduler: str | None, max_runs: int | None) -> str:
    """``exo-pin sweep --dry-run``'s line: the runs planned (so validated), how many
    ``out/results.csv`` holds already and how many would run.

    Raises:
        SweepError, SchedulerError: as the sweep itself would, before running anything.
    """
    from .sweep import plan_runs
    from .sweep.rows import read_results

    if scheduler is not None:
        from .sweep.dask_runner import check_scheduler_address

        check_scheduler_address(scheduler)
    runs = plan_runs(spec, max_runs=max_runs)
    _, rows = read_results(out / "results.csv")
    kept = {r.get("run_id") for r in rows if r.get("status") in ("ok", "failed")}
    todo = sum(1 for r in runs if r.run_id not in kept)
    return (
        f"{spec_text}: {len(runs)} runs, {len(runs) - todo} already in {out / 'results.csv'}, {todo} to run"
    )


# ----------------------------------------------------------------------------- argument types
def _checked(parse, accept, expected: str):
    """An argparse type: ``parse(text)`` (float or int), refused with ``expected ..., got '...'``
    unless ``accept(value)``."""

    def check(text: str):
        try:
            value = parse(text)
        except ValueError:
            value = None
        if value is None or not accept(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return check


#: argparse types (the CLI's numeric options); each refuses NaN and inf.
positive_float = _checked(float, lambda v: math.isfinite(v) and v > 0, "a positive number")
nonnegative_float = _checked(float, lambda v: math.isfinite(v) and v >= 0, "a number >= 0")
positive_int = _checked(int, lambda v: v >= 1, "a whole number >= 1")
nonnegative_int = _checked(int, lambda v: v >= 0, "a whole number >= 0")
#: ``walk --first-step-fraction``: a fraction in (0, 1].
fraction_option = _checked(float, lambda v: math.isfinite(v) and 0.0 < v <= 1.0, "a number in (0, 1]")
#: ``walk --cadence``: steps per minute in (0, :data:`MAX_CADENCE`].
cadence_option = _checked(
    float, lambda v: math.isfinite(v) and 0.0 < v <= MAX_CADENCE, f"steps per minute in (0, {MAX_CADENCE:g}]"
)
#: ``walk --payload``: kilograms in [0, :data:`exo_pin.walk.MAX_PAYLOAD_KG`] (100).
payload_option = _checked(float, lambda v: math.isfinite(v) and 0.0 <= v <= 100.0, "kilograms in [0, 100]")
#: ``--workers`` / ``--jobs``: a whole number in 1..:data:`exo_pin.limits.MAX_WORKERS`.
worker_count_option = _checked(
    int, lambda v: 1 <= v <= limits.MAX_WORKERS, f"a whole number in 1..{limits.MAX_WORKERS}"
)
_seconds = _checked(float, lambda v: math.isfinite(v) and v > 0, "a positive number of seconds")


def number_option(parser: argparse.ArgumentParser, flag: str, kind, default, metavar: str, help: str) -> None:
    """A numeric option: ``parser.add_argument(flag, type=kind, default=default, metavar=..., help=...)``,
    ``kind`` one of this module's checked argument types (:func:`positive_float`, ...)."""
    parser.add_argument(flag, type=kind, default=default, metavar=metavar, help=help)


def add_urdf_option(parser: argparse.ArgumentParser) -> None:
    """``--urdf FILE``: run on your own exoskeleton (run, walk, reproduce, sweep)."""
    parser.add_argument(
        "--urdf",
        type=Path,
        default=None,
        metavar="FILE",
        help="your own exoskeleton's URDF (default: the packaged one): six revolute joints about +z, the "
        "contact and interaction frames, and <joint>_pivot_parent / <joint>_pivot_child frames for the "
        "cylinders (models/hydraulics.toml keeps the hydraulic values)",
    )


def urdf_path(args: argparse.Namespace) -> Path | None:
    """The ``--urdf`` file made absolute, or None; FileMissingError when it does not exist."""
    urdf = getattr(args, "urdf", None)
    if urdf is None:
        return None
    if not urdf.is_file():
        raise FileMissingError("URDF file (--urdf)", urdf)
    return urdf.resolve()


def with_urdf(scenario, args: argparse.Namespace):
    """The scenario on the ``--urdf`` exoskeleton (the scenario's ``model.urdf``), checked."""
    urdf = urdf_path(args)
    return scenario if urdf is None else scenario.with_model(urdf)


def add_hydraulics_option(parser: argparse.ArgumentParser) -> None:
    """``--hydraulics FILE``: the walk on other cylinders and valves (a hydraulics.toml)."""
    parser.add_argument(
        "--hydraulics",
        type=Path,
        default=None,
        metavar="FILE",
        help="the cylinders' and valves' values (default: the packaged models/hydraulics.toml; "
        'models/hydraulics_sized.toml: the set sized for 1 m/s with a pack, docs/walk.md, "What the '
        'cylinders and valves would need"); the plant and the controller both use it',
    )


def walk_models(args: argparse.Namespace):
    """(exo, hydraulics) of ``exo-pin walk --urdf FILE --hydraulics FILE``, or (None, None) for
    the packaged ones."""
    urdf = urdf_path(args)
    hydraulics = getattr(args, "hydraulics", None)
    if urdf is None and hydraulics is None:
        return None, None
    if hydraulics is not None:
        if not hydraulics.is_file():
            raise FileMissingError("hydraulics file (--hydraulics)", hydraulics)
        hydraulics = hydraulics.resolve()
    from .scenarios import ModelSpec

    return ModelSpec(urdf, hydraulics).build()


def sweep_with_urdf(spec, args: argparse.Namespace):
    """The sweep spec with ``model.urdf`` fixed to the ``--urdf`` file (part of every run's id)."""
    urdf = urdf_path(args)
    if urdf is None:
        return spec
    from dataclasses import replace

    from .exceptions import SweepError

    if "model.urdf" in spec.parameters or "model.urdf" in spec.fixed:
        raise SweepError(spec.path, "model.urdf", "set in the spec already; drop --urdf or the key")
    return replace(spec, fixed={**spec.fixed, "model.urdf": str(urdf)})


def add_walk_load_options(parser: argparse.ArgumentParser) -> None:
    """``exo-pin walk``'s load and log options: ``--wearer-mass``, ``--payload``,
    ``--payload-unknown``, ``--log-rate``."""
    number_option(
        parser,
        "--wearer-mass",
        nonnegative_float,
        None,
        "KG",
        "the wearer's mass standing on the foot plates [kg], 0 for none (default 75 with --contact "
        "unilateral, 0 with --contact phase)",
    )
    number_option(
        parser,
        "--payload",
        payload_option,
        0.0,
        "KG",
        "a pack on the back frame [kg], 0..100, its centre of mass at the back frame, (-0.12, 0.35, 0) m in "
        "the pelvis frame (default 0: none)",
    )
    parser.add_argument(
        "--payload-unknown",
        action="store_true",
        help="the controller's model does not know the pack (default: it does)",
    )
    number_option(
        parser,
        "--log-rate",
        positive_float,
        1000.0,
        "HZ",
        "samples per second kept in the log, 10000 Hz divided by a whole number (default 1000; 10000: "
        "every control sample); the metrics are computed from the kept samples",
    )
