"""The wearer's weight on the foot plates (exo_pin.human.wearer.WearerLoad): the schedule's
properties, each recomputed from the wearer's motion (its foot states and the Pinocchio
kinematics of its configuration), not from the schedule's own formulas."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from phase_states import consistent_state

from exo_pin.human import WalkingMotion, WalkingPattern
from exo_pin.human.walking import FLAT_FOOT, HEEL, SWING, TOE
from exo_pin.human.wearer import PlateWrench, WearerLoad
from exo_pin.model import ExoModel
from exo_pin.phases import phase_by_name

MASS, G = 75.0, 9.81


@pytest.fixture(scope="module")
def exo():
    return ExoModel.from_urdf()


@pytest.fixture(scope="module")
def standing(exo):
    """A standing start (both feet flat, at rest) at 60 steps/min: a stride of exactly 2 s."""
    pattern = WalkingPattern(
        steps=4, cadence=60.0, start_ramp=0.6, start_fraction=WalkingPattern().standing_start
    )
    walk = WalkingMotion.build(exo, pattern, dt=1e-4)
    return walk, WearerLoad(walk, MASS, exo)


def _points_along_sole(exo, walk, i):
    """Per foot, (heel x, toe x) along its sole [m] at the wearer's sample i (kinematics)."""
    model, data = exo.model, exo.data
    pin.framesForwardKinematics(model, data, walk.q[i])
    out = []
    for side in ("l", "r"):
        S = data.oMf[exo.frame_id(f"{side}_sole")]
        out.append(
            tuple(
                float(S.actInv(data.oMf[exo.frame_id(f"{side}_{p}")]).translation[0]) for p in ("heel", "toe")
            )
        )
    return out


def test_a_standing_wearer_puts_exactly_its_weight_on_the_plates(standing):
    walk, loads = standing
    assert walk.phase_name_at(0.0) == "DSP"
    assert np.all(walk.foot_states[0] == FLAT_FOOT)
    total = loads.force[0].sum()
    assert total == pytest.approx(MASS * G, rel=1e-12), total
    assert loads.force[0].min() > 0.1 * MASS * G, loads.force[0]  # both feet carry a share


def test_over_a_stride_at_pace_the_plates_carry_the_weight_on_average(standing):
    walk, loads = standing
    stride = round(walk.pattern.stride_time / walk.spacing)
    assert stride * walk.spacing == pytest.approx(walk.pattern.stride_time, rel=1e-12)
    start = round(1.0 / walk.spacing)  # after the 0.6 s ramp
    mean = loads.force[start : start + stride].sum(axis=1).mean()
    assert mean == pytest.approx(MASS * G, rel=1e-7), mean
    peak, low = (
        loads.force[start : start + stride].sum(axis=1).max(),
        loads.force[start : start + stride].sum(axis=1).min(),
    )
    assert peak > 1.1 * MASS * G and low < 0.9 * MASS * G, (peak, low)  # the double hump


def test_a_foot_in_the_air_carries_nothing_and_one_alone_carries_all(standing):
    walk, loads = standing
    states = np.asarray(walk.foot_states)
    total = loads.force.sum(axis=1)
    for k in range(2):
        assert np.all(loads.force[states[:, k] == SWING, k] == 0.0)
        alone = (states[:, k] != SWING) & (states[:, 1 - k] == SWING)
        assert alone.any()
        np.testing.assert_allclose(loads.force[alone, k], total[alone], rtol=1e-12)


