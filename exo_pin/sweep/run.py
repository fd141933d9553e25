"""Running a sweep (:func:`run_sweep`): plan the runs, skip those an earlier results.csv holds,
run the others on :mod:`exo_pin.sweep.runner`, rewrite results.csv and sweep.json after every
run and write summary.png (:func:`exo_pin.plots.sweep_summary_figure`).

The output folder is locked for the sweep (:func:`exo_pin.io.output_folder_lock`): a second
command into it stops at once with a clear error. ``sweep.json``'s ``summary.state`` is
``running`` while it runs (rewritten right after results.csv after every run, so that
after a kill -9 its counts are results.csv's, or lag them by the one run written last), then ``done``, ``interrupted`` (Ctrl-C, SIGTERM), ``write_failed`` (a full disk: the rows
written before are kept) or ``stopped`` (another error, e.g. the dask cluster lost its workers).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import limits, provenance
from ..exceptions import OutputWriteError, SweepError, one_line
from ..io import output_folder_lock
from ..results import write_json
from .plan import SweepRun, plan_runs
from .rows import (
    BASE_COLUMNS,
    STATUS_COLUMNS,
    execute_run,
    lost_run_row,
    main_metric,
    metric_columns,
    read_results,
    write_results,
)
from .runner import RunProgress, require_backend, run_tasks
from .spec import SweepSpec, load_sweep

__all__ = ["BACKENDS", "SweepResult", "run_sweep"]

#: The backends of ``exo-pin sweep --backend`` (:mod:`exo_pin.sweep.runner`).
BACKENDS: tuple[str, ...] = ("local", "dask")


@dataclass
class SweepResult:
    """The outcome of a sweep.

    Attributes:
        spec: the spec. runs: every planned run. rows: run id -> CSV row (strings), planned runs.
        ran: ids simulated now. skipped: ids taken from an earlier results.csv.
        results_path, json_path, figure_path: the files written (figure None if it failed).
        figure_error: the figure's problem on one line, or None.
        wall_time_s: of the whole sweep [s].
    """

    spec: SweepSpec
    runs: list[SweepRun]
    rows: dict[str, dict[str, str]]
    ran: list[str]
    skipped: list[str]
    results_path: Path
    json_path: Path
    figure_path: Path | None
    figure_error: str | None
    wall_time_s: float
    backend: str = "local"
    workers: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def failed_ids(self) -> list[str]:
        """Runs that are not ``ok``: failed, lost or never run."""
        return [r.run_id for r in self.runs if self.rows.get(r.run_id, {}).get("status") != "ok"]

    @property
    def lost_ids(self) -> list[str]:
        """Runs whose worker died on every retry (run again by a resumed sweep)."""
        return [r.run_id for r in self.runs if self.rows.get(r.run_id, {}).get("status") == "lost"]

    @property
    def failed(self) -> bool:
        return bool(self.failed_ids)


def _summary(
    spec: SweepSpec, runs, rows, ran, skipped, wall, backend, workers, state, scheduler=None
) -> dict[str, Any]:
    statuses = [rows.get(r.run_id, {}).get("status", "") for r in runs]
    metric = main_metric(spec.task)
    ok = [(r, rows[r.run_id]) for r in runs if rows.get(r.run_id, {}).get("status") == "ok"]
    best = None
    scored = [(float(row[metric]), r) for r, row in ok if row.get(metric)]
    if scored:
        value, r = min(scored, key=lambda x: x[0])
        best = {"run_id": r.run_id, "controller": r.controller, "params": r.params, metric: value}
    return {
        "state": state,
        "runs": len(runs),
        "ok": statuses.count("ok"),
        "failed": statuses.count("failed"),
        "lost": statuses.count("lost"),
        "pending": len(runs) - statuses.count("ok") - statuses.count("failed") - statuses.count("lost"),
        "ran_now": len(ran),
        "skipped_from_earlier": len(skipped),
        "backend": backend,
        "workers": workers if scheduler is None else None,
        "scheduler": scheduler,
        "wall_time_s": wall,
        "runs_per_minute": (60.0 * len(ran) / wall) if ran and wall > 0 else None,
        "main_metric": metric,
        "best": best,
        "failed_runs": {
            r.run_id: {
                "controller": r.controller,
                "params": r.params,
                "error": rows[r.run_id].get("error", ""),
            }
            for r in runs
            if rows.get(r.run_id, {}).get("status") in ("failed", "lost")
        },
    }


def _write_json(path: Path, spec: SweepSpec, summary: dict[str, Any]) -> Path:
    from .. import __version__

    doc = {
        "spec": spec.to_json(),
        **({"scenario": spec.scenario.summary()} if spec.scenario is not None else {}),
        "summary": summary,
        "columns": {
            "parameters": list(spec.parameters),
            "metrics": metric_columns(spec.task, spec.phase),
        },
        "exo_pin_version": __version__,
        "identity": {  # what the run ids hash besides each run's scenario (exo_pin.provenance)
            "code_version": provenance.code_version(),
            "model_files": provenance.model_files_digest(),
        },
    }
    return write_json(path, doc)


def _check_options(backend: str, workers: int | None, scheduler: str | None) -> int:
    """The backend options, checked before anything is planned; the number of workers."""
    if backend not in BACKENDS:
        raise SweepError("--backend", "", f"expected one of {', '.join(BACKENDS)}, got {backend!r}")
    require_backend(backend)  # the [dask] extra, before anything is written
    if scheduler is not None:
        if backend != "dask":
            raise SweepError("--scheduler", "", "only used with --backend dask")
        from .dask_runner import check_scheduler_address

        check_scheduler_address(scheduler)
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= limits.MAX_WORKERS
    ):
        raise SweepError(
            "--workers", "", f"expected a whole number in 1..{limits.MAX_WORKERS}, got {workers!r}"
        )
    return int(workers) if workers is not None else (os.cpu_count() or 1)


def run_sweep(
    spec: SweepSpec | str | Path,
    out_dir: str | Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    echo: Callable[[str], None] | None = None,
    max_runs: int | None = None,
    worker_timeout_s: float = 60.0,
    command: str = "exo-pin sweep",
) -> SweepResult:
    """Run a sweep (resuming the runs already in ``out_dir/results.csv``) and write the results.

    Args:
        spec: a :class:`SweepSpec` or the spec file.
        out_dir: output folder: results.csv, sweep.json, summary.png (locked while it runs).
        backend: "local" (a spawned process pool) or "dask" (dask.distributed), see
            :mod:`exo_pin.sweep.runner`.
        workers: worker processes (default os.cpu_count(), at most
            :data:`exo_pin.limits.MAX_WORKERS`); with ``scheduler`` the cluster's own.
        scheduler: dask only: the address of an existing scheduler (else a LocalCluster).
        progress: a tqdm bar over the runs.
        echo: where to print one line per failed run (None: through the progress bar).
        max_runs: the most runs the sweep may have (default :data:`exo_pin.limits.MAX_SWEEP_RUNS`).
        worker_timeout_s: dask: how long to wait for a worker [s].
        command: what holds the folder's lock (shown to a second command).
    Raises:
        FileMissingError, SweepError, SchedulerError: a bad spec or options (nothing runs).
        OutputFolderBusyError: another command writes into ``out_dir``.
        OutputWriteError: a file could not be written (the rows before are kept).
        KeyboardInterrupt: Ctrl-C or SIGTERM; results.csv and sweep.json say what was done.
    """
    wall0 = time.perf_counter()
    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    n_workers = _check_options(backend, workers, scheduler)
    runs = plan_runs(spec, max_runs=max_runs)
    with output_folder_lock(out_dir, command) as out_dir:
        return _run_locked(
            spec, runs, out_dir, backend, n_workers, scheduler, progress, echo, worker_timeout_s, wall0
        )


def _run_locked(
    spec, runs, out_dir: Path, backend, n_workers, scheduler, progress, echo, worker_timeout_s, wall0
):
    """:func:`run_sweep` once the folder is locked."""
    results_path, json_path = out_dir / "results.csv", out_dir / "sweep.json"
    old_header, old_rows = read_results(results_path)
    planned = {r.run_id for r in runs}
    rows: dict[str, dict[str, str]] = {}
    foreign: list[dict[str, str]] = []  # rows of other specs (or other code) in the same file: kept
    for row in old_rows:
        rid = row.get("run_id", "")
        if rid in planned and row.get("status") in ("ok", "failed"):
            rows[rid] = row  # a lost row (its worker died) is run again
        elif rid not in planned:
            foreign.append(row)
    skipped = [r.run_id for r in runs if r.run_id in rows]
    todo = [r for r in runs if r.run_id not in rows]
    columns = list(  # a swept key that is a metric too (a walk's payload_kg) is one column
        dict.fromkeys(
            [*BASE_COLUMNS, *spec.parameters, *STATUS_COLUMNS, *metric_columns(spec.task, spec.phase)]
        )
    )
    columns += [c for c in old_header if c not in columns]
    order = {r.run_id: r.index for r in runs}
    ran: list[str] = []

    def summary(state: str) -> dict[str, Any]:
        wall = time.perf_counter() - wall0
        return _summary(spec, runs, rows, ran, skipped, wall, backend, n_workers, state, scheduler)

    def write_rows() -> None:
        ordered = sorted(rows.values(), key=lambda row: order[row["run_id"]])
        write_results(results_path, columns, [*ordered, *foreign])

    def flush() -> None:
        write_rows()
        _write_json(json_path, spec, summary("running"))

    started = []  # the files are first written once the workers are there (a dead scheduler writes nothing)

    def start() -> None:
        flush()
        started.append(True)

    bar = RunProgress("sweep", len(runs), initial=len(skipped), enabled=progress, echo=echo)

    def done(row: dict[str, str]) -> None:
        rid = row["run_id"]
        rows[rid] = row
        ran.append(rid)
        try:
            flush()
        except OutputWriteError:  # not on disk: sweep.json must count only what results.csv holds
            del rows[rid]
            ran.pop()
            raise
        if row.get("status") != "ok":
            bar.say(f"run {row['run_id']} {row['controller']} {row.get('status')}: {row.get('error', '')}")

    state, stop_error = "stopped", None
    try:
        run_tasks(
            execute_run,
            todo,
            on_result=done,
            on_lost=lost_run_row,
            backend=backend,
            workers=n_workers,
            scheduler=scheduler,
            task_key=lambda r: f"exo-pin-sweep-{r.run_id}-{os.getpid()}",
            progress=bar,
            worker_timeout_s=worker_timeout_s,
            on_start=start,
        )
        state = "done"
    except KeyboardInterrupt:
        state = "interrupted"
        raise
    except OutputWriteError as err:
        state, stop_error = "write_failed", err
        raise
    finally:
        bar.close()
        doc = summary(state)
        if started or state == "done":  # nothing is written when the workers never came
            try:
                # results.csv once more (nothing to run: as it was, with its columns): a run whose
                # row came in as Ctrl-C or SIGTERM fell inside done()'s flush is then in both files
                # (measured: sweep.json counted 3 ok runs, results.csv held 2). Not after a failed
                # write: what is on disk stays, and done() took the row out of the count.
                if state != "write_failed":
                    write_rows()
                _write_json(json_path, spec, doc)
            except OutputWriteError:
                if stop_error is None and state == "done":
                    raise

    figure_path, figure_error = None, None
    try:
        from ..plots import save_figure, sweep_summary_figure

        figure_path = save_figure(sweep_summary_figure(spec, runs, rows), out_dir / "summary.png")
    except Exception as err:  # a plotting problem must not lose the runs
        figure_error = one_line(f"figure: {type(err).__name__}: {err}")
        bar.say(f"summary figure failed: {figure_error}")
    doc["figure"] = figure_path.name if figure_path else None
    doc["figure_error"] = figure_error
    _write_json(json_path, spec, doc)
    return SweepResult(
        spec, runs, rows, ran, skipped, results_path, json_path, figure_path, figure_error,
        time.perf_counter() - wall0, backend, n_workers,
    )  # fmt: skip
