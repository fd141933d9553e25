"""The rows of a sweep's ``results.csv``: one per run, its parameters, status, times and the
flattened metrics (:func:`metric_columns`), each cell a string (:func:`csv_cell`).

:func:`execute_run` is what a worker runs: one :class:`~exo_pin.sweep.SweepRun` through
:func:`exo_pin.experiments.run_task` (models and human motions kept per worker), its row back.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import socket
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..exceptions import SweepError
from ..experiments import RunRecord, RunTask, run_task
from ..io import atomic_write_text
from ..metrics import INTERACTION_PHASE_FRAMES
from .plan import SweepRun
from .walk import WALK_MAIN_METRICS, WALK_METRIC_COLUMNS, execute_walk, flatten_walk_metrics

__all__ = [
    "BASE_COLUMNS",
    "STATUSES",
    "STATUS_COLUMNS",
    "TIMING_COLUMNS",
    "csv_cell",
    "execute_run",
    "flatten_metrics",
    "lost_run_row",
    "main_metric",
    "metric_columns",
    "read_results",
    "write_results",
]

_COMPONENTS = ("Fx", "Fy", "Tz")
_JOINTS = ("q1", "q2", "q3", "q4", "q5", "q6")
#: The first columns of every row.
BASE_COLUMNS: tuple[str, ...] = ("run_id", "controller")
#: What a row's ``status`` may be: ``ok``; ``failed`` (the simulation stopped on a violated
#: invariant, kept on resume); ``lost`` (its worker died on every retry, run again on resume).
STATUSES: tuple[str, ...] = ("ok", "failed", "lost")
#: The columns after the parameters: how the run went.
STATUS_COLUMNS: tuple[str, ...] = (
    "status",
    "error",
    "failed_at_s",
    "simulated_s",
    "wall_time_s",
    "setup_time_s",
    "worker",
)
#: Columns that depend on the machine, not on the physics (left out of determinism checks).
TIMING_COLUMNS: tuple[str, ...] = ("wall_time_s", "setup_time_s", "worker")


def metric_columns(task: str, phase: str) -> list[str]:
    """The flattened metric columns of a task: the summary scalars, then per component (a
    walk, ``task`` ``"walk"``: :data:`~exo_pin.sweep.walk.WALK_METRIC_COLUMNS`)."""
    if task == "walk":
        return list(WALK_METRIC_COLUMNS)
    if task == "tracking":
        cols = ["tracking_rms_mean_rad", "tracking_max_rad", "u_rms_mean_V"]
        for name in ("tracking_rms_rad", "tracking_max_rad", "u_rms_V"):
            cols += [f"{name}_{j}" for j in _JOINTS]
        return cols
    cols = ["force_rms_mean_N", "force_max_N", "chatter_max_N", "tracking_rms_mean_rad"]
    for name in ("force_rms", "force_max", "chatter"):
        for frame in INTERACTION_PHASE_FRAMES[phase]:
            cols += [f"{name}_{frame}_{c}" for c in _COMPONENTS]
    cols += [f"tracking_rms_rad_{j}" for j in _JOINTS]
    return cols


def main_metric(task: str) -> str:
    """The column the summary figure shows: mean translational force RMS, mean tracking RMS, or
    for a walk the back force RMS."""
    if task == "walk":
        return WALK_MAIN_METRICS[0]
    return "tracking_rms_mean_rad" if task == "tracking" else "force_rms_mean_N"


def _nanfn(fn, values: Sequence[float]) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(fn(finite)) if finite else math.nan


def flatten_metrics(task: str, metrics: Mapping[str, Any]) -> dict[str, float]:
    """One run's metrics (:func:`exo_pin.metrics.run_metrics`, or a walk's metrics.json) as the
    scalar columns."""
    if task == "walk":
        return flatten_walk_metrics(metrics)
    out: dict[str, float] = {}
    if task == "tracking":
        for name in ("tracking_rms_rad", "tracking_max_rad", "u_rms_V"):
            for j, v in zip(_JOINTS, metrics[name], strict=True):
                out[f"{name}_{j}"] = float(v)
        out["tracking_rms_mean_rad"] = _nanfn(lambda x: sum(x) / len(x), metrics["tracking_rms_rad"])
        out["tracking_max_rad"] = _nanfn(max, metrics["tracking_max_rad"])
        out["u_rms_mean_V"] = _nanfn(lambda x: sum(x) / len(x), metrics["u_rms_V"])
        return out
    trans_rms, trans_max, trans_chat = [], [], []
    for name, acc in (("force_rms", trans_rms), ("force_max", trans_max), ("chatter", trans_chat)):
        for frame, values in metrics[name].items():
            for c, v in zip(_COMPONENTS, values, strict=True):
                out[f"{name}_{frame}_{c}"] = float(v)
            acc.extend(float(v) for v in values[:2])
    for j, v in zip(_JOINTS, metrics["tracking_rms_rad"], strict=True):
        out[f"tracking_rms_rad_{j}"] = float(v)
    out["force_rms_mean_N"] = _nanfn(lambda x: sum(x) / len(x), trans_rms)
    out["force_max_N"] = _nanfn(max, trans_max)
    out["chatter_max_N"] = _nanfn(max, trans_chat)
    out["tracking_rms_mean_rad"] = _nanfn(lambda x: sum(x) / len(x), metrics["tracking_rms_rad"])
    return out


def csv_cell(value: Any) -> str:
    """A value as its results.csv text: "" for None and NaN, ``repr`` of a float (exact), JSON of
    a list, "true"/"false"."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    if isinstance(value, (list, tuple)):
        return json.dumps(list(value))
    return str(value)


