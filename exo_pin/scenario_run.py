"""Every controller of one scenario into an output folder (``exo-pin run``):
:func:`run_scenario` and its :class:`ScenarioResult`.

The folder is locked meanwhile (:func:`exo_pin.io.output_folder_lock`). ``metrics.json``'s
``status`` is ``running`` from the start (an earlier run's logs and figure of these
controllers are removed then), then ``complete``, ``failed`` (a run stopped on a violated
invariant), ``interrupted`` (Ctrl-C or SIGTERM: the interrupted run's log so far is kept and
no further controller runs) or ``write_failed`` (with ``error``; what was written before is
kept). Each run is :func:`exo_pin.experiments.run_controller`.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .exceptions import OutputWriteError, SimulationInterrupted, one_line
from .io import output_folder_lock
from .results import write_json
from .scenarios import Scenario, build_human_motion

if TYPE_CHECKING:
    from .experiments import RunRecord

__all__ = ["ScenarioResult", "run_scenario"]


@dataclass
class ScenarioResult:
    """The outcome of ``exo-pin run``: the records, metrics.json's path and the figure's."""

    scenario: Scenario
    records: list[RunRecord]
    metrics_path: Path
    figure_path: Path | None
    figure_error: str | None = None

    @property
    def failed(self) -> bool:
        return any(r.failed for r in self.records) or self.figure_error is not None


def run_scenario(
    scenario: Scenario,
    out_dir: str | Path,
    *,
    progress: bool | None = None,
    echo: Callable[[str], None] | None = None,
) -> ScenarioResult:
    """Run every controller of a scenario (one after the other) and write into ``out_dir``:
    ``log_<controller>.npz`` per controller, ``metrics.json`` and the figure (PNG).

    The folder is locked meanwhile (:func:`exo_pin.io.output_folder_lock`). metrics.json's
    ``status`` is ``running`` from the start (an earlier run's logs and figure of these
    controllers are removed then), then ``complete``, ``failed`` (a run stopped on a violated
    invariant), ``interrupted`` (Ctrl-C, SIGTERM: the log so far is kept, no further
    controller runs) or ``write_failed`` (with ``error``; what was written before is kept).

    Args:
        scenario: the scenario. out_dir: output folder (created).
        progress: the simulator's progress bar (None: when a run takes over 2 s).
        echo: where to print one status line per step (None: silent).
    Raises:
        ExoPinError: bad input while building a run (nothing is simulated then);
            OutputFolderBusyError: another command writes into ``out_dir``; OutputWriteError.
        SimulationInterrupted, KeyboardInterrupt: Ctrl-C or SIGTERM, after metrics.json.
    """
    with output_folder_lock(out_dir, f"exo-pin run {scenario.name}") as folder:
        return _run_scenario_locked(scenario, folder, progress, echo)


def _run_scenario_locked(scenario: Scenario, out_dir: Path, progress, echo) -> ScenarioResult:
    from . import plots
    from ._kernels import precompile
    from .experiments import controller_slug, run_controller, run_meta

    precompile.start()  # a first run: the compiled loop's kernels compile on two cores
    say = echo or (lambda _msg: None)
    exo, hyd = scenario.model.build()
    motion = build_human_motion(scenario, exo)
    knee = motion.min_knee_flexion_rad
    say(
        f"{scenario.name}: {scenario.phase}, human motion reachable over {scenario.duration_s:g} s; "
        f"smallest knee flexion {math.degrees(knee):.1f} deg ({knee:.3f} rad)"
    )
    records: list[RunRecord] = []

    def write(status: str, **extra) -> Path:
        meta = run_meta(scenario, scenario=scenario.summary(), min_knee_flexion_rad=knee)
        runs = {r.controller: r.to_json(out_dir) for r in records}
        return write_json(out_dir / "metrics.json", {"status": status, **extra, "meta": meta, "runs": runs})

    write("running")
    for name in scenario.controllers:  # an earlier run's files of these controllers would look current
        (out_dir / f"log_{controller_slug(name)}.npz").unlink(missing_ok=True)
    (out_dir / plots.figure_name(scenario)).unlink(missing_ok=True)
    try:
        for name in scenario.controllers:
            say(f"{scenario.name} {name}: simulating {scenario.duration_s:g} s")
            log_path = out_dir / f"log_{controller_slug(name)}.npz"
            rec = run_controller(
                scenario, name, exo=exo, hydraulics=hyd, motion=motion, log_path=log_path, progress=progress
            )
            records.append(rec)
            say(
                f"{scenario.name} {name}: "
                + (f"FAILED: {rec.error}" if rec.failed else f"done in {rec.wall_time_s:.1f} s wall")
            )
    except (KeyboardInterrupt, SimulationInterrupted, OutputWriteError) as stop:
        records += [stop.record] if getattr(stop, "record", None) is not None else []
        with contextlib.suppress(OutputWriteError):  # it must not hide why the command stopped
            write("write_failed", error=str(stop)) if isinstance(stop, OutputWriteError) else write(
                "interrupted"
            )
        raise
    metrics_path = write("failed" if any(r.failed for r in records) else "complete")
    fig_path, fig_error = None, None
    try:
        fig_name, fig = plots.scenario_figure(
            scenario,
            {r.controller: r.log for r in records},
            {r.controller: r.error for r in records if r.error},
        )
        fig_path = plots.save_figure(fig, out_dir / fig_name)
    except Exception as err:  # a plotting problem must not lose the runs
        fig_error = one_line(f"figure: {type(err).__name__}: {err}")
        say(f"{scenario.name}: {fig_error}")
    return ScenarioResult(scenario, records, metrics_path, fig_path, fig_error)
