"""The tuning procedure (exo_pin.tuning, sweeps/tune_*.toml): the stated criterion on synthetic
results, the shipped specs, and a 2-point version of a spec run end to end."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from exo_pin import sweep as S
from exo_pin.exceptions import ParameterError
from exo_pin.sweep.rows import read_results
from exo_pin.tuning import score_of, select_gains

ROOT = Path(__file__).resolve().parent.parent
SPECS = ("tune_c1", "tune_c1_dsp", "tune_farc", "tune_farc_dsp", "tune_farc_c1", "tune_farc_c1_dsp")


def _row(ctrl, kp, kd, damping, status="ok", score=1.0):
    row = {
        "controller": ctrl,
        "gains.c1_kp": str(kp),
        "gains.c1_kd": str(kd),
        "damping": str(damping),
        "status": status,
        "failed_at_s": "" if status == "ok" else "0.3",
        "tracking_rms_mean_rad": str(score) if status == "ok" else "",
    }
    return row


def test_the_criterion_picks_the_best_set_with_a_gain_margin_of_two():
    """Admissible: every condition completes and so does the set with the margin gain doubled.
    Here kp = 40 scores best but kp = 80 (its neighbour) faults damped; kp = 20 scores next but
    faults itself damped for kd = 1; so the choice is kp = 20, kd = 0. The top of the grid
    (kp = 80; C2's 20) has no double in the grid and is never admissible."""
    rows = []
    for kd in (0.0, 1.0):
        for kp, score in ((10, 5.0), (20, 2.0), (40, 1.0), (80, 0.5)):
            for damping in (0, 100):
                faulted = (kp == 80 and damping == 100) or (kp == 20 and kd == 1.0 and damping == 100)
                rows.append(_row("C1", kp, kd, damping, "failed" if faulted else "ok", score + kd))
    rows.append(_row("C2", 10, 0.0, 0, score=9.0))
    rows.append(_row("C2", 20, 0.0, 0, score=8.0))
    rows.append(_row("C2", 10, 0.0, 100, score=9.0))
    rows.append(_row("C2", 20, 0.0, 100, score=8.0))
    res = select_gains(
        rows, gain_keys=["gains.c1_kp", "gains.c1_kd"], margin_key="gains.c1_kp", condition_keys=["damping"]
    )
    c1 = res["C1"]
    assert c1.chosen.gains == {"gains.c1_kp": 20.0, "gains.c1_kd": 0.0} and c1.chosen.score == 2.0
    why = {(c.gains["gains.c1_kp"], c.gains["gains.c1_kd"]): c.reason for c in c1.candidates}
    assert "its neighbour with gains.c1_kp = 80 faulted with damping = 100 at 0.3 s" in why[(40.0, 0.0)]
    assert why[(80.0, 0.0)].startswith("faulted") and why[(20.0, 1.0)].startswith("faulted")
    assert why[(10.0, 1.0)].startswith("its neighbour with gains.c1_kp = 20 faulted")
    assert res["C2"].chosen.gains["gains.c1_kp"] == 10.0  # 20 is the top of C2's grid here
    top = {c.gains["gains.c1_kp"]: c.reason for c in res["C2"].candidates}[20.0]
    assert top == "no margin neighbour at 2x = 40 in the grid", top
    with pytest.raises(ParameterError, match="margin_key"):
        select_gains(rows, gain_keys=["gains.c1_kd"], margin_key="gains.c1_kp")
    assert math.isnan(score_of({"status": "failed"}))
    assert score_of({"status": "ok", "force_rms_back_Fx": "3", "force_rms_back_Fy": "4"}) == 5.0


@pytest.mark.parametrize("name", SPECS)
def test_shipped_tuning_specs_load_and_hold_their_margin_gains_doubles(name):
    """Every tuning spec loads, sweeps gains only (and Set 4's damper), and its margin gain's grid
    holds the double of every value up to half its top (what the criterion's gain margin of 2
    needs), with intermediate values: no step between neighbours is larger than 1.5x, the same
    refinement for C1's K_p and FARC's K1."""
    spec = S.load_sweep(ROOT / "sweeps" / f"{name}.toml")
    margin = "gains.farc_K1" if "farc" in name else "gains.c1_kp"
    grid = spec.parameters[margin]
    assert grid == sorted(grid), grid
    missing = [g for g in grid if 2 * g <= grid[-1] and 2 * g not in grid]
    assert not missing, f"{name}: the doubles of {missing} are not in the grid {grid}"
    assert all(b / a <= 1.5 for a, b in itertools.pairwise(grid)), f"{name}: a step above 1.5x in {grid}"
    assert all(
        k.startswith("gains.") or k == "interface.damping_translational_Ns_per_m" for k in spec.parameters
    )
    if "farc" in name:
        assert spec.parameters["interface.damping_translational_Ns_per_m"] == [0.0, 100.0]
    if name.startswith("tune_farc_c1"):  # FARC+C2's grid and C1's K_p besides: no less effort
        assert spec.controllers == ("FARC+C1",)
        farc_c2 = S.load_sweep(ROOT / "sweeps" / f"{name.replace('_c1', '')}.toml")
        assert farc_c2.controllers == ("FARC+C2",) and farc_c2.scenario == spec.scenario
        assert {k: v for k, v in spec.parameters.items() if k != "gains.c1_kp"} == farc_c2.parameters
        c1 = S.load_sweep(ROOT / "sweeps" / f"{name.replace('farc_', '')}.toml").parameters["gains.c1_kp"]
        assert set(spec.parameters["gains.c1_kp"]) <= set(c1), "C1's K_p inside FARC+C1: values of C1's grid"


def test_the_margin_neighbour_is_the_double_not_the_next_grid_value():
    """With intermediate grid values (10, 15, 20, 30, 40, 60) the neighbour of 30 is 60, not 40:
    here 40 completes and 60 faults, so 30 is not admissible although the next grid value
    completes; 20 (neighbour 40) is chosen over 15 (neighbour 30). Were the neighbour the next
    grid value, 30 would be chosen."""
    faults = {60}
    rows = [
        _row("C1", kp, 0.0, 0, "failed" if kp in faults else "ok", score=100.0 / kp)
        for kp in (10, 15, 20, 30, 40, 60)
    ]
    res = select_gains(rows, gain_keys=["gains.c1_kp", "gains.c1_kd"], margin_key="gains.c1_kp")["C1"]
    why = {c.gains["gains.c1_kp"]: c.reason for c in res.candidates}
    assert why[30.0] == "its neighbour with gains.c1_kp = 60 faulted at 0.3 s", why
    assert why[20.0] == "" and why[15.0] == "" and why[10.0] == ""
    assert res.chosen.gains["gains.c1_kp"] == 20.0 and res.chosen.score == 5.0


def test_a_candidate_whose_double_is_not_in_the_grid_is_not_admissible():
    """Grid 10, 15, 20, 25: every run completes, but only 10 (double 20) has a margin neighbour;
    15 and 25 (doubles 30, 50) and 20 (40) have none, whatever they score."""
    rows = [_row("C1", kp, 0.0, 0, score=100.0 / kp) for kp in (10, 15, 20, 25)]
    res = select_gains(rows, gain_keys=["gains.c1_kp", "gains.c1_kd"], margin_key="gains.c1_kp")["C1"]
    why = {c.gains["gains.c1_kp"]: c.reason for c in res.candidates}
    assert why == {
        25.0: "no margin neighbour at 2x = 50 in the grid",
        20.0: "no margin neighbour at 2x = 40 in the grid",
        15.0: "no margin neighbour at 2x = 30 in the grid",
        10.0: "",
    }
    assert res.chosen.gains["gains.c1_kp"] == 10.0


@pytest.mark.slow
def test_a_two_point_tuning_sweep_runs_and_chooses(tmp_path):
    """sweeps/tune_c1.toml cut to two points (K_p 10 and 20, 0.2 s): exo-pin sweep runs it, and
    the criterion chooses K_p = 10 (20 is the grid's top: no margin neighbour)."""
    text = (ROOT / "sweeps" / "tune_c1.toml").read_text()
    head = text[: text.index("[parameters]")].replace(
        'scenario = "set1_lsp"', f'scenario = "{ROOT}/scenarios/set1_lsp.toml"'
    )
    spec_path = tmp_path / "two.toml"
    spec_path.write_text(head + '[fixed]\nduration_s = 0.2\n\n[parameters]\n"gains.c1_kp" = [10.0, 20.0]\n')
    result = S.run_sweep(spec_path, tmp_path / "out", workers=1, progress=False, echo=lambda _m: None)
    assert not result.failed, result.failed_ids
    _, rows = read_results(result.results_path)
    chosen = select_gains(rows, gain_keys=["gains.c1_kp"], margin_key="gains.c1_kp")["C1"]
    assert chosen.chosen is not None and chosen.chosen.gains == {"gains.c1_kp": 10.0}
    assert chosen.chosen.score == pytest.approx(float(rows[0]["tracking_rms_mean_rad"]))


def test_with_no_admissible_set_the_fallback_is_the_longest_running():
    """Every set faults: nothing is chosen, and the fallback is the set whose shortest run lasted
    longest."""
    rows = []
    for kp, lasted in ((10, 0.5), (20, 2.5), (40, 1.0)):
        r = _row("C1", kp, 0.0, 0, "failed")
        r["simulated_s"] = str(lasted)
        rows.append(r)
    res = select_gains(rows, gain_keys=["gains.c1_kp", "gains.c1_kd"], margin_key="gains.c1_kp")["C1"]
    assert res.chosen is None and res.fallback.gains["gains.c1_kp"] == 20.0 and res.fallback.lasted_s == 2.5


def test_a_stated_rule_excludes_sets_whose_runs_complete():
    """A known rule (FARC's damping bound, C1's drifting integrators) makes a set inadmissible
    even when its runs complete."""
    rows = [_row("C1", kp, 0.0, 0, score=10.0 / kp) for kp in (10, 20, 40, 80)]
    res = select_gains(
        rows,
        gain_keys=["gains.c1_kp", "gains.c1_kd"],
        margin_key="gains.c1_kp",
        rule=lambda g: "above a bound" if g["gains.c1_kp"] > 25.0 else "",
    )["C1"]
    assert res.chosen.gains["gains.c1_kp"] == 20.0
    why = {c.gains["gains.c1_kp"]: c.reason for c in res.candidates}
    assert why[40.0] == "above a bound"


def _tuning_tables():
    """scripts/tuning_tables.py (its SWEEPS and stated rules), imported from its file."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("tuning_tables", ROOT / "scripts" / "tuning_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _preset_values(controller: str, phase: str) -> dict[str, float]:
    """The presets' gains of one controller and phase, keyed as the sweeps' columns."""
    from exo_pin.control.presets import GAINS, LOW_LEVEL_OF_FARC_C1

    key = "DSP" if phase == "DSP" else "default"
    g = GAINS[controller][key]
    if controller == "C1":
        values = {"gains.c1_kp": g.kp[0], "gains.c1_ki": g.ki[0], "gains.c1_kd": g.kd[0]}
        if phase != "DSP":
            values["gains.c1_flow_feedforward"] = g.flow_feedforward
        return values
    values = {
        "gains.farc_K1": g.K1[0],
        "gains.farc_gamma": g.gamma[0],
        "gains.farc_differentiator_bandwidth_rad_s": g.differentiator_bandwidth,
    }
    if controller == "FARC+C1":
        values["gains.c1_kp"] = GAINS[LOW_LEVEL_OF_FARC_C1][key].kp[0]
    return values


@pytest.mark.parametrize("name", SPECS)
def test_the_presets_are_the_committed_sweeps_choices(name):
    """control/presets.py holds what the criterion chooses on docs/tuning/<name>/results.csv
    (the chosen set, or for a controller with none admissible, the longest-running fallback),
    so the documented procedure and the shipped gains cannot drift apart."""
    tables = _tuning_tables()
    keys, margin, conditions, _scale, _unit = tables.SWEEPS[name]
    rule = tables.farc_rule if "farc" in name else (tables.c1_dsp_rule if name == "tune_c1_dsp" else None)
    _, rows = read_results(ROOT / "docs" / "tuning" / name / "results.csv")
    chosen = select_gains(rows, gain_keys=keys, margin_key=margin, condition_keys=conditions, rule=rule)
    phase = "DSP" if name.endswith("_dsp") else "LSP"
    expected = {"tune_c1": "C1", "tune_c1_dsp": "C1", "tune_farc": "FARC+C2", "tune_farc_dsp": "FARC+C2"}
    assert set(chosen) == {expected.get(name, "FARC+C1")}
    for controller, result in chosen.items():
        picked = (result.chosen or result.fallback).gains
        preset = _preset_values(controller, phase)
        assert {k: float(v) for k, v in picked.items()} == preset, (
            f"{name}: {controller} {phase} presets {preset} but the sweep chooses {dict(picked)}"
        )