# ----------------------------------------------------------------------------- one run
def _row(run: SweepRun, rec: RunRecord, **extra: Any) -> dict[str, str]:
    """The CSV row of a run's record (``extra``: more status columns)."""
    row: dict[str, Any] = {"run_id": run.run_id, "controller": run.controller, **run.params}
    row.update(
        status="failed" if rec.failed else "ok",
        error=rec.error or "",
        failed_at_s=rec.failed_at_s,
        simulated_s=rec.simulated_s,
        wall_time_s=rec.wall_time_s,
        **extra,
    )
    row.update(flatten_metrics(run.task, rec.metrics))
    return {k: csv_cell(v) for k, v in row.items()}


def _walk_row(run: SweepRun, outcome: Mapping[str, Any], **extra: Any) -> dict[str, str]:
    """The CSV row of a walk's outcome (:func:`~exo_pin.sweep.walk.execute_walk`)."""
    row: dict[str, Any] = {"run_id": run.run_id, "controller": run.controller, **run.params}
    row.update(
        status="failed" if outcome["error"] else "ok",
        error=outcome["error"] or "",
        failed_at_s=outcome["failed_at_s"],
        simulated_s=outcome["simulated_s"],
        wall_time_s=outcome["wall_time_s"],
        **extra,
    )
    row.update(flatten_walk_metrics(outcome["metrics"]))
    return {k: csv_cell(v) for k, v in row.items()}


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def execute_run(run: SweepRun) -> dict[str, str]:
    """Simulate one run and return its CSV row; never raises for the run's own failure (it is
    a row with status ``failed`` and the error)."""
    if run.walk is not None:
        outcome = execute_walk(run.walk)
        return _walk_row(run, outcome, setup_time_s=outcome["setup_time_s"], worker=_worker_name())
    rec = run_task(RunTask(run.scenario, run.controller))
    return _row(run, rec, setup_time_s=rec.setup_time_s, worker=_worker_name())


def lost_run_row(run: SweepRun, message: str) -> dict[str, str]:
    """The row of a run that could not be run (its worker died on every retry, or the worker
    could not take it): status ``lost``, ``message`` as the error. A resumed sweep runs a
    ``lost`` row again (a ``failed`` one, a simulation's own failure, it keeps)."""
    if run.walk is not None:
        outcome = {
            "error": message,
            "failed_at_s": 0.0,
            "simulated_s": 0.0,
            "wall_time_s": 0.0,
            "metrics": {},
        }
        row = _walk_row(run, outcome)
    else:
        row = _row(run, RunRecord.failure(run.scenario, run.controller, message))
    row["status"] = "lost"
    return row


# ----------------------------------------------------------------------------- results.csv
def read_results(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """The header and the rows of a results.csv ([], [] when there is none or it is empty).

    Raises:
        SweepError: a file that is not a sweep's results (no run_id and status columns).
    """
    if not path.is_file():
        return [], []
    text = path.read_text(encoding="utf-8")
    if not text.strip():
        return [], []
    reader = csv.DictReader(io.StringIO(text))
    header = list(reader.fieldnames or [])
    if "run_id" not in header or "status" not in header:
        raise SweepError(
            path, "", "not a sweep results file (no run_id and status columns); use another --out"
        )
    return header, [dict(r) for r in reader]


def write_results(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, str]]) -> None:
    """Write results.csv atomically: ``columns`` in order, a missing cell empty."""
    buf = io.StringIO()
    writer = csv.DictWriter(
        buf, fieldnames=list(columns), restval="", extrasaction="ignore", lineterminator="\n"
    )
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())
