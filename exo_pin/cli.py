"""The ``exo-pin`` command line.

    exo-pin info [--urdf FILE]
    exo-pin list [--dir DIR]
    exo-pin run SCENARIO [--controller NAME] [--set KEY=VALUE ...] [--urdf FILE] [--out DIR]
    exo-pin reproduce [--out DIR] [--quick] [--jobs N] [--urdf FILE]
    exo-pin sweep SPEC.toml [--backend local|dask] [--workers N] [--urdf FILE] [--out DIR]
    exo-pin walk [--steps N] [--walk-speed M_PER_S] [--out DIR] [--html FILE] [--viz] [--speed X] [--urdf FILE]
    exo-pin view LOG.npz [--html OUT.html]     (also: python -m exo_pin.viz LOG.npz ...)

Exit codes: 0 done, 2 bad input (one-line message ``exo-pin: error: ...``, no traceback),
1 a run failed (its error on one line; the other runs still complete and are written) or a
file could not be written (what was written before is kept), 130 Ctrl-C, 143 SIGTERM (the
log so far kept, metrics.json marked ``"status": "interrupted"``); see :mod:`exo_pin.cli_guard`.
Every path and number option is checked before any simulation starts.
"""

from __future__ import annotations

import argparse
import os
import sys
import zipfile
from pathlib import Path

import numpy as np

from . import __version__, cli_guard
from .exceptions import (
    ExoPinError,
    FileMissingError,
    ParameterError,
    ScenarioError,
    SimulationInterrupted,
    interrupt_behind,
)


def _cmd_info(args: argparse.Namespace) -> int:
    from .model import ExoModel, joints_from_paper

    exo = ExoModel.from_urdf(args.urdf)
    print(exo)
    print(f"URDF: {exo.urdf_path}")
    print(f"{'body':<10} {'mass [kg]':>9}")
    for name, inertia in zip(exo.body_names, exo.model.inertias[3:], strict=True):
        print(f"{name:<10} {inertia.mass:9.2f}")
    q = exo.configuration(joints_from_paper([-2, 0.5, -0.3, 0.3, -0.5, 2]))
    poses = exo.frame_poses(q, ["l_sole", "r_sole", "back", "r_cuff"])
    print("Paper Set 1 left-support stance (t = 0 centre values):")
    for name, p in poses.items():
        print(f"  {name:<7} x={p.x:+.3f} m  y={p.y:+.3f} m  theta={np.degrees(p.theta):+6.1f} deg")
    G = exo.terms(q, np.zeros(9)).G
    print("  gravity torques q1..q6 [N m]: " + " ".join(f"{g:+.1f}" for g in G[3:]))
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from .scenarios import available_scenarios, load_scenario

    if args.dir is not None and not Path(args.dir).is_dir():
        raise ParameterError(f"--dir {args.dir!r}: expected a folder of scenario files")
    found = available_scenarios(args.dir)
    if not found:
        print(
            f"exo-pin: error: no scenario files (*.toml) in {args.dir or 'the packaged scenarios'}",
            file=sys.stderr,
        )
        return 2
    width = max(len(name) for name in found)
    status = 0
    for name, path in found.items():
        try:
            s = load_scenario(path)
        except ExoPinError as err:
            print(f"{name:<{width}}  INVALID: {err}")
            status = 2
            continue
        print(
            f"{name:<{width}}  {s.phase} {s.task:<11} {', '.join(s.controllers):<17} {s.duration_s:g} s  {s.description}"
        )
    return status


def _load(args: argparse.Namespace):
    from .scenarios import find_scenario, load_scenario

    overrides = list(args.set or [])
    if args.controller:
        overrides.append("controllers=[" + ", ".join(f'"{c}"' for c in args.controller) + "]")
    try:
        return cli_guard.with_urdf(load_scenario(find_scenario(args.scenario), overrides), args)
    except ScenarioError as err:
        if args.controller and err.key == "controllers":  # name the option the user typed
            typed = " ".join(f"--controller {c}" for c in args.controller)
            raise ScenarioError(f"{typed}", "", err.problem) from None
        raise


