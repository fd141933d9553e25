"""docs/tuning.md's tables and figure from the tuning sweeps' results (exo_pin.tuning's criterion).

    PYTHONPATH=. python scripts/tuning_tables.py OUT_DIR [--figure docs/img/tuning.png]

OUT_DIR holds the six sweeps' output folders (tune_c1, tune_c1_dsp, tune_farc, tune_farc_dsp,
tune_farc_c1, tune_farc_c1_dsp,
as written by `exo-pin sweep sweeps/<name>.toml --out OUT_DIR/<name>`). Prints, per sweep and
controller, the chosen gain set and the ten best candidates with why each is (not) admissible.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from exo_pin.control.stability import damping_loop_bound
from exo_pin.sweep.rows import read_results
from exo_pin.tuning import select_gains


def farc_rule(gains) -> str:
    """K1 below its damping-loop bound at 200 N s/m, the design interface (1e4 N/m)."""
    gamma, bandwidth = gains["gains.farc_gamma"], gains["gains.farc_differentiator_bandwidth_rad_s"]
    bound = damping_loop_bound(gamma, 1e4, 200.0, bandwidth).K1_max
    K1 = gains["gains.farc_K1"]
    return f"K1 = {K1:g} above its damping bound at 200 N s/m ({bound:.3g})" if K1 > bound else ""


def c1_dsp_rule(gains) -> str:
    """No integral action in double support: its six integrators on the 3-DoF closed chain drift
    along the chain's internal load (measured at K_p = 20: the smallest chamber pressure falls
    by 0.11 MPa per period with K_I = 10, 0.33 MPa with 40; tests/test_controllers.py)."""
    return "K_I > 0: the chain's internal load drifts" if gains["gains.c1_ki"] > 0.0 else ""


SWEEPS = {
    "tune_c1": (
        ["gains.c1_kp", "gains.c1_ki", "gains.c1_kd", "gains.c1_flow_feedforward"],
        "gains.c1_kp",
        [],
        1e3,
        "mrad",
    ),
    "tune_c1_dsp": (["gains.c1_kp", "gains.c1_ki", "gains.c1_kd"], "gains.c1_kp", [], 1e3, "mrad"),
    "tune_farc": (
        ["gains.farc_K1", "gains.farc_gamma", "gains.farc_differentiator_bandwidth_rad_s"],
        "gains.farc_K1",
        ["interface.damping_translational_Ns_per_m"],
        1.0,
        "N",
    ),
}
SWEEPS["tune_farc_dsp"] = SWEEPS["tune_farc"]
SWEEPS["tune_farc_c1"] = (["gains.c1_kp", *SWEEPS["tune_farc"][0]], *SWEEPS["tune_farc"][1:])
SWEEPS["tune_farc_c1_dsp"] = SWEEPS["tune_farc_c1"]


def _short(key: str) -> str:
    return key.replace("gains.", "").replace("farc_differentiator_bandwidth_rad_s", "farc_bandwidth")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--figure", type=Path)
    args = ap.parse_args()
    results = {}
    for name, (keys, margin, conditions, scale, unit) in SWEEPS.items():
        path = args.out_dir / name / "results.csv"
        if not path.is_file():
            continue
        _, rows = read_results(path)
        rule = farc_rule if "farc" in name else (c1_dsp_rule if name == "tune_c1_dsp" else None)
        chosen = select_gains(rows, gain_keys=keys, margin_key=margin, condition_keys=conditions, rule=rule)
        results[name] = (chosen, keys, margin, scale, unit)
        failed = sum(r["status"] != "ok" for r in rows)
        print(f"\n### {name}: {len(rows)} runs, {failed} faulted\n")
        for ctrl, res in chosen.items():
            c = res.chosen
            if c:
                text = ", ".join(f"{_short(k)} = {v:g}" for k, v in c.gains.items())
                print(f"**{ctrl}**: {text} (score {c.score * scale:.3g} {unit})\n")
            else:
                f = res.fallback
                text = ", ".join(f"{_short(k)} = {v:g}" for k, v in f.gains.items())
                print(
                    f"**{ctrl}**: none admissible; the longest-running set: {text} (lasted {f.lasted_s:.3g} s)\n"
                )
            print("| " + " | ".join(_short(k) for k in keys) + f" | score [{unit}] | admissible |")
            print("|" + "---|" * (len(keys) + 2))
            for cand in res.candidates[:10]:
                vals = " | ".join(f"{cand.gains[k]:g}" for k in keys)
                score = f"{cand.score * scale:.3g}" if math.isfinite(cand.score) else "fault"
                print(f"| {vals} | {score} | {'yes' if cand.admissible else cand.reason} |")
            print()
    if args.figure and results:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        columns = min(3, len(results))
        rows_ = math.ceil(len(results) / columns)
        fig, axes = plt.subplots(rows_, columns, figsize=(4.4 * columns, 3.6 * rows_), squeeze=False)
        axes = list(axes.ravel())
        for ax in axes[len(results) :]:
            ax.set_visible(False)
        for ax, (name, (chosen, _keys, margin, scale, unit)) in zip(axes, results.items(), strict=False):
            drawn = False
            grid: set[float] = set()
            for ctrl, res in chosen.items():
                best: dict[float, float] = {}
                admissible: dict[float, float] = {}
                for cand in res.candidates:
                    g = cand.gains[margin]
                    grid.add(g)
                    if math.isfinite(cand.score):
                        best[g] = min(best.get(g, math.inf), cand.score * scale)
                        if cand.admissible:
                            admissible[g] = min(admissible.get(g, math.inf), cand.score * scale)
                xs = sorted(best)
                if not xs:
                    ax.text(
                        0.5,
                        0.5,
                        f"{ctrl}: no run completes\nwithout the damper",
                        ha="center",
                        va="center",
                        transform=ax.transAxes,
                    )
                    continue
                drawn = True
                line = ax.plot(xs, [best[x] for x in xs], "o-", label=f"{ctrl}: best completed run")[0]
                if admissible:
                    xa = sorted(admissible)
                    ax.plot(
                        xa,
                        [admissible[x] for x in xa],
                        "s--",
                        mfc="none",
                        color=line.get_color(),
                        label=f"{ctrl}: best admissible set",
                    )
                if res.chosen:
                    ax.plot(
                        [res.chosen.gains[margin]],
                        [res.chosen.score * scale],
                        "*",
                        ms=14,
                        color=line.get_color(),
                        label=f"{ctrl}: chosen",
                    )
            if drawn:
                from matplotlib.ticker import FixedLocator, NullLocator, ScalarFormatter

                ax.set_xscale("log")
                ax.set_yscale("log")
                ax.xaxis.set_major_locator(FixedLocator(sorted(grid)))
                ax.xaxis.set_major_formatter(ScalarFormatter())
                ax.xaxis.set_minor_locator(NullLocator())
                ax.tick_params(axis="x", labelsize=7)
                ax.legend(fontsize=7)
            else:
                ax.set_xticks([])
                ax.set_yticks([])
            ax.set_xlabel(_short(margin))
            ax.set_ylabel(f"score [{unit}]")
            ax.set_title(name)
        fig.tight_layout()
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.figure, dpi=110)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
