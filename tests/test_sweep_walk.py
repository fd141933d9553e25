"""Walk sweeps (``task = "walk"``, exo_pin.sweep.walk): the spec's validation, the speed rule
(WalkingPattern.at_speed, ``exo-pin walk --walk-speed``), run ids that hash every walk
parameter, a real two-run sweep (an ok row with the sizing metrics, a failed row with where it
stopped, resume, the figure) and scripts/walk_table.py."""

from __future__ import annotations

import json
import math
import runpy
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
from spec_files import read_rows, write_spec

from exo_pin import sweep as S
from exo_pin.cli import build_parser, main
from exo_pin.cli_walk import WALK_RATIO_DEFAULT, walk_parameters
from exo_pin.exceptions import ParameterError, SweepError
from exo_pin.human import WalkingPattern
from exo_pin.human.pattern import WALK_RATIO
from exo_pin.sweep.walk import WALK_KEYS, WALK_METRIC_COLUMNS, walk_point, walk_run_id
from exo_pin.walk import WalkParameters

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"


_write, _rows = write_spec, read_rows


# ----------------------------------------------------------------------------- validation
W = 'task = "walk"\n'
BAD_SPECS = [
    (W + "[parameters]\nfoo = [1]\n", "parameters.foo", "unknown or unsupported key"),
    (W + '[parameters]\n"payload.mass_kg" = [1.0]\n', "parameters.payload.mass_kg", "unknown or unsupported"),
    (
        W + '[parameters]\npayload_kg = ["heavy"]\n',
        "parameters.payload_kg",
        "expected a finite number, got 'heavy'",
    ),
    (W + "[parameters]\npayload_kg = [150.0]\n", "parameters.payload_kg", "kilograms in [0, 100]"),
    (W + "[parameters]\nwearer_mass_kg = [-1.0]\n", "parameters.wearer_mass_kg", "kilograms >= 0"),
    (W + "[parameters]\nspeed_m_per_s = []\n", "parameters.speed_m_per_s", "empty list"),
    (W + "[parameters]\nspeed_m_per_s = 1.0\n", "parameters.speed_m_per_s", "non-empty list"),
    (W + "[parameters]\nspeed_m_per_s = [0.0]\n", "parameters.speed_m_per_s", "a positive number"),
    (
        W + "[parameters]\ninterface_stiffness_N_per_m = [0.0]\n",
        "parameters.interface_stiffness_N_per_m",
        "a positive number",
    ),
    (W + "[parameters]\nmu = [true]\n", "parameters.mu", "a finite number"),
    (W + "[parameters]\nsteps = [0]\n", "parameters.steps", "an integer >= 1"),
    (W + "[parameters]\nsteps = [1.5]\n", "parameters.steps", "an integer >= 1"),
    (W + "[parameters]\ncadence = [300.0]\n", "parameters.cadence", "steps per minute in (0, 240]"),
    (W + '[parameters]\ncontact = ["slippery"]\n', "parameters.contact", "unilateral, phase"),
    (W + "[parameters]\npayload_known = [1]\n", "parameters.payload_known", "true or false"),
    (W + "[parameters]\npayload_com_m = [[0.0, 0.35]]\n", "parameters.payload_com_m", "3 numbers"),
    (W + "[parameters]\nlog_rate = [10000.0]\n", "parameters.log_rate", "(0, 1000] Hz"),
    (W + '[parameters]\n"model.urdf" = ["nope.urdf"]\n', "parameters.model.urdf", "an existing file"),
    (W + "[fixed]\ncadence = 90.0\n[parameters]\nspeed_m_per_s = [1.0]\n", "fixed.cadence", "the speed sets"),
    (
        W + "[parameters]\nspeed_m_per_s = [1.0]\nstep_length = [0.5]\n",
        "parameters.step_length",
        "the speed sets",
    ),
    (W + "[fixed]\nwalk_ratio = 0.006\n[parameters]\nmu = [0.8]\n", "fixed.walk_ratio", "only used with"),
    (W + "[fixed]\nmu = 0.8\n[parameters]\nmu = [0.8]\n", "parameters.mu", "also in [fixed]"),
    (W + 'controllers = ["C2"]\n[parameters]\nmu = [0.8]\n', "controllers", "FARC+C2, FARC+C1"),
    (
        W + 'mode = "random"\nsamples = 2\n[parameters]\nsteps = { low = 1, high = 3 }\n',
        "parameters.steps",
        "a number key",
    ),
    (
        W + 'mode = "random"\nsamples = 2\n[parameters]\npayload_kg = { low = 0, high = 200 }\n',
        "parameters.payload_kg.high",
        "kilograms in [0, 100]",
    ),
    ('task = "run"\n[parameters]\nmu = [0.8]\n', "task", 'expected "walk"'),
    ('task = "walk"\nscenario = "set2_lsp"\n[parameters]\nmu = [0.8]\n', "scenario", "not used with"),
    (W + "[parameters]\n", "parameters", "non-empty table"),
]