def _cmd_run(args: argparse.Namespace) -> int:
    from .scenario_run import run_scenario

    scenario = _load(args)
    out = cli_guard.check_output_folder(args.out, Path("out") / scenario.name)
    if args.dry_run:
        print(cli_guard.run_plan_summary(scenario, out))
        return 0
    result = run_scenario(scenario, out, progress=None if args.progress else False, echo=_echo)
    for rec in result.records:
        if rec.failed:
            print(f"exo-pin: run {scenario.name} {rec.controller} failed: {rec.error}", file=sys.stderr)
    if result.figure_error:
        print(f"exo-pin: {scenario.name}: {result.figure_error}", file=sys.stderr)
    print(f"wrote {result.metrics_path}" + (f" and {result.figure_path}" if result.figure_path else ""))
    return 1 if result.failed else 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduction import reproduce

    out = cli_guard.check_output_folder(
        args.out, Path("out") / ("reproduce-quick" if args.quick else "reproduce")
    )
    result = reproduce(
        out, quick=args.quick, jobs=args.jobs, progress=args.progress, urdf=cli_guard.urdf_path(args)
    )
    for rec in result.records:
        if rec.failed:
            print(f"exo-pin: run {rec.scenario} {rec.controller} failed: {rec.error}", file=sys.stderr)
    for name, err in result.figure_errors.items():
        print(f"exo-pin: figure of {name} failed: {err}", file=sys.stderr)
    print(
        f"wrote {result.metrics_path}, {result.report_path} and {len(result.figures)} figures "
        f"in {result.wall_time_s:.0f} s"
    )
    return 1 if result.failed else 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import load_sweep, run_sweep

    spec = cli_guard.sweep_with_urdf(load_sweep(args.spec), args)
    out = cli_guard.check_output_folder(args.out, Path("out") / f"sweep-{Path(args.spec).stem}")
    if args.dry_run:
        print(cli_guard.sweep_plan_summary(args.spec, spec, out, args.scheduler, args.max_runs))
        return 0
    result = run_sweep(
        spec,
        out,
        backend=args.backend,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=args.progress,
        echo=None if args.progress else _echo,
        max_runs=args.max_runs,
        worker_timeout_s=args.worker_timeout,
        command=f"exo-pin sweep {args.spec}",
    )
    if result.figure_error:
        print(f"exo-pin: sweep: {result.figure_error}", file=sys.stderr)
    n_failed, n_lost = len(result.failed_ids) - len(result.lost_ids), len(result.lost_ids)
    print(
        f"wrote {result.results_path} ({len(result.runs)} runs: {len(result.ran)} ran, "
        f"{len(result.skipped)} from before, {n_failed} failed"
        + (f", {n_lost} lost (their worker died; run again to retry them)" if n_lost else "")
        + f"), {result.json_path}"
        + (f" and {result.figure_path}" if result.figure_path else "")
        + f" in {result.wall_time_s:.0f} s"
    )
    return 1 if result.failed or result.figure_error else 0


def _cmd_walk(args: argparse.Namespace) -> int:
    from .cli_walk import walk_parameters

    params = walk_parameters(args)
    out = cli_guard.check_output_folder(args.out, Path("out") / "walk")
    html = cli_guard.check_output_file(args.html, "--html")
    exo, hydraulics = cli_guard.walk_models(args)
    from .io import output_folder_lock

    with output_folder_lock(out, "exo-pin walk"):
        return _walk_into(args, params, out, html, exo, hydraulics)


