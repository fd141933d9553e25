"""The continuous walk (exo_pin.walk, exo_pin.human.WalkingMotion, the walking supervisor).

- the human's walking reference keeps its contact schedule: a flat foot level and fixed on
  its footprint, heel and toe pivots about fixed points, the swing foot above the ground,
  heel strike a geometric event, the phases in the gait order, the knees bent;
- a one-step closed-loop walk under FARC+C2 completes the gait sequence's first step with no
  invariant violated;
- ``exo-pin walk``: exit codes, metrics.json keys, one-line errors for bad input.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from exo_pin import cli
from exo_pin.exceptions import ParameterError
from exo_pin.human import FLAT_FOOT, HEEL, SWING, TOE, WalkingMotion, WalkingPattern
from exo_pin.model import ExoModel
from exo_pin.phases import GAIT_SEQUENCE
from exo_pin.walk import WalkParameters, run_walk

FEET = (("l_sole", "l_heel", "l_toe"), ("r_sole", "r_heel", "r_toe"))


@pytest.fixture(scope="module")
def exo():
    return ExoModel.from_urdf()


@pytest.fixture(scope="module")
def walk(exo):
    return WalkingMotion.build(exo, WalkingPattern(steps=2))


@pytest.fixture(scope="module")
def frames(exo, walk):
    """Poses (x, y, theta) of sole, heel and toe of both feet at every 5th grid sample."""
    rows = np.arange(0, walk.n_samples, 5)
    ids = [exo.frame_id(f) for foot in FEET for f in foot]
    out = np.empty((rows.size, len(ids), 3))
    for i, r in enumerate(rows):
        pin.framesForwardKinematics(exo.model, exo.data, walk.q[r])
        for j, fid in enumerate(ids):
            M = exo.data.oMf[fid]
            out[i, j] = (M.translation[0], M.translation[1], math.atan2(M.rotation[1, 0], M.rotation[0, 0]))
    return rows, out.reshape(rows.size, 2, 3, 3)  # (sample, foot, sole/heel/toe, x/y/theta)


def test_flat_feet_stay_level_on_their_footprints(walk, frames):
    """While a foot is flat its sole frame (Pinocchio FK of the human's q) is level, on the
    ground and on one of the footprints x = 2 n L (left) or (2 n - 1) L (right), to 1e-9."""
    rows, P = frames
    L = walk.pattern.step_length
    for k in range(2):
        flat = walk.foot_states[rows, k] == FLAT_FOOT
        assert flat.sum() > 100, f"foot {k}: too few flat samples ({flat.sum()})"
        sole = P[flat, k, 0]
        assert np.abs(sole[:, 1]).max() < 1e-9, (
            f"foot {k}: flat sole off the ground by {np.abs(sole[:, 1]).max():.2e} m"
        )
        assert np.abs(sole[:, 2]).max() < 1e-9, (
            f"foot {k}: flat sole tilted by {np.abs(sole[:, 2]).max():.2e} rad"
        )
        n = (sole[:, 0] + (L if k == 1 else 0.0)) / (2 * L)
        assert np.abs(n - np.round(n)).max() * 2 * L < 1e-9, f"foot {k}: a flat sole is off its footprint"


def test_pivots_turn_about_fixed_heel_and_toe(walk, frames):
    """In a heel pivot the heel point, in a toe pivot the toe point, stays on the ground at a
    fixed x within each pivot (1e-9 m), while the foot angle changes (toe up at heel strike,
    toe down at toe off)."""
    rows, P = frames
    for k in range(2):
        for state, point, sign in ((HEEL, 1, 1.0), (TOE, 2, -1.0)):
            mask = walk.foot_states[rows, k] == state
            assert mask.any(), f"foot {k}: no samples in state {state}"
            pts = P[mask, k, point]
            assert np.abs(pts[:, 1]).max() < 1e-9, f"foot {k} state {state}: pivot point off the ground"
            # split into separate pivots where the index jumps
            idx = np.flatnonzero(mask)
            for seg in np.split(np.arange(idx.size), np.flatnonzero(np.diff(idx) > 1) + 1):
                assert np.ptp(pts[seg, 0]) < 1e-9, (
                    f"foot {k} state {state}: pivot point slides {np.ptp(pts[seg, 0]):.2e} m"
                )
            theta = P[mask, k, 0, 2]
            assert (sign * theta >= -1e-12).all() and (sign * theta).max() > 0.05, (
                f"foot {k} state {state}: foot angle"
            )


def test_swing_foot_clears_the_ground(walk, frames):
    """Heel and toe are never below the ground in swing (1e-12 m) and strictly above it after
    the toe-off sample (where the toe still touches); its lowest point rises above 1.5 cm."""
    rows, P = frames
    for k in range(2):
        swing = walk.foot_states[rows, k] == SWING
        lowest = np.minimum(P[swing, k, 1, 1], P[swing, k, 2, 1])
        assert lowest.min() > -1e-12, f"foot {k}: swing foot below the ground ({lowest.min():.3e} m)"
        idx = np.flatnonzero(swing)
        first = np.r_[True, np.diff(idx) > 1]  # the toe-off sample of each swing
        assert lowest[~first].min() > 0.0, (
            f"foot {k}: swing foot touches the ground ({lowest[~first].min():.3e} m)"
        )
        assert lowest.max() > 0.015, f"foot {k}: swing clearance only {lowest.max():.3f} m"


def test_heel_strike_is_geometric_and_at_the_gait_timing(exo, walk):
    """The first heel-pivot sample after a swing has its heel on the ground (1e-9 m) while the
    sample before is above it; heel strikes happen at whole strides of the foot's clock and
    toe offs at stance_fraction, as in the gait table."""
    p = walk.pattern
    T = p.stride_time
    h = walk.spacing
    for k, (_, heel, _) in enumerate(FEET):
        s = walk.foot_states[:, k]
        strikes = np.flatnonzero((s[1:] == HEEL) & (s[:-1] == SWING)) + 1
        offs = np.flatnonzero((s[1:] == SWING) & (s[:-1] == TOE)) + 1
        assert strikes.size >= 1 and offs.size >= 1, f"foot {k}: no heel strike or toe off"
        for i in strikes:
            y_at = exo.frame_pose(walk.q[i], heel).y
            y_before = exo.frame_pose(walk.q[i - 1], heel).y
            assert abs(y_at) < 1e-9 and y_before > 0.0, (
                f"foot {k}: heel at strike {y_at:.2e} m, before {y_before:.2e} m"
            )
            sigma = p.start_fraction + i * h / T - (0.5 if k == 0 else 0.0)
            assert abs(sigma - round(sigma)) < 2 * h / T, (
                f"foot {k}: heel strike at stride fraction {sigma:.4f}"
            )
        for i in offs:
            sigma = p.start_fraction + i * h / T - (0.5 if k == 0 else 0.0)
            assert abs((sigma % 1.0) - p.stance_fraction) < 2 * h / T, (
                f"foot {k}: toe off at {sigma % 1.0:.4f}"
            )


def test_phases_follow_the_gait_sequence(walk):
    """The human's contact phases run LSP -> RHS -> DSP -> LTO -> RSP -> LHS -> DSP -> RTO -> LSP."""
    names = [name for _, name in walk.schedule()]
    expected = [GAIT_SEQUENCE[k % len(GAIT_SEQUENCE)].name for k in range(len(names))]
    assert names == expected
    assert names.count("RHS") + names.count("LHS") == walk.pattern.steps


def test_knees_stay_bent_and_velocity_is_consistent(exo, walk):
    """Both knees bend at least min_knee_flexion (left q2, right -q5); the flat foot's sole
    velocity J v is zero (1e-6 m/s, central differences on the grid)."""
    beta_min = walk.pattern.min_knee_flexion
    assert walk.q[:, 4].min() >= beta_min - 1e-9 and (-walk.q[:, 7]).min() >= beta_min - 1e-9
    assert abs(walk.knee_flexion.min() - beta_min) < 1e-4, "the pelvis was lowered more than needed"
    for i in range(10, walk.n_samples - 10, 997):
        for k, (sole, _, _) in enumerate(FEET):
            if walk.foot_states[i, k] == FLAT_FOOT:
                v = exo.planar_jacobian(walk.q[i], sole) @ walk.v[i]
                assert np.abs(v).max() < 1e-6, f"sample {i}: flat {sole} moves at {v}"


def test_walking_pattern_rejects_bad_values():
    with pytest.raises(ParameterError, match=r"WalkingPattern.steps: expected an integer >= 1, got 0"):
        WalkingPattern(steps=0)
    with pytest.raises(ParameterError, match=r"WalkingPattern.step_length: expected a positive number"):
        WalkingPattern(step_length=-0.3)
    with pytest.raises(ParameterError, match=r"heel_fraction \+ flat_fraction must be < 1"):
        WalkingPattern(heel_fraction=0.6, flat_fraction=0.5)


def test_supervisor_follows_a_sequence_with_two_double_support_variants():
    """WALKING_SEQUENCE holds DSP (q1..q3) and DSP_RIGHT_JOINTS (q4..q6), one switch pattern:
    driven by the patterns of two strides, the supervisor returns the sequence's own phase
    objects in order -- DSP after a right heel strike, DSP_RIGHT_JOINTS after a left one --
    and a repeated pattern keeps the phase."""
    from types import SimpleNamespace

    from exo_pin.control.supervisor import FootSwitchSupervisor
    from exo_pin.phases import DSP, DSP_RIGHT_JOINTS, LSP, WALKING_SEQUENCE

    assert DSP_RIGHT_JOINTS.name == "DSP" and DSP_RIGHT_JOINTS.foot_switches == DSP.foot_switches
    assert DSP_RIGHT_JOINTS.independent == (6, 7, 8) and DSP_RIGHT_JOINTS.contacts == DSP.contacts
    sup = FootSwitchSupervisor(sequence=WALKING_SEQUENCE, max_skip=1)
    plant = SimpleNamespace(phase=LSP)
    seen = []
    for target in WALKING_SEQUENCE[1:] + WALKING_SEQUENCE[:1] + WALKING_SEQUENCE[1:]:
        for _ in range(2):  # the second sample: same pattern, same phase
            sup.switches = lambda t, plant, x, key=target.foot_switches: key
            plant.phase = sup.phase(0.0, plant, None)
            assert plant.phase is target, (target, plant.phase)
        seen.append(plant.phase)
    assert seen[1] is DSP and seen[5] is DSP_RIGHT_JOINTS and seen[9] is DSP and seen[13] is DSP_RIGHT_JOINTS
    assert [name for _, name in sup.transitions] == [p.name for p in seen]


# ----------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def one_step(tmp_path_factory):
    out = tmp_path_factory.mktemp("walk1")
    params = WalkParameters(contact="phase", log_rate=1e4).with_steps(1)  # every control sample
    return run_walk(params, out_dir=out, progress=False), out


@pytest.mark.slow
def test_one_step_walk_completes(one_step):
    """One step under FARC+C2: LSP -> RHS -> DSP -> LTO -> RSP, no invariant violated, the
    constraint residual at round-off, the back force bounded, files written."""
    result, out = one_step
    m = result.metrics
    assert result.error is None, result.error
    assert m["steps_completed"] == 1
    assert m["phase_sequence"] == ["LSP", "RHS", "DSP", "LTO", "RSP"]
    assert m["constraint_residual_max"] < 1e-9
    assert max(m["force_max"]["back"][:2]) < 100.0, m["force_max"]["back"]
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["steps_completed"] == 1 and (out / "log.npz").is_file()


@pytest.mark.slow
def test_one_step_walk_keeps_the_feet_pushing(one_step):
    """The ground never pulls: at every logged sample with a foot on the ground every normal
    force is >= 0 (the acceptance of issue 7: ``feasibility_violations`` == 0, recomputed here
    from the logged signal), and C2's contact-aware allocation never had to fall back. Friction
    and centre-of-pressure violations are counted apart (the centre of pressure is not held:
    the wearer's weight is not modelled, docs/walk.md)."""
    result = one_step[0]
    m, log = result.metrics, result.log
    Fn = log["min_normal_force"]
    on_ground = np.isfinite(Fn)
    assert on_ground.sum() == m["samples_on_ground"] == log.n, "a foot is always on the ground"
    assert Fn[on_ground].min() >= 0.0, f"normal force down to {Fn[on_ground].min():.1f} N"
    assert m["feasibility_violations"] == int((~log["normal_ok"]).sum()) == 0
    assert m["min_normal_force_N"] > 0.0
    assert m["allocation_contact_fallbacks"] == {}
    for key in ("friction_violations", "cop_violations"):
        assert isinstance(m[key], int) and 0 <= m[key] <= log.n, key


@pytest.mark.slow
def test_one_step_walk_without_contact_aware_allocation_pulls_on_the_ground():
    """The ablation that shows the test above can fail: with the plain allocation (the ratio
    rule in DSP, ``normal_force_margin=None``) the trailing toe is pulled at heel off."""
    params = WalkParameters(contact="phase", normal_force_margin=None, log_rate=1e4).with_steps(1)
    result = run_walk(params, progress=False)
    m = result.metrics
    assert result.error is None and m["steps_completed"] == 1, result.error
    assert m["feasibility_violations"] > 10 and m["min_normal_force_N"] < -50.0, (
        m["feasibility_violations"],
        m["min_normal_force_N"],
    )
    assert m["feasibility_violations"] == int((result.log["min_normal_force"] < 0.0).sum())


def test_walk_parameters_reject_a_bad_margin():
    with pytest.raises(
        ParameterError, match=r"WalkParameters.normal_force_margin: expected a positive number"
    ):
        WalkParameters(normal_force_margin=-5.0)


def test_walk_blend_time_follows_the_stride():
    """0.1 s at the default 55 steps/min (bit for bit), in proportion to a shorter stride, never
    longer at a slower cadence; an explicit value is kept and checked."""
    from exo_pin.walk.parameters import BLEND_TIME, blend_time_for

    assert WalkParameters().blend_time == BLEND_TIME == 0.1
    assert WalkParameters(contact="phase").blend_time == 0.1
    fast = WalkParameters(pattern=WalkingPattern(cadence=100.0, step_length=0.6))
    assert fast.blend_time == pytest.approx(0.1 * 55.0 / 100.0, rel=1e-12)
    assert blend_time_for(120.0 / 40.0) == 0.1
    assert WalkParameters(blend_time=0.2).blend_time == 0.2
    with pytest.raises(ParameterError, match=r"WalkParameters.blend_time"):
        WalkParameters(blend_time=-1.0)


def test_walk_parameters_unload_tangential_defaults_and_rejects():
    """The unilateral walk sheds the toe's tangential force at toe off (UNLOAD_TANGENTIAL), the
    phase walk has no unloading phases (inf); a negative or NaN bound is a one-line error."""
    from exo_pin.walk.parameters import UNLOAD_TANGENTIAL

    assert WalkParameters().unload_tangential == UNLOAD_TANGENTIAL == 1.0
    assert WalkParameters(contact="phase").unload_tangential == float("inf")
    assert WalkParameters(unload_tangential=float("inf")).unload_tangential == float("inf")
    for bad in (-1.0, float("nan"), "1"):
        with pytest.raises(ParameterError, match=r"WalkParameters.unload_tangential: expected a force >= 0"):
            WalkParameters(unload_tangential=bad)


# ----------------------------------------------------------------------------- CLI
@pytest.mark.slow
def test_cli_walk_writes_metrics_figure_and_page(tmp_path, capsys):
    out = tmp_path / "w"
    page = tmp_path / "walk.html"
    code = cli.main(["walk", "--steps", "1", "--out", str(out), "--html", str(page), "--no-progress"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    m = json.loads((out / "metrics.json").read_text())
    for key in (
        "steps_completed",
        "phase_sequence",
        "force_rms",
        "force_max",
        "min_normal_force_N",
        "feasibility_violations",
        "friction_violations",
        "cop_violations",
        "constraint_residual_max",
    ):
        assert key in m, key
    assert isinstance(m["steps_completed"], int) and len(m["force_rms"]["back"]) == 3
    assert m["actuators"]["bore_m"] == [0.025] * 6 and m["actuators"]["supply_pressure_Pa"] == 7e6
    assert len(m["force_max"]["back"]) == 3 and isinstance(m["feasibility_violations"], int)
    assert (out / "walk.png").is_file() and (out / "log.npz").is_file()
    assert "steps 1/1" in captured.out and "feasibility violations (negative normal force) 0;" in captured.out
    assert "friction violations" in captured.out and "centre of pressure outside the foot" in captured.out
    text = page.read_text()
    assert "<title>exo_pin walk: 1 steps, FARC+C2</title>" in text and len(text) > 5e5, len(text)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["walk", "--steps", "0"], "argument --steps: expected a whole number >= 1, got '0'"),
        (["walk", "--steps", "two"], "argument --steps: expected a whole number >= 1, got 'two'"),
        (["walk", "--cadence", "-5"], "argument --cadence: expected steps per minute in (0, 240], got '-5'"),
        (["walk", "--payload", "-1"], "argument --payload: expected kilograms in [0, 100], got '-1'"),
        (["walk", "--payload", "nan"], "argument --payload: expected kilograms in [0, 100], got 'nan'"),
        (["walk", "--payload", "1e4"], "argument --payload: expected kilograms in [0, 100], got '1e4'"),
        (["walk", "--payload", "inf"], "argument --payload: expected kilograms in [0, 100], got 'inf'"),
        (
            ["walk", "--plant-substeps", "0"],
            "argument --plant-substeps: expected a whole number >= 1, got '0'",
        ),
        (
            ["walk", "--double-support-margin", "-1"],
            "argument --double-support-margin: expected a number >= 0, got '-1'",
        ),
        (["walk", "--hydraulics", "no_such_file.toml"], "hydraulics file (--hydraulics)"),
    ],
)
def test_cli_walk_bad_input_is_one_line_exit_2(argv, message, capsys):
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and message in err and "Traceback" not in err, err


