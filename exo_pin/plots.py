"""Figures of the paper's Sets (Figs. 5-12), matplotlib with the Agg canvas, written as PNG.

Every figure puts the C1-based controller and the C2-based one side by side (one column
each), shades the steady window the metrics use, and labels its axes with units. A row's
columns share their y axis when their magnitudes are comparable; when they differ by more
than :data:`OWN_SCALE_RATIO` (C2's tracking errors are a thousandth of C1's) each column
gets its own y scale, and the smaller one says so in its corner ("own y-scale, Nx finer"), so
that neither curve is flattened to a line. Legends sit above the axes, outside the data:

- tracking (Set 1, Figs. 5-6, :func:`tracking_figure`): tracking error q - q_desired of the
  left-leg joints (q1..q3) and of the right-leg joints (q4..q6) [rad], and the valve
  voltages of each leg [V]. In DSP the right-leg joints are dependent (their desired values
  come from closure).
- interaction (Sets 2-4, Figs. 7-12, :func:`interaction_figure`): the interaction wrench at
  the back (and at the right cuff in LSP), Fx and Fy [N] on the left axis and Tz [N m] on
  the right one; for Set 2 also FARC's Delta1n estimate (the inferred human pose) of each
  frame, as its change since t = 0 ([m] left, [rad] right).
- the walk (``exo-pin walk``, :func:`walk_figure`): phases, interaction forces and joint
  angles over the whole walk.
- a sweep (``exo-pin sweep``, :func:`sweep_summary_figure`): the main metric against the first
  swept parameter.

A run that failed shows what its log holds, with a note giving the error; a run without a
log shows only the note. The module never touches pyplot's global state (it builds
``matplotlib.figure.Figure`` objects directly), so it is safe in worker processes and tests.
"""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .io import atomic_write_bytes

__all__ = [
    "OWN_SCALE_RATIO",
    "PAPER_FIGURES",
    "figure_name",
    "interaction_figure",
    "save_figure",
    "scenario_figure",
    "sweep_summary_figure",
    "tracking_figure",
    "walk_figure",
]

#: (paper Set, phase) -> the paper's figure number.
PAPER_FIGURES: dict[tuple[int, str], int] = {
    (1, "LSP"): 5,
    (1, "DSP"): 6,
    (2, "LSP"): 7,
    (2, "DSP"): 8,
    (3, "LSP"): 9,
    (3, "DSP"): 10,
    (4, "LSP"): 11,
    (4, "DSP"): 12,
}
_JOINTS = ("q1 l_ankle", "q2 l_knee", "q3 l_hip", "q4 r_hip", "q5 r_knee", "q6 r_ankle")
_FRAME_TITLES = {"back": "back", "r_cuff": "right cuff", "l_cuff": "left cuff"}
_FRAME_INDEX = {"back": 0, "l_cuff": 1, "r_cuff": 2}
_COLORS = ("tab:blue", "tab:orange", "tab:green")
#: Columns of a row whose largest |values| differ by more than this get their own y scales.
OWN_SCALE_RATIO = 20.0


def figure_name(scenario) -> str:
    """``fig7_set2_lsp.png`` for a paper Set, else ``<scenario name>.png``."""
    number = PAPER_FIGURES.get((scenario.paper_set, scenario.phase))
    return f"fig{number}_{scenario.name}.png" if number else f"{scenario.name}.png"


