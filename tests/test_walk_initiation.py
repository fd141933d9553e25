"""Gait initiation (WalkingPattern.initiation_steps, first_step_fraction): the built motion's
flat footprints are spaced as specified (the first steps shorter, steady after), the hip
(Pinocchio's kinematics of the motion's configuration) passes midway between the feet in the
middle of each double support, the motion is the same bit for bit when the option is off, and
bad values are refused with one line naming the field."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from exo_pin.cli import build_parser, main
from exo_pin.cli_walk import walk_parameters
from exo_pin.exceptions import ParameterError
from exo_pin.human import WalkingMotion, WalkingPattern
from exo_pin.human.footprints import footprint_x, pace_x
from exo_pin.walk import WalkParameters

N, F = 3, 0.5


def _pattern(**fields) -> WalkingPattern:
    """The unilateral walk's pattern (standing start, start ramp) at 1 m/s (0.6 m steps), 5 steps."""
    return WalkParameters(pattern=WalkingPattern.at_speed(1.0, steps=5, **fields)).pattern


@pytest.fixture(scope="module")
def walk(exo):
    return WalkingMotion.build(exo, _pattern(initiation_steps=N, first_step_fraction=F), dt=1e-4)


def test_the_first_steps_are_shorter_then_steady(walk):
    L = walk.pattern.step_length
    left, right = walk.footprints
    prints = np.array(sorted(left + right))
    assert prints[0] == 0.0 and len(left) >= 3 and len(right) >= 3
    lengths = [L * (F + (1.0 - F) * i / N) for i in range(N)]  # 0.3, 0.4, 0.5 m
    expected = np.array(lengths + [L] * (len(prints) - 1 - N))
    np.testing.assert_allclose(np.diff(prints), expected, atol=1e-12)
    # the left prints are the even ones, the right the odd ones (the right foot leads at the start)
    np.testing.assert_allclose(prints[0::2], left, atol=0)
    np.testing.assert_allclose(prints[1::2], right, atol=0)


def test_the_hip_passes_midway_between_the_feet_in_double_support(exo, walk):
    p = walk.pattern
    D = p.double_support
    t = walk.times
    sigma_r = p.start_fraction + p.clock(t) / p.stride_time
    prints = np.array(sorted(walk.footprints[0] + walk.footprints[1]))
    fid = exo.frame_id("pelvis")
    checked = 0
    for j in range(1, len(prints)):
        knot = 0.5 * (j + 1 + D)  # the middle of the double support after footprint j strikes
        if not sigma_r[0] <= knot <= sigma_r[-1]:
            continue
        i = int(np.argmin(np.abs(sigma_r - knot)))
        pin.framesForwardKinematics(exo.model, exo.data, walk.q[i])
        hip = exo.data.oMf[fid].translation[0]
        assert hip == pytest.approx(0.5 * (prints[j - 1] + prints[j]), abs=1e-4), j
        assert pace_x(p, knot) == pytest.approx(0.5 * (prints[j - 1] + prints[j]), abs=1e-12)
        checked += 1
    assert checked >= 4
    # the pace is smooth: no jump of the hip's speed on the clock
    s = np.linspace(sigma_r[0], sigma_r[-1], 20001)
    dx = np.diff(pace_x(p, s)) / np.diff(s)
    assert np.abs(np.diff(dx)).max() < 1e-3 and dx.min() > 0.0


def test_off_the_motion_is_unchanged_bit_for_bit(exo):
    """Off (initiation_steps 0, the default), the footprints and the pace are the former closed
    forms exactly, and the first-step fraction does not matter."""
    plain = _pattern()
    assert plain.initiation_steps == 0
    L, D = plain.step_length, plain.double_support
    n = np.arange(-2.0, 12.0)
    assert np.array_equal(footprint_x(plain, n, 0), 2.0 * L * n)
    assert np.array_equal(footprint_x(plain, n, 1), 2.0 * L * n - L)
    s = np.linspace(0.5, 6.0, 1001)
    assert np.array_equal(pace_x(plain, s), 2.0 * L * (s - 1.0 - 0.5 * D) + 0.5 * L)
    a = WalkingMotion.build(exo, WalkingPattern(steps=1), dt=1e-3)
    b = WalkingMotion.build(exo, WalkingPattern(steps=1, first_step_fraction=0.3), dt=1e-3)
    for name in ("q", "v", "poses", "velocities", "foot_states", "feet"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("initiation_steps", -1),
        ("initiation_steps", 1.5),
        ("initiation_steps", True),
        ("first_step_fraction", 0.0),
        ("first_step_fraction", 1.2),
        ("first_step_fraction", float("nan")),
        ("first_step_fraction", "half"),
        ("initiation_shift", -0.01),
        ("initiation_shift", 0.5),  # beyond the default step length, 0.35 m
        ("initiation_shift", float("inf")),
    ],
)
def test_bad_values_are_refused_naming_the_field(field, value):
    with pytest.raises(ParameterError) as info:
        WalkingPattern(**{field: value})
    msg = str(info.value)
    assert msg.startswith(f"WalkingPattern.{field}: ") and "\n" not in msg, msg


@pytest.mark.parametrize(
    "argv",
    [
        ["--initiation-steps", "-1"],
        ["--initiation-steps", "1.5"],
        ["--initiation-steps", "2", "--first-step-fraction", "0"],
        ["--initiation-steps", "2", "--first-step-fraction", "1.5"],
        ["--first-step-fraction", "0.5"],  # without --initiation-steps
        ["--initiation-shift", "-0.1"],
        ["--initiation-shift", "0.5"],  # beyond the step length (0.35 m)
    ],
)
def test_the_cli_refuses_bad_values_with_one_line(tmp_path, capsys, argv):
    out = tmp_path / "out"
    assert main(["walk", *argv, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ("initiation-" in err or "first-step" in err), err
    assert not out.exists()


def test_the_cli_sets_the_pattern():
    argv = ["walk", "--initiation-steps", "2", "--first-step-fraction", "0.7", "--initiation-shift", "0.1"]
    p = walk_parameters(build_parser().parse_args(argv)).pattern
    assert (p.initiation_steps, p.first_step_fraction, p.initiation_shift) == (2, 0.7, 0.1)
    p = walk_parameters(build_parser().parse_args(["walk"])).pattern
    assert (p.initiation_steps, p.initiation_shift) == (0, 0.0)


def test_the_shift_puts_the_standing_hip_ahead_then_fades(exo):
    """With initiation_shift the standing hip is that far ahead of midway between the feet
    (the pace, by Pinocchio's kinematics of the motion), and midway again from the middle of
    the second double support on."""
    shift = 0.12
    p = _pattern(initiation_steps=1, first_step_fraction=F, initiation_shift=shift)
    walk = WalkingMotion.build(exo, p, dt=1e-4)
    prints = np.array(sorted(walk.footprints[0] + walk.footprints[1]))
    fid = exo.frame_id("pelvis")

    def hip(i):
        pin.framesForwardKinematics(exo.model, exo.data, walk.q[i])
        return exo.data.oMf[fid].translation[0]

    assert hip(0) == pytest.approx(0.5 * (prints[0] + prints[1]) + shift, abs=1e-9)
    D = p.double_support
    sigma_r = p.start_fraction + p.clock(walk.times) / p.stride_time
    for j in (2, 3):
        i = int(np.argmin(np.abs(sigma_r - 0.5 * (j + 1 + D))))
        assert hip(i) == pytest.approx(0.5 * (prints[j - 1] + prints[j]), abs=1e-4), j