@pytest.mark.parametrize("text,key,problem", BAD_SPECS, ids=[b[1] + ":" + b[2][:12] for b in BAD_SPECS])
def test_bad_walk_specs_raise_one_line_errors_naming_file_and_key(tmp_path, text, key, problem):
    path = _write(tmp_path, text)
    with pytest.raises(SweepError) as info:
        S.plan_runs(S.load_sweep(path))
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {key}: "), msg
    assert problem in msg, msg


PLAN_ERRORS = [  # values the spec's checks let through but the walk rejects: found while planning
    (
        "[parameters]\nlog_rate = [300.0]\n",
        "parameters.log_rate",
        "at log_rate=300.0: WalkParameters.log_rate",
    ),
    (
        "[parameters]\nsteps = [1, 100000]\n",
        "parameters.steps",
        "at steps=100000: WalkParameters: 100000 steps",
    ),
    ("[parameters]\nspeed_m_per_s = [1.0, 7.0]\n", "parameters.speed_m_per_s", "at speed_m_per_s=7.0"),
]


@pytest.mark.parametrize("text,key,problem", PLAN_ERRORS, ids=[p[1] for p in PLAN_ERRORS])
def test_points_the_walk_rejects_are_errors_before_anything_runs(tmp_path, text, key, problem):
    path = _write(tmp_path, W + text)
    spec = S.load_sweep(path)
    with pytest.raises(SweepError) as info:
        S.plan_runs(spec)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{path}: {key}: "), msg
    assert problem in msg, msg
    out = tmp_path / "out"  # the CLI: exit 2, one line, nothing written
    assert main(["sweep", str(path), "--out", str(out), "--no-progress"]) == 2
    assert not (out / "results.csv").exists()


