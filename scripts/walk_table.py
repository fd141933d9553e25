"""docs/walk.md's table of a walk sweep, from its results (``exo-pin sweep`` of a ``task = "walk"``
spec, e.g. sweeps/walk_speed_payload.toml).

    PYTHONPATH=. python scripts/walk_table.py DIR

DIR is the sweep's output folder (DIR/results.csv, DIR/sweep.json). Prints a markdown table,
one line per run of the sweep (the first row of each point in results.csv: rows of earlier
code come after the current ones), ordered by the swept values: the swept values, the pace
(cadence x step length, by the walk ratio when the speed is swept), steps completed, mean
speed, back force |F| RMS, hydraulic power mean / peak, and the status or where the walk
stopped. Rerun it after the physics changes (rerun the sweep first: new code, new run ids).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

from exo_pin.human import WalkingPattern
from exo_pin.human.pattern import WALK_RATIO
from exo_pin.sweep.rows import read_results

_NAMES = {
    "speed_m_per_s": "speed [m/s]",
    "payload_kg": "pack [kg]",
    "wearer_mass_kg": "wearer [kg]",
    "mu": "μ",
    "steps": "steps",
    "cadence": "cadence [1/min]",
    "step_length": "step length [m]",
}
_MAX_ERROR = 90


def _num(text: str) -> float:
    try:
        return float(text) if text else math.nan
    except ValueError:
        return math.nan


def _fmt(x: float, spec: str) -> str:
    return "—" if not math.isfinite(x) else format(x, spec)


def _value(text: str):
    x = _num(text)
    return x if math.isfinite(x) else text


def _cell(text: str) -> str:
    """A swept value as the table shows it (a number by ``:g``)."""
    x = _num(text)
    return format(x, "g") if math.isfinite(x) else text


def _pace(values: dict) -> str:
    """Cadence x step length of a row's (swept and fixed) values."""
    if "speed_m_per_s" in values:
        p = WalkingPattern.at_speed(
            float(values["speed_m_per_s"]), float(values.get("walk_ratio", WALK_RATIO))
        )
    else:
        default = WalkingPattern()
        p = WalkingPattern(
            cadence=float(values.get("cadence", default.cadence)),
            step_length=float(values.get("step_length", default.step_length)),
        )
    return f"{p.cadence:.1f} × {p.step_length:.3f} m"


def _status(row: dict[str, str]) -> str:
    if row.get("status") == "ok":
        return "ok"
    error = " ".join(row.get("error", "").split()).replace("|", "/")
    error = re.sub(r" at t=[0-9.eE+-]+ s", "", error)  # the time is the row's failed_at_s
    if len(error) > _MAX_ERROR:
        error = error[: _MAX_ERROR - 1] + "…"
    at = _num(row.get("failed_at_s", ""))
    where = f" at {at:.3f} s" if math.isfinite(at) else ""
    return f"{row.get('status', '?')}{where}: {error}"


def walk_table(out_dir: Path) -> str:
    """The markdown table of the walk sweep in ``out_dir``."""
    doc = json.loads((out_dir / "sweep.json").read_text(encoding="utf-8"))
    spec = doc["spec"]
    if spec.get("task") != "walk":
        raise SystemExit(f'{out_dir}: not a walk sweep (sweep.json\'s spec has no task = "walk")')
    keys = list(doc["columns"]["parameters"])
    fixed = spec.get("fixed", {})
    _, rows = read_results(out_dir / "results.csv")
    first: dict[tuple, dict[str, str]] = {}
    for row in rows:
        first.setdefault((row.get("controller"), *(row.get(k, "") for k in keys)), row)
    several = len(spec.get("controllers", [])) > 1
    ordered = sorted(first.values(), key=lambda r: [_value(r.get(k, "")) for k in keys] + [r["controller"]])
    steps = fixed.get("steps", WalkingPattern().steps)
    head = [*(["controller"] if several else []), *(_NAMES.get(k, k) for k in keys)]
    head += [
        "cadence × step length",
        "steps completed",
        "mean speed [m/s]",
        "back \\|F\\| RMS [N]",
        "hydraulic power mean / peak [W]",
        "status",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in ordered:
        values = {**fixed, **{k: r.get(k, "") for k in keys}}
        total = values.get("steps", steps)
        cells = [*([r["controller"]] if several else []), *(_cell(r.get(k, "")) for k in keys)]
        cells += [
            _pace(values),
            f"{_fmt(_num(r.get('steps_completed', '')), '.0f')} of {total}",
            _fmt(_num(r.get("mean_speed_m_per_s", "")), ".3f"),
            _fmt(_num(r.get("back_force_rms_N", "")), ".1f"),
            f"{_fmt(_num(r.get('hydraulic_power_mean_W', '')), '.0f')} / "
            f"{_fmt(_num(r.get('hydraulic_power_peak_W', '')), '.0f')}",
            _status(r),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    shown = ", ".join(f"{k} = {v}" for k, v in fixed.items())
    caption = f"Fixed: {shown}." if shown else ""
    return "\n".join(lines) + ("\n\n" + caption if caption else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="the walk sweep's output folder (results.csv, sweep.json)")
    args = parser.parse_args(argv)
    print(walk_table(args.dir))
    return 0


if __name__ == "__main__":
    sys.exit(main())