def save_figure(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` as PNG to ``path`` (atomically: never half-written)."""

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return atomic_write_bytes(path, buf.getvalue())


# ----------------------------------------------------------------------------- helpers
def _note(ax, text: str) -> None:
    ax.text(
        0.5,
        0.5,
        "\n".join(textwrap.wrap(text, 60)[:6]),
        transform=ax.transAxes,
        ha="center",
        va="center",
        fontsize=7,
        color="tab:red",
        bbox={"boxstyle": "round", "facecolor": "white", "edgecolor": "tab:red", "alpha": 0.9},
        zorder=10,
    )


def _has(log, *names: str) -> bool:
    return log is not None and getattr(log, "n", 0) > 0 and all(n in log for n in names)


def _shade(ax, steady_from_s: float | None, t_end: float | None) -> None:
    if steady_from_s is not None and t_end is not None and t_end > steady_from_s:
        ax.axvspan(steady_from_s, t_end, color="0.93", zorder=0, lw=0)


def _grid(n_rows: int, controllers: Sequence[str], title: str) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(11.0, 1.2 + 2.5 * n_rows), layout="constrained")
    axes = fig.subplots(n_rows, len(controllers), sharex=True, squeeze=False)
    fig.suptitle(title, fontsize=11)
    return fig, axes


def _peak(ax) -> float:
    """Largest |y| of an axes' lines (0 without data)."""
    peaks = [np.nanmax(np.abs(line.get_ydata())) for line in ax.lines if len(line.get_ydata())]
    peaks = [p for p in peaks if np.isfinite(p)]
    return float(max(peaks)) if peaks else 0.0


def _share_or_own_scale(row, *, right: bool = False) -> None:
    """Share the y axis across a row's columns, unless their magnitudes differ by more than
    :data:`OWN_SCALE_RATIO`: then each keeps its own scale and the smaller ones are labelled."""
    peaks = [_peak(ax) for ax in row]
    live = [p for p in peaks if p > 0.0]
    if len(live) < 2 or max(live) <= OWN_SCALE_RATIO * min(live):
        lo = min(ax.get_ylim()[0] for ax, p in zip(row, peaks, strict=True) if p > 0.0) if live else None
        hi = max(ax.get_ylim()[1] for ax, p in zip(row, peaks, strict=True) if p > 0.0) if live else None
        for k, ax in enumerate(row):
            if lo is not None:
                ax.set_ylim(lo, hi)
            last = k == len(row) - 1
            ax.tick_params(**({"labelright": last} if right else {"labelleft": k == 0}))
        return
    top = max(live)
    for ax, p in zip(row, peaks, strict=True):
        if 0.0 < p < top / OWN_SCALE_RATIO:
            ax.text(
                0.01 if not right else 0.99,
                0.96 if not right else 0.04,
                f"own {'right ' if right else ''}y-scale, {top / p:.0f}x finer",
                transform=ax.transAxes,
                ha="left" if not right else "right",
                va="top" if not right else "bottom",
                fontsize=7,
                color="0.25",
                bbox={"boxstyle": "round", "facecolor": "white", "edgecolor": "0.6", "alpha": 0.85},
                zorder=9,
            )


def _legend_above(ax, handles, labels, ncols: int = 3) -> None:
    """A legend above the axes, outside the data."""
    ax.legend(
        handles, labels, fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=ncols, frameon=False,
        borderaxespad=0.2,
    )  # fmt: skip


def _column_titles(axes: np.ndarray, controllers: Sequence[str], errors: Mapping[str, str]) -> None:
    for j, name in enumerate(controllers):
        axes[0, j].set_title(
            name + ("  (run failed)" if name in errors else ""), fontsize=10, loc="left", fontweight="bold"
        )  # left: the legends sit above the right end of the axes
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")


def _failure_notes(axes: np.ndarray, controllers, logs, errors, needed: Sequence[str]) -> None:
    for j, name in enumerate(controllers):
        log = logs.get(name)
        if name in errors:
            _note(axes[0, j], f"run failed: {errors[name]}")
        if not _has(log, *needed):
            for ax in axes[:, j] if name not in errors else axes[1:, j]:
                _note(ax, "no data")


def _t_end(logs: Mapping) -> float | None:
    ends = [float(log["t"][-1]) for log in logs.values() if _has(log, "t")]
    return max(ends) if ends else None


# ----------------------------------------------------------------------------- Set 1
def tracking_figure(
    logs: Mapping[str, object],
    controllers: Sequence[str],
    *,
    title: str,
    steady_from_s: float | None = None,
    duration_s: float | None = None,
    errors: Mapping[str, str] | None = None,
) -> Figure:
    """Tracking errors and valve voltages, one column per controller (Figs. 5-6).

    Args:
        logs: controller -> log with t, q (9), q_desired (9), u (6); None for no log.
        controllers: the column order.
        title: the figure's title.
        steady_from_s: start of the shaded steady window [s].
        duration_s: end of the shaded window [s] (default the last logged time).
        errors: controller -> error message of a failed run.
    """
    errors = dict(errors or {})
    fig, axes = _grid(4, controllers, title)
    t_end = duration_s if duration_s is not None else _t_end(logs)
    rows = (
        ("left-leg tracking error [rad]", "err", (0, 1, 2)),
        ("right-leg tracking error [rad]", "err", (3, 4, 5)),
        ("left-leg valve voltage [V]", "u", (0, 1, 2)),
        ("right-leg valve voltage [V]", "u", (3, 4, 5)),
    )
    for j, name in enumerate(controllers):
        log = logs.get(name)
        for i, (_label, kind, joints) in enumerate(rows):
            ax = axes[i, j]
            _shade(ax, steady_from_s, t_end)
            if not _has(log, "t", "q", "q_desired", "u"):
                continue
            t = log["t"]
            data = (log["q"][:, 3:] - log["q_desired"][:, 3:]) if kind == "err" else log["u"]
            for c, k in enumerate(joints):
                ax.plot(
                    t,
                    data[:, k],
                    color=_COLORS[c],
                    lw=0.9,
                    label=_JOINTS[k].replace("q", "u") if kind == "u" else _JOINTS[k],
                )
            ax.grid(True, lw=0.3)
    for i, (label, _kind, _joints) in enumerate(rows):
        axes[i, 0].set_ylabel(label, fontsize=9)
        _share_or_own_scale(axes[i])
        handles, labels = _first_handles(axes[i])
        if handles:
            _legend_above(axes[i, -1], handles, labels)
    _column_titles(axes, controllers, errors)
    _failure_notes(axes, controllers, logs, errors, ("t", "q", "q_desired", "u"))
    return fig


def _first_handles(row) -> tuple[list, list]:
    for ax in row:
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            return handles, labels
    return [], []


# ----------------------------------------------------------------------------- Sets 2-4
def interaction_figure(
    logs: Mapping[str, object],
    controllers: Sequence[str],
    frames: Sequence[str],
    *,
    title: str,
    show_delta: bool = False,
    steady_from_s: float | None = None,
    duration_s: float | None = None,
    errors: Mapping[str, str] | None = None,
) -> Figure:
    """Interaction wrenches (and FARC's Delta1n), one column per controller (Figs. 7-12).

    Args:
        logs: controller -> log with t, F_hm (9) and, for ``show_delta``, delta1n (9).
        controllers: the column order.
        frames: interaction frames, one row each (``"back"``, ``"r_cuff"``).
        title: the figure's title.
        show_delta: add one row per frame with Delta1n - Delta1n(0).
        steady_from_s, duration_s: the shaded steady window [s].
        errors: controller -> error message of a failed run.
    """
    errors = dict(errors or {})
    rows: list[tuple[str, str]] = [("force", f) for f in frames]
    if show_delta:
        rows += [("delta", f) for f in frames]
    fig, axes = _grid(len(rows), controllers, title)
    t_end = duration_s if duration_s is not None else _t_end(logs)
    twins = np.empty(axes.shape, dtype=object)
    for i, (kind, frame) in enumerate(rows):
        k = 3 * _FRAME_INDEX[frame]
        signal = "F_hm" if kind == "force" else "delta1n"
        for j, name in enumerate(controllers):
            ax = axes[i, j]
            tw = twins[i, j] = ax.twinx()
            _shade(ax, steady_from_s, t_end)
            ax.grid(True, lw=0.3)
            log = logs.get(name)
            if not _has(log, "t", signal):
                continue
            t = log["t"]
            y = np.asarray(log[signal][:, k : k + 3], dtype=float)
            if kind == "delta":
                y = y - y[0]
            if kind == "force":
                names = ("Fx [N]", "Fy [N]", "Tz [N m] (right axis)")
            else:
                names = ("x [m]", "y [m]", "θ [rad] (right axis)")
            ax.plot(t, y[:, 0], color=_COLORS[0], lw=0.9, label=names[0])
            ax.plot(t, y[:, 1], color=_COLORS[1], lw=0.9, label=names[1])
            tw.plot(t, y[:, 2], color=_COLORS[2], lw=0.9, ls="--", label=names[2])
        where = _FRAME_TITLES.get(frame, frame)
        if kind == "force":
            axes[i, 0].set_ylabel(f"{where}: Fx, Fy [N]", fontsize=9)
            twins[i, -1].set_ylabel("Tz [N m]", fontsize=9)
        else:
            axes[i, 0].set_ylabel(f"{where} Δ1n change: x, y [m]", fontsize=9)
            twins[i, -1].set_ylabel("θ [rad]", fontsize=9)
        _share_or_own_scale(axes[i])
        _share_or_own_scale(twins[i], right=True)
        handles, labels = [], []
        for ax, tw in zip(axes[i], twins[i], strict=True):
            h1, l1 = ax.get_legend_handles_labels()
            h2, l2 = tw.get_legend_handles_labels()
            if h1 or h2:
                handles, labels = h1 + h2, l1 + l2
                break
        if handles:
            _legend_above(twins[i, -1], handles, labels)
    _column_titles(axes, controllers, errors)
    needed = ("t", "F_hm", "delta1n") if show_delta else ("t", "F_hm")
    _failure_notes(axes, controllers, logs, errors, needed)
    return fig


# ----------------------------------------------------------------------------- dispatch
def scenario_figure(
    scenario, logs: Mapping[str, object], errors: Mapping[str, str] | None = None
) -> tuple[str, Figure]:
    """The figure of a scenario's runs and its file name (``fig7_set2_lsp.png``).

    Set 1 (tracking) gives :func:`tracking_figure`; Sets 2-4 give :func:`interaction_figure`
    (with the Delta1n rows for Set 2 and for scenarios outside the paper's Sets).
    """
    from .metrics import INTERACTION_PHASE_FRAMES

    number = PAPER_FIGURES.get((scenario.paper_set, scenario.phase))
    prefix = f"Fig. {number} equivalent: " if number else ""
    title = f"{prefix}{scenario.description}"
    common = {
        "title": title,
        "steady_from_s": scenario.steady_start_s,
        "duration_s": scenario.duration_s,
        "errors": errors,
    }
    if scenario.task == "tracking":
        fig = tracking_figure(logs, scenario.controllers, **common)
    else:
        fig = interaction_figure(
            logs,
            scenario.controllers,
            INTERACTION_PHASE_FRAMES[scenario.phase],
            show_delta=scenario.paper_set in (None, 2),
            **common,
        )
    return figure_name(scenario), fig


# ----------------------------------------------------------------------------- sweeps
def sweep_summary_figure(spec, runs: Sequence, rows: Mapping[str, Mapping[str, str]]) -> Figure:
    """A sweep's summary (``DIR/summary.png`` of ``exo-pin sweep``): the main metric
    (:func:`exo_pin.sweep.main_metric`, [N] or [rad]) against the first swept parameter, one
    line per controller (and per combination of the other parameters, grid mode); failed runs
    as black crosses on the x axis. A walk sweep's is :func:`exo_pin.sweep.walk_figure.walk_sweep_figure`.

    Args:
        spec: the :class:`~exo_pin.sweep.SweepSpec`.
        runs: its :class:`~exo_pin.sweep.SweepRun` s. rows: run id -> results.csv row (strings);
            runs without a row are left out.
    """
    if spec.scenario is None:  # a walk sweep: two metrics, failed walks with where they stopped
        from .sweep.walk_figure import walk_sweep_figure

        return walk_sweep_figure(spec, runs, rows)
    from .sweep import csv_cell, main_metric

    metric = main_metric(spec.task)
    first = next(iter(spec.parameters))
    others = [k for k in spec.parameters if k != first]
    xs_all = [r.params[first] for r in runs]
    numeric = all(not isinstance(v, (str, list)) for v in xs_all)
    if numeric:

        def xpos(v):
            return float(v)

        ticks = None
    else:
        labels = list(dict.fromkeys(csv_cell(v) for v in xs_all))

        def xpos(v):
            return float(labels.index(csv_cell(v)))

        ticks = labels

    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    groups: dict[tuple, list[tuple[float, float]]] = {}
    failed_pts: list[float] = []
    for r in runs:
        row = rows.get(r.run_id)
        if row is None:
            continue
        key = (
            (r.controller, *(csv_cell(r.params[k]) for k in others))
            if spec.mode == "grid"
            else (r.controller,)
        )
        value = float(row[metric]) if row.get(metric) else math.nan
        if row.get("status") != "ok":
            failed_pts.append(xpos(r.params[first]))
        groups.setdefault(key, []).append((xpos(r.params[first]), value))
    for key, pts in groups.items():
        pts.sort()
        label = key[0] + "".join(f", {k}={v}" for k, v in zip(others, key[1:], strict=False))
        style = "o-" if spec.mode == "grid" else "o"
        ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=label, ms=4)
    if failed_pts:
        lo = ax.get_ylim()[0] if any(math.isfinite(p[1]) for pts in groups.values() for p in pts) else 0.0
        ax.plot(
            failed_pts, [lo] * len(failed_pts), "x", color="black", ms=9, mew=2, label="failed", clip_on=False
        )
    if ticks is not None:
        ax.set_xticks(range(len(ticks)), ticks)
    ax.set_xlabel(first)
    ax.set_ylabel(metric)
    ax.set_title(f"sweep of {spec.scenario.name}: {len(runs)} runs ({spec.mode})")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return fig


# ----------------------------------------------------------------------------- the walk
_WALK_PHASES = ("LSP", "RHS", "DSP", "LTO", "RSP", "LHS", "RTO")
_WALK_COLORS = {
    "LSP": "#9ecae1",
    "RHS": "#fdae6b",
    "DSP": "#c7e9c0",
    "LTO": "#fcbba1",
    "RSP": "#dadaeb",
    "LHS": "#fdd0a2",
    "RTO": "#fee0d2",
}


def _label_phases(
    ax, spans: Sequence[tuple[float, float, str]], t0: float, t1: float, *, tiers: int = 3
) -> None:
    """Phase names over their bands in the strip ``ax`` (y from 0 to ``tiers``): each name in
    the lowest tier where it does not run into the previous name of that tier, so short
    phases (a heel strike lasts 0.05 s) are labelled without overprint; a name that fits in
    no tier is left to the colour (never drawn over another)."""
    fig = ax.get_figure()
    width_in = fig.get_figwidth() * 0.86  # the strip's share of the figure width [in]
    per_char = 7 * 0.62 / 72 / width_in * (t1 - t0)  # a 7-pt character in data units [s]
    last_end = [-math.inf] * tiers
    for a, b, name in spans:
        mid, half = 0.5 * (a + b), 0.5 * per_char * (len(name) + 1)
        for k in range(tiers):
            if mid - half > last_end[k]:
                ax.text(mid, tiers - k - 0.5, name, ha="center", va="center", fontsize=7, clip_on=True)
                last_end[k] = mid + half
                break


def walk_figure(log, path: str | Path | None = None, *, title: str | None = None) -> Figure | Path:
    """The walk (``exo-pin walk``): phases, interaction wrenches and joint angles over time.

    Rows: (0) the exoskeleton's phase as coloured bands, each labelled with its name (short
    phases on staggered tiers, never overprinted); (1) the minimum normal ground force [N]
    (signal ``min_normal_force`` when the log has it); (2) the back interaction wrench Fx, Fy
    [N] (left axis) and Tz [N m] (right axis); (3) the cuff forces |F| [N]; (4) the six joint
    angles q1..q6 [rad]; (5), when the log has the signals ``hydraulic_power`` (n,) and
    ``joint_power`` (n, 6) (:mod:`exo_pin.walk.sizing`), the pump's power P_s Q_s and the sum of
    the joints' tau q' [W]. Legends sit above their axes, outside the data. Returns the Figure,
    or the PNG path when ``path`` is given.
    """
    power = log is not None and log.n and "hydraulic_power" in log and "joint_power" in log
    rows = 6 if power else 5
    fig = Figure(figsize=(11, 13 if power else 11), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, height_ratios=[0.45] + [1] * (rows - 1))
    fig.suptitle(title or "exo_pin walk under FARC+C2")
    strip, axes = axes[0], axes[1:]
    strip.set_yticks([])
    strip.set_ylabel("phase", fontsize=9)
    if log is None or not log.n:
        _note(axes[0], "no samples were logged")
        return save_figure(fig, path) if path is not None else fig
    t = log["t"]
    phase = log["phase"]
    starts = np.flatnonzero(np.r_[True, phase[1:] != phase[:-1]])
    ends = np.r_[starts[1:], len(t) - 1]
    spans = []
    for a, b in zip(starts, ends, strict=True):
        name = log.phase_names[int(phase[a])]
        color = _WALK_COLORS.get(name, "0.9")
        for ax in (strip, axes[0]):
            ax.axvspan(t[a], t[b], color=color, lw=0, zorder=0)
        spans.append((float(t[a]), float(t[b]), name))
    strip.set_ylim(0, 3)
    strip.set_xlim(float(t[0]), float(t[-1]))
    _label_phases(strip, spans, float(t[0]), float(t[-1]))
    ax = axes[0]
    if "min_normal_force" in log:
        Fn = np.where(np.isfinite(log["min_normal_force"]), log["min_normal_force"], np.nan)
        ax.plot(t, Fn, color="k", lw=0.8, label="min normal force")
        ax.axhline(0.0, color="r", lw=0.6, ls="--", label="0 N (a foot would pull)")
        _legend_above(ax, *ax.get_legend_handles_labels())
    ax.set_ylabel("normal force [N]")
    F = log["F_hm"]
    ax = axes[1]
    ax.plot(t, F[:, 0], label="back Fx", color=_COLORS[0])
    ax.plot(t, F[:, 1], label="back Fy", color=_COLORS[1])
    ax.set_ylabel("back force [N]")
    twin = ax.twinx()
    twin.plot(t, F[:, 2], label="back Tz (right axis)", color=_COLORS[2], lw=0.8)
    twin.set_ylabel("back torque [N m]")
    handles = ax.get_legend_handles_labels()
    handles2 = twin.get_legend_handles_labels()
    _legend_above(twin, handles[0] + handles2[0], handles[1] + handles2[1])
    ax = axes[2]
    for k, frame in ((1, "l_cuff"), (2, "r_cuff")):
        ax.plot(t, np.hypot(F[:, 3 * k], F[:, 3 * k + 1]), label=f"{_FRAME_TITLES[frame]} |F|")
    ax.set_ylabel("cuff force [N]")
    _legend_above(ax, *ax.get_legend_handles_labels())
    ax = axes[3]
    q = log["q"]
    for j, name in enumerate(_JOINTS):
        ax.plot(t, q[:, 3 + j], label=name, lw=0.9)
    ax.set_ylabel("joint angle [rad]")
    _legend_above(ax, *ax.get_legend_handles_labels(), ncols=6)
    if power:
        ax = axes[4]
        ax.plot(t, log["hydraulic_power"], color="k", lw=0.8, label="pump P_s Q_s")
        ax.plot(t, log["joint_power"].sum(axis=1), color=_COLORS[0], lw=0.8, label="joints sum tau q'")
        ax.set_ylabel("power [W]")
        _legend_above(ax, *ax.get_legend_handles_labels())
    axes[-1].set_xlabel("t [s]")
    if log.meta.get("failed"):
        _note(axes[3], f"run stopped: {log.meta['failed']}")
    return save_figure(fig, path) if path is not None else fig