@pytest.mark.slow
def test_cli_walk_runs_on_another_hydraulics_file(tmp_path, capsys):
    """--hydraulics FILE: the plant and the controller run on it, and metrics.json says which."""
    out = tmp_path / "w"
    sized = Path(__file__).resolve().parents[1] / "models" / "hydraulics_sized.toml"
    code = cli.main(["walk", "--steps", "1", "--hydraulics", str(sized), "--out", str(out), "--no-progress"])
    assert code == 0, capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert m["actuators"]["bore_m"] == [0.032] * 6 and m["steps_completed"] == 1, m["actuators"]
    assert m["actuators"]["valve_flow_gain_m3_per_s_V_sqrtPa"] == [1.69e-8] * 6


def test_walk_parameters_swing_ground_defaults_and_rejects():
    """The swing's knowledge of the ground is off by default (docs/walk.md, "The trailing
    foot's lag, the swing and the ground"), can be switched on, and a non-bool is refused."""
    assert WalkParameters().swing_ground is False
    assert WalkParameters(contact="phase").swing_ground is False
    assert WalkParameters(swing_ground=True).swing_ground is True
    for bad in (1, "yes"):
        with pytest.raises(
            ParameterError, match=r"WalkParameters.swing_ground: expected True, False or None"
        ):
            WalkParameters(swing_ground=bad)
    with pytest.raises(ParameterError, match=r"WalkParameters.swing_ground: needs contact='unilateral'"):
        WalkParameters(contact="phase", swing_ground=True)


