"""The swing knows the ground (WalkParameters.swing_ground): the soles' load cells
(Plant.ground_loads, Measurement.ground_loads), their wrench on a swing foot
(SwingGroundWrench), C2 taking it as a known wrench (ARCGains.swing_ground_known) and the
supervisor keeping the swing when a toe grazes the ground (keep_swing_on_graze).

The wrench is checked by virtual work against Pinocchio's frame Jacobians (an independent path
from its lever-arm formula), the plant's loads against the same step's forward-dynamics
wrenches, the supervisor on scripted switch patterns.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from phase_states import consistent_state

from exo_pin import phases
from exo_pin.contact import POINT_FRAMES, PointLoads, UnilateralContact
from exo_pin.contact.sensing import SwingGroundWrench
from exo_pin.control.supervisor import ContactSwitchSupervisor
from exo_pin.exceptions import ParameterError

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _loads(**points) -> PointLoads:
    """PointLoads with (F_t, F_n) [N] on the named points, zero elsewhere."""
    normal, tangential = np.zeros(4), np.zeros(4)
    for name, (ft, fn) in points.items():
        k = POINT_FRAMES.index(name)
        normal[k], tangential[k] = fn, ft
    return PointLoads(normal, tangential, normal.reshape(2, 2).sum(1), tangential.reshape(2, 2).sum(1))


def test_swing_ground_wrench_does_the_points_virtual_work_at_the_cuff(exo):
    """In RSP (the left foot in the air) forces on the left heel and toe become a wrench W at the
    left cuff with J_cuff^T W = sum J_point^T F (Pinocchio's Jacobians, LOCAL_WORLD_ALIGNED):
    the same generalized force. The stance (right) foot's load is the phase's and is left out;
    nothing on a swing point gives None, and so does a phase with both feet down."""
    q, _, _ = consistent_state(exo, phases.RSP, np.random.default_rng(4))
    loads = _loads(l_toe=(-12.0, 85.0), l_heel=(3.0, 20.0), r_heel=(40.0, 700.0))
    W = SwingGroundWrench(exo)(q, loads, phases.RSP)
    data = exo.model.createData()
    pin.computeJointJacobians(exo.model, data, q)
    pin.updateFramePlacements(exo.model, data)

    def J(name):
        return pin.getFrameJacobian(exo.model, data, exo.frame_id(name), _LWA)

    expected = J("l_toe")[[0, 1]].T @ [-12.0, 85.0] + J("l_heel")[[0, 1]].T @ [3.0, 20.0]
    got = J("l_cuff")[[0, 1, 5]].T @ W[3:6]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-10 * np.abs(expected).max())
    np.testing.assert_array_equal(W[:3], 0.0)
    np.testing.assert_array_equal(W[6:], 0.0)
    sensor = SwingGroundWrench(exo)
    assert sensor(q, _loads(r_heel=(40.0, 700.0), r_toe=(0.0, 300.0)), phases.RSP) is None
    assert sensor(q, _loads(l_toe=(1.0, 85.0)), phases.DSP) is None


def test_the_plant_reports_the_step_start_ground_loads_of_its_dynamics(exo):
    """Plant.ground_loads after a unilateral step: per foot, the normal and tangential totals
    equal the F_L, F_R the same step's outputs give (the forward dynamics' sole wrenches at
    the step's start); the phase-locked plant reports none."""
    from exo_pin.hydraulics import HydraulicParameters
    from exo_pin.plant import Plant, static_initial_state

    hyd = HydraulicParameters.from_toml()
    q, v, _ = consistent_state(exo, phases.DSP, np.random.default_rng(1))
    plant = Plant(exo, hyd, phases.DSP, contact=UnilateralContact(exo, 0.8))
    x = static_initial_state(plant, q, 0.0 * v)
    assert plant.ground_loads is None
    outputs: dict = {}
    plant.advance(0.0, 1e-4, x, np.zeros(6), 1e-4, outputs)
    g = plant.ground_loads
    for k, F in enumerate((outputs["F_L"], outputs["F_R"])):
        assert g.foot_normal[k] == pytest.approx(F[1], rel=1e-9)
        assert g.foot_tangential[k] == pytest.approx(F[0], rel=1e-9, abs=1e-9)
        assert g.normal[2 * k : 2 * k + 2].sum() == pytest.approx(F[1], rel=1e-9)
    assert g.foot_normal.sum() > 100.0, "test data: the feet must carry the exoskeleton"
    locked = Plant(exo, hyd, phases.DSP)
    locked.advance(0.0, 1e-4, static_initial_state(locked, q, 0.0 * v), np.zeros(6), 1e-4)
    assert locked.ground_loads is None


@pytest.mark.parametrize("known", [True, False])
def test_c2_takes_a_swing_foots_ground_force_as_a_known_wrench(exo, known):
    """C2 given the soles' loads (Measurement.ground_loads) in RSP commands exactly what it
    commands with the swing foot's wrench added to F_hm when ARCGains.swing_ground_known, and
    what it commands without the loads otherwise; the stance foot's load never changes it."""
    from dataclasses import replace

    from exo_pin.control.arc import AdaptiveRobustLowLevel
    from exo_pin.control.controller import ControllerContext, DesiredMotion, Measurement
    from exo_pin.control.presets import GAINS
    from exo_pin.hydraulics import HydraulicParameters

    hyd = HydraulicParameters.from_toml()
    phase = phases.RSP
    q, v, targets = consistent_state(exo, phase, np.random.default_rng(3))
    P1, P2 = np.full(6, 3.0e6), np.full(6, 2.5e6)
    F = np.zeros(9)
    gains = {k: replace(g, swing_ground_known=known) for k, g in GAINS["C2"].items()}

    def command(F_hm, ground):
        c2 = AdaptiveRobustLowLevel(gains, backend="reference")
        m = Measurement(0.0, q, P1, P2, F_hm, phase.foot_switches, phase, v, None, ground)
        c2.reset(ControllerContext(exo, hyd, phase, 1e-4, m, targets))
        return c2.command(0.0, m, DesiredMotion(q, v, np.zeros(9)))

    toe = _loads(l_toe=(-10.0, 60.0), r_heel=(30.0, 600.0))
    W = SwingGroundWrench(exo)(q, toe, phase).copy()
    plain = command(F, None)
    with_toe = command(F, toe)
    if known:
        np.testing.assert_array_equal(with_toe, command(F + W, None))
        change = np.abs(with_toe - plain).max()
        assert change > 1e-3, f"the toe's force changes the command by {change}"
    else:
        np.testing.assert_array_equal(with_toe, plain)
    np.testing.assert_array_equal(command(F, _loads(r_heel=(30.0, 600.0))), plain)
    with pytest.raises(ParameterError, match=r"ARCGains\.swing_ground_known"):
        replace(gains["default"], swing_ground_known=1)


class _Wearer:
    def __init__(self):
        self.switches = (True, True, True, True)

    def foot_switches(self, t):
        return self.switches


def _run(script, keep):
    wearer = _Wearer()
    plant = SimpleNamespace(phase=phases.LTO, switches=(False, True, True, True))
    plant.foot_switches = lambda: plant.switches
    sup = ContactSwitchSupervisor(
        sequence=phases.UNILATERAL_WALKING_SEQUENCE, max_skip=1, wearer=wearer, keep_swing_on_graze=keep
    )
    got = []
    for k, (w, exo_switches) in enumerate(script):
        wearer.switches, plant.switches = w, exo_switches
        got.append(sup.phase(1e-4 * k, plant, None))
    return got, sup


def test_a_toe_that_grazes_after_toe_off_keeps_the_swing_while_the_wearers_toe_is_up():
    """LTO -> LEFT_TOE_OFF (the wearer lifts the toe) -> RSP (the plant lifts it); the plant's
    toe touching again steps back into LEFT_TOE_OFF by default, and keeps RSP with
    keep_swing_on_graze while the wearer's toe is up (not when it is down)."""
    up, down = (False, False, True, True), (False, True, True, True)
    graze = (False, True, True, True)
    script = [(down, graze), (up, graze), (up, (False, False, True, True)), (up, graze), (up, graze)]
    got, _ = _run(script, keep=False)
    assert got == [phases.LTO, phases.LEFT_TOE_OFF, phases.RSP, phases.LEFT_TOE_OFF, phases.LEFT_TOE_OFF]
    got, sup = _run(script, keep=True)
    assert got == [phases.LTO, phases.LEFT_TOE_OFF, phases.RSP, phases.RSP, phases.RSP]
    assert sup.unmodelled == [], "a kept graze is not an unmodelled pattern"
    got, _ = _run([*script[:3], (down, graze)], keep=True)
    assert got[-1] is phases.LEFT_TOE_OFF
    with pytest.raises(ParameterError, match="keep_swing_on_graze"):
        ContactSwitchSupervisor(keep_swing_on_graze=1)


def test_a_heel_that_lands_again_after_heel_off_still_steps_back():
    """The heel off's step back (LTO -> DSP_LEFT_HEEL_OFF when the lifted heel lands again) is
    kept with keep_swing_on_graze: it is what lands a bounced heel off."""
    heel_up = (False, True, True, True)
    script = [(heel_up, heel_up), (heel_up, (True, True, True, True))]
    for keep in (False, True):
        got, _ = _run(script, keep)
        assert got == [phases.LTO, phases.DSP_LEFT_HEEL_OFF], keep
