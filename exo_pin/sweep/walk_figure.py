"""A walk sweep's summary figure (``DIR/summary.png``, :func:`walk_sweep_figure`): the back
force RMS and the mean hydraulic power against the first swept parameter (the speed, when it
is swept), one line per value of the other parameters (e.g. the pack), failed walks marked
with where they stopped."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from matplotlib.figure import Figure

from .walk import WALK_MAIN_METRICS

__all__ = ["walk_sweep_figure"]

_LABELS = {
    "back_force_rms_N": "back force |F| RMS [N]",
    "hydraulic_power_mean_W": "hydraulic power, mean [W]",
    "speed_m_per_s": "target speed [m/s]",
    "payload_kg": "pack",
    "wearer_mass_kg": "wearer",
}
_UNITS = {"payload_kg": " kg", "wearer_mass_kg": " kg", "speed_m_per_s": " m/s", "mu": ""}
_AXES = {
    "payload_kg": "pack [kg]",
    "wearer_mass_kg": "wearer's mass [kg]",
    "mu": "friction coefficient [-]",
    "interface_stiffness_N_per_m": "interface stiffness, translational [N/m]",
    "interface_rotational_stiffness_Nm_per_rad": "interface stiffness, rotational [N m/rad]",
}


def _value(row: Mapping[str, str], column: str) -> float:
    text = row.get(column, "")
    try:
        return float(text) if text else math.nan
    except ValueError:
        return math.nan


def _label(key: str, value) -> str:
    shown = f"{value:g}" if isinstance(value, float) else str(value)
    return f"{_LABELS.get(key, key)} {shown}{_UNITS.get(key, '')}"


def walk_sweep_figure(spec, runs: Sequence, rows: Mapping[str, Mapping[str, str]]) -> Figure:
    """The summary of a walk sweep: :data:`~exo_pin.sweep.walk.WALK_MAIN_METRICS` (back force
    |F| RMS [N], mean hydraulic power [W]) against ``speed_m_per_s`` if swept (else the first
    numeric parameter, else the run's index), one line per controller and combination of the
    other parameters. A failed walk is a black cross at the value over the part it walked
    (at the bottom of the axis when it has none), labelled with the time it stopped [s].

    Args:
        spec: the walk :class:`~exo_pin.sweep.SweepSpec`.
        runs: its :class:`~exo_pin.sweep.SweepRun` s. rows: run id -> results.csv row (strings);
            runs without a row are left out.
    """
    keys = list(spec.parameters)
    numeric = [k for k in keys if all(isinstance(r.params[k], (int, float)) for r in runs)]
    first = "speed_m_per_s" if "speed_m_per_s" in numeric else (numeric[0] if numeric else None)
    others = [k for k in keys if k != first]
    fig = Figure(figsize=(10.0, 4.2), layout="constrained")
    axes = fig.subplots(1, 2)
    groups: dict[tuple, list] = {}
    for r in runs:
        row = rows.get(r.run_id)
        if row is None:
            continue
        key = ((r.controller,) if len(spec.controllers) > 1 else ()) + tuple(r.params[k] for k in others)
        x = float(r.params[first]) if first else float(r.index)
        groups.setdefault(key, []).append((x, row))
    colors = [f"C{i}" for i in range(10)]
    for ax, metric in zip(axes, WALK_MAIN_METRICS, strict=True):
        crosses = []
        for i, (key, pts) in enumerate(sorted(groups.items(), key=lambda kv: str(kv[0]))):
            pts.sort(key=lambda p: p[0])
            names = (["controller"] if len(spec.controllers) > 1 else []) + others
            label = ", ".join(_label(n, v) for n, v in zip(names, key, strict=True)) or "walk"
            xs = [p[0] for p in pts]
            ys = [_value(p[1], metric) for p in pts]
            ok = [p[1].get("status") == "ok" for p in pts]
            color = colors[i % len(colors)]
            ax.plot(xs, ys, "-", color=color, alpha=0.6, label=label)
            ax.plot([x for x, y, o in zip(xs, ys, ok, strict=True) if o],
                    [y for y, o in zip(ys, ok, strict=True) if o], "o", color=color)  # fmt: skip
            for x, y, o, (_, row) in zip(xs, ys, ok, pts, strict=True):
                if not o:
                    crosses.append((x, y, color, row))
        if crosses:
            finite = [
                y for pts in groups.values() for _, row in pts if math.isfinite(y := _value(row, metric))
            ]
            bottom = min(finite) if finite else 0.0
            for n, (x, y, color, row) in enumerate(crosses):
                y = y if math.isfinite(y) else bottom
                ax.plot([x], [y], "x", color="black", ms=9, mew=2, label="failed" if n == 0 else None)
                stop = _value(row, "failed_at_s")
                text = f"stopped {stop:.2f} s" if math.isfinite(stop) else row.get("status", "")
                ax.annotate(
                    text, (x, y), xytext=(5, -10), textcoords="offset points", fontsize=7, color=color
                )
        ax.set_xlabel(_AXES.get(first, _LABELS.get(first, first)) if first else "run")
        ax.set_ylabel(_LABELS.get(metric, metric))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fixed = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in spec.fixed.items())
    fig.suptitle(
        f"walk sweep: {len(runs)} runs ({spec.mode})" + (f"; {fixed}" if fixed else "")
        + "; a failed walk's values are over the part it walked",
        fontsize=9,
    )  # fmt: skip
    return fig