def test_the_centre_of_pressure_is_on_the_pivot_while_the_foot_pivots(exo, standing):
    """Heel pivot: at the heel point; toe pivot: at the toe point; flat: between, moving
    forward (the heel and toe positions by Pinocchio's kinematics of the wearer's q)."""
    walk, loads = standing
    states = np.asarray(walk.foot_states)
    checked = {HEEL: 0, TOE: 0, FLAT_FOOT: 0}
    for i in range(0, states.shape[0], 997):
        geo = _points_along_sole(exo, walk, i)
        for k in range(2):
            x_h, x_t = geo[k]
            s, cop = states[i, k], loads.cop[i, k]
            if s == HEEL:
                assert cop == pytest.approx(x_h, abs=1e-9)
            elif s == TOE:
                assert cop == pytest.approx(x_t, abs=1e-9)
            elif s == FLAT_FOOT:
                assert x_h - 1e-9 <= cop <= x_t + 1e-9
            if s in checked:
                checked[s] += 1
    assert min(checked.values()) > 0, checked
    flat = states[:, 0] == FLAT_FOOT
    runs = np.flatnonzero(np.diff(flat.astype(int)) != 0)
    assert np.all(np.diff(loads.cop[: runs[0], 0]) >= -1e-15)  # rolls forward over a flat stance


def test_plate_wrench_counts_only_the_feet_a_phase_has_in_stance(exo, standing):
    walk, loads = standing
    f = loads.at(0.0)
    plate = PlateWrench(exo)
    q = np.array(walk.at(0.0).q)
    both = plate(q, f)
    assert (
        np.all(both[:3] == 0.0)
        and both[4] == pytest.approx(-f.force[0])
        and both[7] == pytest.approx(-f.force[1])
    )
    left = plate(q, f, phase_by_name("LSP"))
    np.testing.assert_array_equal(left[3:6], both[3:6])
    np.testing.assert_array_equal(left[6:9], 0.0)
    np.testing.assert_array_equal(plate(q, f, phase_by_name("DSP")), both)


@pytest.mark.parametrize("phase_name", ["LSP", "DSP", "RHS", "LTO"])
def test_c2_takes_the_plate_loads_of_its_stance_feet_as_known_wrenches(exo, standing, phase_name):
    """C2 given the plates' measured loads (Measurement.foot_loads) commands exactly what it
    commands when those loads' wrenches are added to F_hm for the feet its phase has in stance
    (a swing foot's plate is not held up). On a foot locked flat the ground carries its plate's
    load whole (the command is the one that ignores it); on a foot pivoting on its heel or toe
    the load turns it, and the command differs."""
    from exo_pin.control.arc import AdaptiveRobustLowLevel
    from exo_pin.control.controller import ControllerContext, DesiredMotion, Measurement
    from exo_pin.control.presets import GAINS
    from exo_pin.hydraulics import HydraulicParameters

    _, loads = standing
    hyd = HydraulicParameters.from_toml()
    phase = phase_by_name(phase_name)
    q, v, targets = consistent_state(exo, phase, np.random.default_rng(3))
    f = loads.at(0.0)
    P1, P2 = np.full(6, 3.0e6), np.full(6, 2.5e6)
    F = np.zeros(9)
    W = PlateWrench(exo)(q, f, phase)
    if phase_name == "LSP":
        assert np.all(W[6:] == 0.0) and W[4] < 0.0

    def command(F_hm, foot_loads):
        c2 = AdaptiveRobustLowLevel(GAINS["C2"], backend="reference")
        m = Measurement(0.0, q, P1, P2, F_hm, phase.foot_switches, phase, v, foot_loads)
        c2.reset(ControllerContext(exo, hyd, phase, 1e-4, m, targets))
        return c2.command(0.0, m, DesiredMotion(q, v, np.zeros(9)))

    with_loads = command(F, f)
    np.testing.assert_array_equal(with_loads, command(F + W, None))
    change = np.abs(with_loads - command(F, None)).max()
    if phase_name in ("LSP", "DSP"):  # every stance foot flat and locked
        assert change < 1e-9, change
    else:
        assert change > 1e-3, f"the loads change the command by {change}"