def _walk_into(args: argparse.Namespace, params, out: Path, html: Path | None, exo, hydraulics) -> int:
    """``exo-pin walk`` once its options are checked and ``out`` is locked."""
    from .walk import run_walk

    result = run_walk(
        params,
        out_dir=out,
        progress=None if args.progress else False,
        echo=_echo,
        exo=exo,
        hydraulics=hydraulics,
    )
    m = result.metrics
    written = [str(out / "metrics.json"), str(out / "log.npz")]
    try:
        from .plots import walk_figure

        fig_path = walk_figure(result.log, out / "walk.png")
        written.append(str(fig_path))
    except Exception as err:  # a figure failure must not hide the run's result
        print(f"exo-pin walk: figure failed: {_one_line(err)}", file=sys.stderr)
    if html is not None:
        from .viz import export_html

        page = export_html(result.log, exo, html, human=result.human, speed=args.speed, title=_walk_title(m))
        written.append(str(page))
    back_rms = ", ".join(f"{x:.1f}" for x in m["force_rms"]["back"])
    back_max = ", ".join(f"{x:.1f}" for x in m["force_max"]["back"])
    print(
        f"steps {m['steps_completed']}/{params.steps}; back force RMS [{back_rms}] max [{back_max}] N, N, N m; "
        f"min normal force {m['min_normal_force_N']:.1f} N; feasibility violations (negative normal "
        f"force) {m['feasibility_violations']}; friction violations {m['friction_violations']}, centre of "
        f"pressure outside the foot {m['cop_violations']} of {m['samples_on_ground']} samples; "
        f"constraint residual max {m['constraint_residual_max']:.1e}"
    )
    if "hydraulic_power_mean_W" in m:
        speed = m.get("mean_speed_m_per_s")
        print(
            f"mean speed {speed if speed is None else f'{speed:.3f}'} m/s; payload {m['payload_kg']:g} kg, "
            f"wearer {m['wearer_mass_kg']:g} kg; hydraulic power mean {m['hydraulic_power_mean_W']:.0f} W, "
            f"peak {m['hydraulic_power_peak_W']:.0f} W; back force |F| RMS {m['back_force_rms_N']:.1f} N"
        )
    print("wrote " + ", ".join(written))
    if args.viz:
        from .viz import show_live

        show_live(result.log, exo, human=result.human, speed=args.speed, hold=True, print_fn=_live_print)
    if result.error is not None:
        print(f"exo-pin walk: run failed: {result.error}", file=sys.stderr)
        return 1
    return 0


def _walk_title(metrics: dict) -> str:
    pack = f", {metrics['payload_kg']:g} kg pack" if metrics.get("payload_kg") else ""
    return f"exo_pin walk: {metrics['steps_completed']} steps, FARC+C2{pack}"


def _html_target(prog: str, html: Path | None) -> bool:
    """False (and the one-line error printed) when ``--html`` names an existing folder."""
    if html is not None and html.is_dir():
        print(f"{prog}: error: --html {html} is a folder; expected a file name", file=sys.stderr)
        return False
    return True


def _cmd_view(args: argparse.Namespace) -> int:
    from .model import ExoModel
    from .results import SimulationLog
    from .viz import VizOptions, export_html, show_live

    if not _html_target(args.prog, args.html):
        return 2
    cli_guard.check_input_file("log", args.log)
    if not args.log.is_file():
        raise FileMissingError("log", args.log)
    try:
        log = SimulationLog.load_npz(args.log)
    except (ValueError, KeyError, OSError, zipfile.BadZipFile) as err:
        raise ParameterError(f"{args.log}: not a log.npz of a simulation run ({_one_line(err)})") from err
    exo = ExoModel.from_urdf(args.urdf)
    options = VizOptions(force_scale=args.force_scale)
    if args.html is not None:
        out = export_html(log, exo, args.html, fps=args.fps, speed=args.speed, options=options)
        print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB)")
    else:
        show_live(
            log,
            exo,
            speed=args.speed,
            fps=args.fps,
            options=options,
            wait_for_browser=not args.no_wait,
            loop=args.loop,
            hold=True,
            print_fn=_live_print,
        )
    return 0


def _live_print(msg: str) -> None:
    """The live viewer's status lines, on stdout at once (the URL must reach a pipe too)."""
    print(msg, flush=True)


_VIEW_DESCRIPTION = (
    "Show a saved log (a log.npz written by exo-pin run, walk or reproduce) in a live meshcat viewer: "
    "it starts a meshcat server, prints the address to open in a browser and plays the run in real "
    "time once a browser is connected, and again whenever the page is reloaded (or Enter is pressed), "
    "until Ctrl-C or SIGTERM stops it. With --html it writes a self-contained HTML page that plays the "
    "run with no server instead (play/pause and a time slider on the page)."
)
_VIEW_EPILOG = (
    "Examples: exo-pin view out/walk/log.npz;  exo-pin view out/walk/log.npz --html out/walk/walk.html"
)


def _add_view_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG.npz", type=Path, help="a log.npz written by a simulation run")
    parser.add_argument(
        "--html", metavar="OUT.html", type=Path, default=None, help="write a self-contained HTML page instead"
    )
    parser.add_argument(
        "--urdf", type=Path, default=None, help="URDF file (default: the packaged exoskeleton)"
    )
    cli_guard.number_option(
        parser, "--fps", cli_guard.positive_float, 30.0, "FPS", "frames per second (default 30)"
    )
    cli_guard.number_option(
        parser, "--speed", cli_guard.positive_float, 1.0, "X", "playback speed factor (default 1)"
    )
    cli_guard.number_option(
        parser,
        "--force-scale",
        cli_guard.positive_float,
        1e-3,
        "M_PER_N",
        "arrow length per newton of interaction force [m/N] (default 0.001)",
    )
    parser.add_argument("--no-wait", action="store_true", help="live: play without waiting for a browser")
    parser.add_argument("--loop", action="store_true", help="live: replay until Ctrl-C")
    parser.set_defaults(func=_cmd_view, prog=parser.prog)