def test_every_walk_key_reaches_the_walk(tmp_path):
    """Each key sets what its name says on the resolved WalkParameters."""
    urdf = tmp_path / "exo.urdf"
    shutil.copy(ROOT / "models" / "urdf" / "exo_sagittal.urdf", urdf)
    values = {
        "steps": 3,
        "payload_kg": 12.0,
        "payload_com_m": [-0.1, 0.3, 0.0],
        "payload_known": False,
        "wearer_mass_kg": 60.0,
        "mu": 0.5,
        "interface_stiffness_N_per_m": 4500.0,
        "interface_rotational_stiffness_Nm_per_rad": 300.0,
        "pendulum_height_m": 0.9,
        "height_harmonics": 3,
        "toe_clearance_m": 0.002,
        "plant_substeps": 2,
        "initiation_steps": 2,
        "first_step_fraction": 0.5,
        "initiation_shift_m": 0.1,
        "contact": "phase",
        "log_rate": 500.0,
        "cadence": 70.0,
        "step_length": 0.4,
        "model.urdf": str(urdf),
    }
    assert set(values) | {"speed_m_per_s", "walk_ratio", "model.hydraulics"} == set(WALK_KEYS)
    point = walk_point(values, "FARC+C1")
    p = point.parameters
    assert (p.steps, p.payload_mass, p.payload_com, p.payload_known) == (3, 12.0, (-0.1, 0.3, 0.0), False)
    assert (p.wearer_mass, p.mu, p.contact, p.log_rate, p.controller) == (
        60.0,
        0.5,
        "phase",
        500.0,
        "FARC+C1",
    )
    assert (p.pattern.cadence, p.pattern.step_length) == (70.0, 0.4)
    assert (p.translational_stiffness, p.rotational_stiffness) == (4500.0, 300.0)
    assert p.interface.stiffness.tolist() == [4500.0, 4500.0, 300.0] * 3  # the plant's and controller's
    assert p.pendulum_height == p.pattern.pendulum_height == 0.9
    assert p.height_harmonics == p.pattern.height_harmonics == 3
    assert p.toe_clearance == p.pattern.toe_clearance == 0.002
    assert p.plant_substeps == 2
    assert (p.pattern.initiation_steps, p.pattern.first_step_fraction, p.pattern.initiation_shift) == (
        2,
        0.5,
        0.1,
    )
    assert point.urdf == str(urdf) and point.hydraulics is None
    fast = walk_point({"speed_m_per_s": 0.5, "walk_ratio": 0.005, "steps": 2}, "FARC+C2").parameters.pattern
    assert fast.speed == pytest.approx(0.5, rel=1e-12)
    assert fast.step_length / fast.cadence == pytest.approx(0.005, rel=1e-12)


# ----------------------------------------------------------------------------- the speed rule
def test_speed_rule_one_metre_per_second_is_100_steps_of_0_6_m():
    p = WalkingPattern.at_speed(1.0)
    assert p.step_length == 0.6 and p.cadence == 100.0  # exactly: the issue's command
    assert p.speed == pytest.approx(1.0, rel=1e-15)
    slow = WalkingPattern.at_speed(0.32)
    assert slow.cadence == pytest.approx(56.57, abs=0.01) and slow.step_length == pytest.approx(
        0.3394, abs=1e-4
    )
    for v in (0.3, 0.6, 1.0, 1.4):
        p = WalkingPattern.at_speed(v, steps=3)
        assert p.steps == 3
        assert p.step_length / p.cadence == pytest.approx(WALK_RATIO, rel=1e-12)  # the walk ratio held
        assert p.speed == pytest.approx(v, rel=1e-12)
    ratio = WalkingPattern.at_speed(1.0, walk_ratio=0.0065)
    assert ratio.step_length / ratio.cadence == pytest.approx(0.0065, rel=1e-12)
    assert WALK_RATIO == WALK_RATIO_DEFAULT == 0.006
    with pytest.raises(ParameterError, match="step_length follows from the speed"):
        WalkingPattern.at_speed(1.0, step_length=0.5)
    with pytest.raises(ParameterError, match="speed: expected a positive number"):
        WalkingPattern.at_speed(-1.0)


