"""FARC's balancing force reference (exo_pin.control.balance) and the walk's start ramp.

The reference is checked against an independent computation of the ground wrench: Pinocchio's
centroidal momentum rate (not the rnea base rows the reference uses) gives the total external
wrench the motion needs; minus gravity and the back's force, the rest is the stance foot's,
and its heel and toe shares must keep the margin exactly where the reference is needed.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from exo_pin.control.balance import BalanceReference, BalancingForceReference
from exo_pin.exceptions import ParameterError
from exo_pin.human import WalkingMotion, WalkingPattern
from exo_pin.phases import phase_by_name

DT = 1e-4


@pytest.fixture(scope="module")
def motion(exo):
    return WalkingMotion.build(exo, WalkingPattern(steps=2), dt=DT)


def _state(motion, t):
    """q, v and the central-difference acceleration of the human at t."""
    h = 10 * DT
    a = (np.array(motion.at(t + h).v) - np.array(motion.at(t - h).v)) / (2 * h)
    s = motion.at(t)
    return np.array(s.q), np.array(s.v), a


def _shares(exo, q, v, a, F_back_x, side):
    """(heel, toe) normal forces [N] of the stance foot from the centroidal momentum rate."""
    model = exo.model
    data = model.createData()
    dh = pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a)  # about the CoM, world axes
    com = data.com[0]
    mass = pin.computeTotalMass(model)
    f_ext = dh.linear - mass * model.gravity.linear
    m_ext = dh.angular.copy()  # about the CoM
    pin.framesForwardKinematics(model, data, q)
    back = data.oMf[exo.frame_id("back")].translation
    F = np.array([F_back_x, 0.0, 0.0])
    f_ground = f_ext - F
    m_ground = m_ext - np.cross(back - com, F)  # the ground's moment about the CoM
    heel = data.oMf[exo.frame_id(f"{side}_heel")].translation
    toe = data.oMf[exo.frame_id(f"{side}_toe")].translation
    # two vertical-and-tangential point forces at heel and toe carry f_ground and m_ground:
    # moment about the heel: (toe - heel) x (f_toe) + (heel - com) x f_ground = m_ground (z)
    m_heel = m_ground[2] - np.cross(heel - com, f_ground)[2]
    L = toe[0] - heel[0]
    fy_toe = m_heel / L  # both points at ground height (a flat foot): only f_y has an arm
    return f_ground[1] - fy_toe, fy_toe, f_ground


def test_reference_keeps_the_stance_foot_margin_where_the_motion_alone_would_not(exo, motion):
    settings = BalanceReference(normal_margin=40.0, mu=0.8)
    ref = BalancingForceReference(settings)
    ref.reset(exo, DT)
    needed = 0
    for t in np.arange(0.62, 1.0, 0.04):
        name = motion.phase_name_at(t)
        if name not in ("LSP", "RSP"):
            continue
        side = "l" if name == "LSP" else "r"
        q, v, a = _state(motion, t)
        ref.update(q, np.zeros(9), phase_by_name(name), v, a)
        f = ref.target
        heel, toe, fg = _shares(exo, q, v, a, f, side)
        assert min(heel, toe) >= settings.normal_margin - 1e-3, (t, heel, toe, f)
        assert abs(fg[0]) <= settings.mu * fg[1] + 1e-6, (t, fg)
        if abs(f) > 1e-3:  # needed: the margin row is active and the motion alone breaks it
            needed += 1
            assert min(heel, toe) == pytest.approx(settings.normal_margin, abs=1e-3), (t, heel, toe, f)
            heel0, toe0, _ = _shares(exo, q, v, a, 0.0, side)
            assert min(heel0, toe0) < settings.normal_margin - 1.0, (t, heel0, toe0)
    assert needed >= 3, "the check never met a sample that needs the reference"
    assert ref.infeasible == 0


def test_reference_is_filtered_and_counts_infeasible_samples(exo, motion):
    ref = BalancingForceReference(BalanceReference(bandwidth=50.0))
    ref.reset(exo, DT)
    t = 0.72
    q, v, a = _state(motion, t)
    phase = phase_by_name(motion.phase_name_at(t))
    out = ref.update(q, np.zeros(9), phase, v, a)
    assert ref.target != 0.0
    assert abs(out[0]) < 0.01 * abs(ref.target)  # one sample of a 50 rad/s filter
    for _ in range(2000):  # 0.2 s = 10 time constants
        out = ref.update(q, np.zeros(9), phase, v, a)
    assert out[0] == pytest.approx(ref.target, rel=1e-3)
    assert np.count_nonzero(out) == 1
    impossible = BalancingForceReference(BalanceReference(normal_margin=1e4, max_force=1.0))
    impossible.reset(exo, DT)
    impossible.update(q, np.zeros(9), phase, v, a)
    assert impossible.infeasible == 1 and impossible.target == 0.0


@pytest.mark.parametrize(
    ("field", "value"), [("mu", 0.0), ("bandwidth", -1.0), ("normal_margin", -1.0), ("component", 9)]
)
def test_balance_reference_refuses_bad_settings(field, value):
    with pytest.raises(ParameterError, match=rf"BalanceReference\.{field}"):
        BalanceReference(**{field: value})


def test_start_ramp_starts_the_wearer_at_rest_and_keeps_the_gait(exo):
    plain = WalkingPattern(steps=1)
    ramped = WalkingPattern(steps=1, start_ramp=0.4)
    assert ramped.duration == pytest.approx(plain.duration + 0.2, abs=1e-12)
    t = np.linspace(0.0, 1.0, 2001)
    s = ramped.clock(t)
    ds = np.gradient(s, t)
    assert s[0] == 0.0 and s[1] < 1e-6 * t[1]  # zero rate (and acceleration) at t = 0
    assert np.all(np.diff(s) >= 0.0)
    assert np.allclose(s[t >= 0.4], t[t >= 0.4] - 0.2, atol=1e-12)
    assert abs(ds[t > 0.4] - 1.0).max() < 1e-6
    assert np.array_equal(plain.clock(t), t)
    m0 = WalkingMotion.build(exo, plain, dt=1e-3)
    m1 = WalkingMotion.build(exo, ramped, dt=1e-3)
    assert np.abs(np.array(m1.at(0.0).v)).max() < 1e-6  # at rest
    assert np.array_equal(m0.at(0.0).q, m1.at(0.0).q)  # the same first pose
    # after the ramp the walk is the plain one 0.2 s later
    for t0 in (0.5, 0.8):
        assert np.allclose(m1.at(t0 + 0.2).q, m0.at(t0).q, atol=1e-9)
    with pytest.raises(ParameterError, match="start_ramp"):
        WalkingPattern(start_ramp=-1.0)