def _echo(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _add_worker_count(parser: argparse.ArgumentParser, flag: str) -> None:
    parser.add_argument(
        flag,
        type=cli_guard.worker_count_option,
        default=None,
        metavar="N",
        help=f"worker processes (default: the number of CPUs, {os.cpu_count()} here; at most 256)",
    )


def _add_output_options(parser: argparse.ArgumentParser, default_out: str) -> None:
    """``--out DIR`` (default ``default_out``) and ``--no-progress``."""
    parser.add_argument("--out", metavar="DIR", default=None, help=f"output folder (default: {default_out})")
    parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``exo-pin run: error: ...`` (exit 2), usage on --help only."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``exo-pin`` parser: one sub-command per ``_cmd_<name>`` function (``args.func``)."""
    parser = _Parser(
        prog="exo-pin",
        description="Walking hydraulic lower-limb exoskeleton: multiphase dynamics and force control.",
        epilog="Exit codes: 0 done, 2 bad input, 1 a run failed (the other runs still complete).",
    )
    parser.add_argument("--version", action="version", version=f"exo-pin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    def command(name: str, func, summary: str, description: str, epilog: str | None = None):
        p = sub.add_parser(name, help=summary, description=description, epilog=epilog)
        p.set_defaults(func=func)
        return p

    info = command("info", _cmd_info, "summarise the exoskeleton model", "Summarise the model.")
    info.add_argument("--urdf", default=None, help="URDF file (default: the packaged exoskeleton)")

    lst = command(
        "list",
        _cmd_list,
        "list the available scenarios",
        "List the scenario files, one line each: name, phase, task, controllers, duration, description.",
    )
    lst.add_argument(
        "--dir", default=None, help="folder of scenario files (default: the packaged scenarios/)"
    )

    run = command(
        "run",
        _cmd_run,
        "run one scenario",
        "Run every controller of a scenario; write log_<controller>.npz, metrics.json and "
        "the figure (PNG) into DIR.",
        "Examples: exo-pin run set2_lsp --set duration_s=2 --out out/try;  "
        "exo-pin run my_scenario.toml --controller FARC+C2 --set interface.damping_translational_Ns_per_m=50",
    )
    run.add_argument(
        "scenario", metavar="SCENARIO", help="a scenario name (see `exo-pin list`) or a .toml path"
    )
    run.add_argument(
        "--controller",
        action="append",
        metavar="NAME",
        help="run only this controller (repeatable); one of C1, C2 (tracking), FARC+C1, FARC+C2 (interaction)",
    )
    run.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario key, dotted for tables (repeatable), e.g. duration_s=2 or "
        "interface.damping_translational_Ns_per_m=50; validated like the file",
    )
    run.add_argument(
        "--dry-run",
        action="store_true",
        help="check the scenario and the options, print the cost, run nothing",
    )
    cli_guard.add_urdf_option(run)
    _add_output_options(run, "out/<scenario>")

    rep = command(
        "reproduce",
        _cmd_reproduce,
        "run the paper's Sets 1-4 and write metrics.json, the figures and report.md",
        "Run Sets 1-4 for LSP and DSP: C1 vs C2 (Set 1), FARC+C1 vs FARC+C2 (Sets 2-4); 16 runs in "
        "a process pool. Writes DIR/metrics.json, DIR/fig5_set1_lsp.png ... fig12_set4_dsp.png, DIR/report.md "
        "and the logs in DIR/logs/.",
    )
    rep.add_argument(
        "--quick", action="store_true", help="1 s runs, steady window from 0.5 s (instead of 8 s from 4 s)"
    )
    _add_worker_count(rep, "--jobs")
    cli_guard.add_urdf_option(rep)
    _add_output_options(rep, "out/reproduce or out/reproduce-quick")

    swp = command(
        "sweep",
        _cmd_sweep,
        "run a parameter sweep of a scenario or of the walk (grid or random) on a process pool or dask",
        "Run every (parameter values, controller) of a sweep spec (TOML: scenario, controllers, "
        'mode = grid|random, [parameters] of dotted scenario keys; or task = "walk" and the walk\'s keys, '
        "speed_m_per_s, payload_kg, wearer_mass_kg, mu, ...; see exo_pin.sweep). Writes DIR/results.csv "
        "(one row per run, updated after every run), DIR/sweep.json and DIR/summary.png; re-running skips "
        "the runs already in DIR/results.csv.",
        "Examples: exo-pin sweep sweeps/example.toml --workers 2 --out out/sweep-example;  "
        "exo-pin sweep sweeps/walk_speed_payload.toml",
    )
    swp.add_argument("spec", metavar="SPEC.toml", help="the sweep spec")
    swp.add_argument(
        "--backend",
        choices=("local", "dask"),
        default="local",
        help="local process pool (default) or dask.distributed",
    )
    swp.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="dask: an existing scheduler (e.g. tcp://host:8786); default a LocalCluster of --workers",
    )
    _add_worker_count(swp, "--workers")
    cli_guard.add_sweep_limit_options(swp)
    cli_guard.add_urdf_option(swp)
    _add_output_options(swp, "out/sweep-<spec>")

    wlk = command(
        "walk",
        _cmd_walk,
        "walk N steps through the whole gait sequence under FARC+C2",
        "The human walks N steps (the Winter gait adapted to the exoskeleton's phases); the "
        "exoskeleton follows under FARC+C2 through LSP, RHS, DSP, LTO, RSP, LHS, DSP, RTO, ..., switching "
        "phases on its foot switches. Writes DIR/log.npz, DIR/metrics.json and DIR/walk.png (phases, back "
        "interaction force, joint angles).",
        "Example: exo-pin walk --steps 6 --out out/walk --html out/walk/walk.html",
    )
    from .cli_walk import add_walk_arguments

    add_walk_arguments(wlk)
    cli_guard.add_urdf_option(wlk)
    cli_guard.add_hydraulics_option(wlk)
    _add_output_options(wlk, "out/walk")

    view = command(
        "view",
        _cmd_view,
        "show a saved log in a live meshcat viewer, or export it as an HTML page",
        _VIEW_DESCRIPTION,
        _VIEW_EPILOG,
    )
    _add_view_arguments(view)
    return parser