def test_cli_swing_ground_switches_it_on_and_refuses_the_phase_walk(capsys):
    """``--swing-ground`` sets WalkParameters.swing_ground; with ``--contact phase`` it is a
    one-line error (exit 2)."""
    from exo_pin.cli import build_parser
    from exo_pin.cli_walk import walk_parameters

    assert walk_parameters(build_parser().parse_args(["walk", "--swing-ground"])).swing_ground is True
    assert walk_parameters(build_parser().parse_args(["walk"])).swing_ground is False
    code = cli.main(["walk", "--contact", "phase", "--swing-ground", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "swing_ground: needs contact='unilateral'" in err, err


def test_cli_interface_stiffness_sets_the_straps_and_rejects_bad_values(capsys):
    """``--interface-stiffness`` sets the back's and cuffs' translational stiffness (the
    rotational one unchanged); left out it is the assumed 1e4 N/m; 0 or a word is a one-line
    error (exit 2)."""
    from exo_pin.cli import build_parser
    from exo_pin.cli_walk import walk_parameters
    from exo_pin.interface import DEFAULT_ROTATIONAL_STIFFNESS, DEFAULT_TRANSLATIONAL_STIFFNESS

    p = walk_parameters(build_parser().parse_args(["walk", "--interface-stiffness", "4500"]))
    assert p.interface.stiffness.tolist() == [4500.0, 4500.0, DEFAULT_ROTATIONAL_STIFFNESS] * 3
    p = walk_parameters(build_parser().parse_args(["walk"]))
    assert p.translational_stiffness == DEFAULT_TRANSLATIONAL_STIFFNESS == 1e4
    for bad in ("0", "soft"):
        code = cli.main(["walk", "--interface-stiffness", bad, "--no-progress"])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "argument --interface-stiffness" in err, err