def test_the_unilateral_walk_stands_a_75_kg_wearer_and_ramps_by_its_speed():
    from exo_pin.exceptions import ParameterError
    from exo_pin.walk import WalkParameters
    from exo_pin.walk.parameters import START_RAMP_MIN, WEARER_MASS, start_ramp_for

    p = WalkParameters()
    assert p.wearer_mass == WEARER_MASS == 75.0 and p.standing_start is True
    assert p.pattern.start_fraction == p.pattern.standing_start
    assert WalkParameters(contact="phase").wearer_mass == 0.0
    assert WalkParameters(contact="phase").pattern.start_fraction == WalkingPattern().start_fraction
    assert WalkParameters(wearer_mass=0.0).wearer_mass == 0.0
    fast = WalkingPattern(cadence=100.0, step_length=0.6)
    assert fast.speed == pytest.approx(1.0)
    assert WalkParameters(pattern=fast).start_ramp == pytest.approx(1.875)
    assert start_ramp_for(0.1) == START_RAMP_MIN
    assert WalkParameters(pattern=fast, start_ramp=0.6).start_ramp == 0.6
    assert p.balance.normal_margin == 80.0  # WEARER_BALANCE_MARGIN: the wearer presses the feet flat
    assert WalkParameters(wearer_mass=0.0).balance.normal_margin == 40.0
    with pytest.raises(ParameterError, match="standing_start"):
        WalkParameters(standing_start=1)
    with pytest.raises(ParameterError, match="start_fraction"):
        WalkingPattern(start_fraction=0.3)  # neither in the right swing nor standing
    lo, hi = WalkingPattern().standing_window
    assert WalkingPattern(start_fraction=lo).start_fraction == lo and hi > lo


def test_cop_shift_moves_the_centre_of_pressure_forward_within_the_sole(exo, standing):
    """WearerLoad(cop_shift=d): every loaded sample's centre of pressure is the unshifted one
    plus d, clipped to the sole's heel and toe points (kinematics); the loads are unchanged."""
    walk, plain = standing
    d = 0.04
    shifted = WearerLoad(walk, MASS, exo, cop_shift=d)
    np.testing.assert_array_equal(shifted.force, plain.force)
    (lh, lt), (rh, rt) = _points_along_sole(exo, walk, 0)
    lo, hi = np.array([lh, rh]), np.array([lt, rt])
    expected = np.clip(plain.cop + d, lo, hi)
    np.testing.assert_allclose(shifted.cop, expected, rtol=0, atol=1e-12)
    loaded = plain.force > 0.0
    moved = shifted.cop[loaded] - plain.cop[loaded]
    assert moved.max() == pytest.approx(d, abs=1e-12) and moved.min() >= -1e-12
    assert (moved < d - 1e-9).any(), "test data: some samples must be clipped at the toe"
    for bad in (float("nan"), "0.1", True):
        with pytest.raises(Exception, match="cop_shift: expected a finite distance"):
            WearerLoad(walk, MASS, exo, cop_shift=bad)


def test_lean_cop_shift_stands_the_combined_centre_of_mass_over_the_hip(exo, standing):
    """lean_cop_shift: with the wearer's centre of mass d ahead of the hip, the combined centre
    of mass of wearer and exoskeleton (with a 20 kg pack behind the hip) is over the hip on
    average: the exoskeleton's centre of mass summed link by link from the model's inertias
    (not Pinocchio's centerOfMass)."""
    from exo_pin.human.wearer import lean_cop_shift

    walk, _ = standing
    packed = exo.with_added_mass("pelvis", 20.0, (-0.12, 0.35, 0.0))
    model = packed.model
    data = model.createData()
    qs = walk.q[:: max(1, len(walk.q) // 50)]
    d = lean_cop_shift(packed, qs, MASS)
    m_e = sum(model.inertias[j].mass for j in range(1, model.njoints))
    gaps = []
    for q in qs:
        pin.forwardKinematics(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        moment = sum(
            model.inertias[j].mass * (data.oMi[j].act(model.inertias[j].lever))[0]
            for j in range(1, model.njoints)
        )
        gaps.append(data.oMf[packed.frame_id("pelvis")].translation[0] - moment / m_e)
    combined = MASS * d - m_e * np.mean(gaps)  # (m_w (hip + d) + m_e com) - (m_w + m_e) hip, averaged
    assert abs(combined) < 1e-9, combined
    assert 0.02 < d < 0.06, f"a 20 kg pack 12 cm behind the hip: the lean is centimetres, got {d}"