def main(argv: list[str] | None = None) -> int:
    """``exo-pin COMMAND ...``: run one command; returns the exit code (0 done, 2 bad input,
    1 a run failed)."""
    return _run(build_parser(), argv)


def view_main(argv: list[str] | None = None) -> int:
    """``python -m exo_pin.viz LOG.npz [--html OUT.html]``: the ``view`` command on its own."""
    parser = _Parser(prog="python -m exo_pin.viz", description=_VIEW_DESCRIPTION, epilog=_VIEW_EPILOG)
    _add_view_arguments(parser)
    return _run(parser, argv)


def _run(parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    """Parse ``argv`` and run the chosen command, turning errors into one line and an exit code."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # --help, --version, or a usage error (already printed)
        return int(exit_.code or 0) if not isinstance(exit_.code, str) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        with cli_guard.signals_as_interrupts():  # SIGTERM, SIGHUP: like Ctrl-C
            return args.func(args)
    except (KeyboardInterrupt, SimulationInterrupted) as err:
        print(f"{parser.prog}: {cli_guard.interrupt_message(err)}", file=sys.stderr)
        return cli_guard.exit_code(err)
    except SystemError as err:  # a signal inside a compiled call outside the simulator
        stop = interrupt_behind(err)
        if stop is None:
            raise
        print(f"{parser.prog}: {cli_guard.interrupt_message(stop)}", file=sys.stderr)
        return cli_guard.exit_code(stop)
    except ExoPinError as err:
        print(f"{parser.prog}: error: {_one_line(err)}", file=sys.stderr)
        return cli_guard.exit_code(err)
    except BrokenPipeError:  # e.g. piped into `head`
        return 0
    except OSError as err:  # an input that cannot be read (a failed write is an OutputWriteError: 1)
        print(f"{parser.prog}: error: {_one_line(err)}", file=sys.stderr)
        return 2


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


if __name__ == "__main__":
    sys.exit(main())