def test_walk_cli_speed_option(capsys):
    args = build_parser().parse_args(["walk", "--walk-speed", "1", "--steps", "20", "--payload", "20"])
    p = walk_parameters(args)
    assert (p.pattern.cadence, p.pattern.step_length, p.steps, p.payload_mass) == (100.0, 0.6, 20, 20.0)
    same = walk_parameters(build_parser().parse_args(["walk", "--cadence", "100", "--step-length", "0.6"]))
    assert same.pattern == replace(p.pattern, steps=6)
    default = walk_parameters(build_parser().parse_args(["walk"]))
    assert (default.pattern.cadence, default.pattern.step_length) == (55.0, 0.35)
    for bad, says in (
        (["--walk-speed", "1", "--cadence", "90"], "--walk-speed 1 and --cadence 90: give either"),
        (["--walk-speed", "1", "--step-length", "0.5"], "--walk-speed 1 and --step-length 0.5: give either"),
        (["--walk-ratio", "0.006"], "--walk-ratio 0.006: only used with --walk-speed"),
        (["--walk-speed", "0"], "expected a positive number, got '0'"),
    ):
        assert main(["walk", *bad, "--out", "/nonexistent/never"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and says in err, err


# ----------------------------------------------------------------------------- run ids
BASE = {"steps": 2, "speed_m_per_s": 0.6, "payload_kg": 10.0, "wearer_mass_kg": 75.0, "mu": 0.8}
OTHER = {
    "steps": 3,
    "speed_m_per_s": 0.7,
    "walk_ratio": 0.0065,
    "payload_kg": 11.0,
    "payload_com_m": [-0.1, 0.35, 0.0],
    "payload_known": False,
    "wearer_mass_kg": 70.0,
    "mu": 0.6,
    "interface_stiffness_N_per_m": 5000.0,
    "interface_rotational_stiffness_Nm_per_rad": 400.0,
    "contact": "phase",
    "log_rate": 500.0,
}


def test_run_ids_change_with_every_walk_parameter(tmp_path):
    models, code = {"urdf": "u", "hydraulics": "h"}, "code-1"
    base = walk_run_id(walk_point(BASE, "FARC+C2"), "FARC+C2", models=models, code=code)
    assert base == walk_run_id(walk_point(dict(BASE), "FARC+C2"), "FARC+C2", models=models, code=code)
    seen = {base}
    for key, value in OTHER.items():
        rid = walk_run_id(walk_point({**BASE, key: value}, "FARC+C2"), "FARC+C2", models=models, code=code)
        assert rid not in seen, key
        seen.add(rid)
    pace = {k: v for k, v in BASE.items() if k != "speed_m_per_s"}
    for key, value in (("cadence", 70.0), ("step_length", 0.4)):
        rid = walk_run_id(walk_point({**pace, key: value}, "FARC+C2"), "FARC+C2", models=models, code=code)
        assert rid not in seen, key
        seen.add(rid)
    point = walk_point(BASE, "FARC+C2")
    others = [
        walk_run_id(walk_point(BASE, "FARC+C1"), "FARC+C1", models=models, code=code),
        walk_run_id(point, "FARC+C2", models={**models, "urdf": "u2"}, code=code),
        walk_run_id(point, "FARC+C2", models=models, code="code-2"),
        walk_run_id(point, "FARC+C2", {"mu": 0.8}, models=models, code=code),  # a swept value
        # a field no key sets: every field of the resolved WalkParameters is hashed
        walk_run_id(
            replace(point, parameters=replace(point.parameters, blend_time=0.2)),
            "FARC+C2",
            models=models,
            code=code,
        ),
    ]
    assert len(set(others) | seen) == len(others) + len(seen)


def test_run_ids_hash_the_model_files_contents(tmp_path):
    """Same contents, another path: the same id; an edited URDF: a new one (resume reruns it)."""
    urdf = tmp_path / "exo.urdf"
    shutil.copy(ROOT / "models" / "urdf" / "exo_sagittal.urdf", urdf)
    text = W + "[fixed]\nsteps = 1\n[parameters]\npayload_kg = [0.0]\n"
    packaged = S.plan_runs(S.load_sweep(_write(tmp_path, text, "a.toml")))
    own = S.plan_runs(S.load_sweep(_write(tmp_path, text.replace("[parameters]", '"model.urdf" = "exo.urdf"\n[parameters]'), "b.toml")))  # fmt: skip
    assert own[0].walk.urdf == str(urdf.resolve())
    assert packaged[0].run_id == own[0].run_id
    urdf.write_text(urdf.read_text() + "\n<!-- edited -->\n")
    edited = S.plan_runs(S.load_sweep(tmp_path / "b.toml"))
    assert edited[0].run_id != own[0].run_id


def test_the_example_spec_plans_the_issue_grid():
    spec = S.load_sweep(ROOT / "sweeps" / "walk_speed_payload.toml")
    runs = S.plan_runs(spec)
    grid = sorted((r.params["speed_m_per_s"], r.params["payload_kg"]) for r in runs)
    assert grid == [(0.3, 0.0), (0.3, 20.0), (0.6, 0.0), (0.6, 20.0), (1.0, 0.0), (1.0, 20.0)]
    fast = next(r for r in runs if r.params["speed_m_per_s"] == 1.0)
    assert (fast.walk.parameters.pattern.cadence, fast.walk.parameters.pattern.step_length) == (100.0, 0.6)
    assert len({r.run_id for r in runs}) == 6


def test_the_interface_stiffness_spec_plans_the_measured_range_to_twice_the_default():
    """sweeps/walk_interface_stiffness.toml: the default 4-step walk from the measured strap
    range (2.1-4.5 N/mm) to 2e4 N/m, each value reaching the walk's interface."""
    spec = S.load_sweep(ROOT / "sweeps" / "walk_interface_stiffness.toml")
    runs = S.plan_runs(spec)
    values = sorted(r.params["interface_stiffness_N_per_m"] for r in runs)
    assert values[0] == 2100.0 and 4500.0 in values and 10000.0 in values and values[-1] == 20000.0
    for r in runs:
        p = r.walk.parameters
        K = r.params["interface_stiffness_N_per_m"]
        assert p.interface.stiffness.tolist() == [K, K, p.rotational_stiffness] * 3
        assert (p.steps, p.wearer_mass, p.pattern.cadence, p.pattern.step_length) == (4, 75.0, 55.0, 0.35)
    assert len({r.run_id for r in runs}) == len(runs)


# ----------------------------------------------------------------------------- a real sweep
# No pack: the default 1-step walk (ok). A 20 kg pack 38 cm behind the back frame: exoskeleton +
# pack have their centre of mass behind the stance heel, and the walk stops in its first
# samples (docs/walk.md: 10 cm behind already tips the foot at once).
TINY = """
task = "walk"
[fixed]
steps = 1
payload_com_m = [-0.5, 0.35, 0.0]
[parameters]
payload_kg = [0.0, 20.0]
"""


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("walk_sweep")
    spec = _write(tmp, TINY)
    return spec, tmp / "out", S.run_sweep(spec, tmp / "out", workers=2, progress=False, echo=lambda m: None)


def test_tiny_walk_sweep_rows_failed_row_resume_and_figure(tiny_sweep):
    spec_path, out, result = tiny_sweep
    rows = _rows(out / "results.csv")
    header = list(rows[0])
    assert header[:3] == ["run_id", "controller", "payload_kg"]
    assert set(WALK_METRIC_COLUMNS) <= set(header) and header.count("payload_kg") == 1
    by_pack = {float(r["payload_kg"]): r for r in rows}
    ok, failed = by_pack[0.0], by_pack[20.0]
    assert ok["status"] == "ok" and ok["error"] == "" and ok["failed_at_s"] == ""
    assert float(ok["steps_completed"]) == 1.0
    assert 0.2 < float(ok["mean_speed_m_per_s"]) < 0.45  # the default pace: 0.32 m/s
    assert 0.0 < float(ok["back_force_rms_N"]) <= float(ok["back_force_max_N"])
    assert 0.0 < float(ok["hydraulic_power_mean_W"]) < float(ok["hydraulic_power_peak_W"])
    assert float(ok["simulated_s"]) == pytest.approx(
        WalkParameters(pattern=WalkingPattern(steps=1)).pattern.duration, abs=2e-3
    )  # the resolved walk's: the standing start, its start ramp
    assert failed["status"] == "failed" and failed["error"] and "\n" not in failed["error"]
    duration = WalkParameters(pattern=WalkingPattern(steps=1)).pattern.duration
    assert float(failed["simulated_s"]) <= float(failed["failed_at_s"]) < duration  # stopped mid-walk
    assert f"at t={float(failed['failed_at_s']):.4f} s" in failed["error"]  # the simulator's time
    assert float(failed["steps_completed"]) == 0.0
    assert result.failed and len(result.failed_ids) == 1
    assert (out / "summary.png").read_bytes()[:8] == PNG
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["spec"]["task"] == "walk" and doc["summary"]["failed"] == 1 and doc["summary"]["ok"] == 1
    assert doc["columns"]["metrics"] == list(WALK_METRIC_COLUMNS)
    again = S.run_sweep(spec_path, out, workers=2, progress=False, echo=lambda m: None)  # resume
    assert again.ran == [] and sorted(again.skipped) == sorted(r["run_id"] for r in rows)
    assert _rows(out / "results.csv") == rows


def test_walk_table_script_prints_the_rows(tiny_sweep, capsys):
    _, out, _ = tiny_sweep
    runpy.run_path(str(ROOT / "scripts" / "walk_table.py"), run_name="not_main")["main"]([str(out)])
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("| pack [kg] | cadence × step length | steps completed | mean speed")
    body = [line for line in lines[2:] if line.startswith("|")]
    assert len(body) == 2
    assert "| 1 of 1 |" in body[0] and body[0].rstrip().endswith("| ok |")
    assert "| 0 of 1 |" in body[1] and "failed at " in body[1]


def test_walk_figure_marks_failed_runs_with_where_they_stopped(tmp_path):
    from exo_pin.plots import sweep_summary_figure

    spec = S.load_sweep(ROOT / "sweeps" / "walk_speed_payload.toml")
    runs = S.plan_runs(spec)
    rows = {}
    for r in runs:
        failed = r.params["payload_kg"] > 0
        rows[r.run_id] = {
            "status": "failed" if failed else "ok",
            "failed_at_s": "0.8" if failed else "",
            "back_force_rms_N": str(10 + r.params["speed_m_per_s"]),
            "hydraulic_power_mean_W": "" if failed and r.params["speed_m_per_s"] == 1.0 else "700",
        }
    fig = sweep_summary_figure(spec, runs, rows)
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["back force |F| RMS [N]", "hydraulic power, mean [W]"]
    assert axes[0].get_xlabel() == "target speed [m/s]"
    for ax in axes:
        notes = [t.get_text() for t in ax.texts]
        assert notes == ["stopped 0.80 s"] * 3
        labels = ax.get_legend_handles_labels()[1]
        assert "pack 0 kg" in labels and "pack 20 kg" in labels and "failed" in labels
    assert not math.isnan(axes[1].get_ylim()[0])


def test_scenario_sweep_ids_hash_their_own_urdf_contents(tmp_path):
    """A scenario sweep on your own URDF (``model.urdf``, ``exo-pin sweep --urdf``): an edit of
    that file gives new ids (before, only its path was hashed); the packaged model's ids stay."""
    urdf = tmp_path / "exo.urdf"
    shutil.copy(ROOT / "models" / "urdf" / "exo_sagittal.urdf", urdf)
    text = f'scenario = "set2_lsp"\n[fixed]\n"model.urdf" = "{urdf}"\n[parameters]\nduration_s = [0.02]\n'
    path = _write(tmp_path, text)
    before = S.plan_runs(S.load_sweep(path))
    packaged = S.plan_runs(
        S.load_sweep(_write(tmp_path, 'scenario = "set2_lsp"\n[parameters]\nduration_s = [0.02]\n', "p.toml"))
    )
    assert [r.run_id for r in packaged] == [S.run_id(r.scenario, r.controller, r.params) for r in packaged]
    urdf.write_text(urdf.read_text() + "\n<!-- edited -->\n")
    after = S.plan_runs(S.load_sweep(path))
    assert len(before) == len(after) == 2
    assert not {r.run_id for r in before} & {r.run_id for r in after}
