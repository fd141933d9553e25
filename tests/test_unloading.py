"""The unilateral walk's heel off and toe off by unloading (Phase.unloading), the allocation's
smoothing, and FARC's entry blend.

The unloaded heel's share is checked on the KKT forward dynamics of the phase (an independent
path from the allocation's contact_force_map), the supervisor on scripted switch patterns.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
from phase_states import consistent_state

from exo_pin import constrained, phases
from exo_pin import hydraulics as hy
from exo_pin.control import allocation as al
from exo_pin.control.balance import BalanceReference, BalancingForceReference
from exo_pin.control.supervisor import ContactSwitchSupervisor
from exo_pin.exceptions import ParameterError


@pytest.fixture(scope="module")
def params() -> hy.HydraulicParameters:
    return hy.HydraulicParameters.from_toml()


def _dsp_state(exo, params, seed=2):
    q, v, _ = consistent_state(exo, phases.DSP, np.random.default_rng(seed))
    v = 0.2 * v
    red = constrained.reduced_model(exo, phases.DSP, q, v)
    h = hy.moment_arm(params, q[3:])
    F = np.array([8.0, -5.0, 0.3, 0.0, 0.0, 0.0, 2.0, 1.0, 0.1])
    return q, v, red, h, F, red.G + 0.5


def _left_heel_share(exo, params, q, v, h, P, F):
    """The left sole's heel share of its normal force [N] from the forward dynamics' centre of
    pressure and the heel and toe frames (in the sole's frame, from Pinocchio)."""
    tau = h * P + hy.friction_torques(params, q[3:], v[3:])
    fd = constrained.forward_dynamics(exo, phases.DSP, q, v, tau, F)
    rep = constrained.contact_feasibility(exo, phases.DSP, q, fd)
    sole = next(c for c in rep.contacts if c.frame == "l_sole")
    data = exo.model.createData()
    pin.framesForwardKinematics(exo.model, data, q)
    S = data.oMf[exo.frame_id("l_sole")]
    x_h = S.actInv(data.oMf[exo.frame_id("l_heel")]).translation[0]
    x_t = S.actInv(data.oMf[exo.frame_id("l_toe")]).translation[0]
    return sole.normal_force * (x_t - sole.cop) / (x_t - x_h)


def test_unloading_phases_are_their_models_with_points_to_unload():
    for p in (*phases.ALL_PHASES, phases.DSP_RIGHT_JOINTS):
        assert p.unloading == ()
    for off, base, point in (
        (phases.DSP_LEFT_HEEL_OFF, phases.DSP, "l_heel"),
        (phases.DSP_RIGHT_HEEL_OFF, phases.DSP_RIGHT_JOINTS, "r_heel"),
        (phases.LEFT_TOE_OFF, phases.LTO, "l_toe"),
        (phases.RIGHT_TOE_OFF, phases.RTO, "r_toe"),
    ):
        assert off.unloading == (point,)
        assert (off.name, off.contacts, off.independent, off.controlled, off.foot_switches) == (
            base.name, base.contacts, base.independent, base.controlled, base.foot_switches,
        )  # fmt: skip


def test_unloading_allocation_ramps_the_heel_share_below_zero(exo, params):
    """DSP_LEFT_HEEL_OFF: the first sample is the plain contact-aware allocation; then the left
    heel's share (forward dynamics) stays under the bound that falls linearly to -unload_force
    over unload_samples, and B_r h P = tau_d holds throughout."""
    q, v, red, h, F, tau_d = _dsp_state(exo, params)
    n, f_end = 10, 10.0
    settings = al.ContactAllocation(normal_margin=5.0, unload_samples=n, unload_force=f_end)
    plain = al.ContactAwareAllocator(exo, phases.DSP, params, settings)(red, h, tau_d, q, v=v, F_hm=F)
    alloc = al.ContactAwareAllocator(exo, phases.DSP_LEFT_HEEL_OFF, params, settings)
    P0 = alloc(red, h, tau_d, q, v=v, F_hm=F)
    assert np.allclose(P0, plain, rtol=1e-6, atol=1e-6)
    s0 = _left_heel_share(exo, params, q, v, h, P0, F)
    assert s0 > 20.0, "test data: the heel must carry load to unload"
    for k in range(1, n + 3):
        P = alloc(red, h, tau_d, q, v=v, F_hm=F)
        u = min(k / n, 1.0)
        bound = (1 - u) * s0 - u * f_end
        share = _left_heel_share(exo, params, q, v, h, P, F)
        assert share <= bound + 1e-6 * abs(s0), (k, share, bound)
        assert np.abs((red.B * h) @ P - tau_d).max() < 1e-8 * np.abs(tau_d).max()
    assert share == pytest.approx(-f_end, abs=1e-6 * abs(s0))


def _toe_force(exo, params, phase, q, v, h, P, F):
    """(normal, tangential) force [N] on the left toe from the phase's KKT forward dynamics."""
    tau = h * P + hy.friction_torques(params, q[3:], v[3:])
    fd = constrained.forward_dynamics(exo, phase, q, v, tau, F)
    toe = next(c for c in constrained.contact_feasibility(exo, phase, q, fd).contacts if c.frame == "l_toe")
    return toe.normal_force, toe.tangential_force


def test_unloading_toe_sheds_its_tangential_force_with_its_normal_force(exo, params):
    """LEFT_TOE_OFF with unload_tangential: after the first sample (the plain contact-aware
    allocation) the toe's tangential force (forward dynamics) stays within the ramp from its
    first value to unload_tangential, its normal force under its own ramp to -unload_force, and
    B_r h P = tau_d throughout; without the bound the same ramp leaves the tangential force."""
    rng = np.random.default_rng(5)
    q, v, _ = consistent_state(exo, phases.LTO, rng)
    v = 0.2 * v
    red = constrained.reduced_model(exo, phases.LTO, q, v)
    h = hy.moment_arm(params, q[3:])
    F = np.array([8.0, -5.0, 0.3, 0.0, 0.0, 0.0, 2.0, 1.0, 0.1])
    tau_d = red.G + 0.5
    n, f_end, t_end = 10, 10.0, 1.0
    runs = {}
    for bound in (t_end, np.inf):
        settings = al.ContactAllocation(
            normal_margin=5.0, unload_samples=n, unload_force=f_end, unload_tangential=bound
        )
        alloc = al.ContactAwareAllocator(exo, phases.LEFT_TOE_OFF, params, settings)
        P0 = alloc(red, h, tau_d, q, v=v, F_hm=F)
        n0, t0 = _toe_force(exo, params, phases.LEFT_TOE_OFF, q, v, h, P0, F)
        forces = []
        for k in range(1, n + 3):
            P = alloc(red, h, tau_d, q, v=v, F_hm=F)
            assert np.abs((red.B * h) @ P - tau_d).max() < 1e-8 * np.abs(tau_d).max()
            forces.append((k, *_toe_force(exo, params, phases.LEFT_TOE_OFF, q, v, h, P, F)))
        runs[bound] = (n0, t0, forces)
    n0, t0, forces = runs[t_end]
    assert n0 > 20.0 and abs(t0) > 5.0 * t_end, f"test data: the toe must carry load to unload ({n0}, {t0} N)"
    for k, normal, tangential in forces:
        u = min(k / n, 1.0)
        assert normal <= (1 - u) * n0 - u * f_end + 1e-6 * n0, (k, normal)
        assert abs(tangential) <= (1 - u) * abs(t0) + u * t_end + 1e-6 * n0, (k, tangential, t0)
    assert abs(forces[-1][2]) <= t_end + 1e-6 * n0
    free = runs[np.inf][2][-1][2]
    assert abs(free) > 2.0 * t_end, f"without the bound the toe keeps {free:.3g} N tangential (test data)"
    with pytest.raises(ParameterError, match=r"ContactAllocation\.unload_tangential"):
        al.ContactAllocation(unload_tangential=-1.0)
    with pytest.raises(ParameterError, match=r"ContactAllocation\.unload_tangential"):
        al.ContactAllocation(unload_tangential=float("nan"))


def test_allocation_smoothing_moves_one_nth_of_the_way(exo, params):
    """With smoothing_samples n the allocation from a previous P_Ld on the exact set
    B_r h P = tau_d (the QP's solution plus a null-space step) goes 1/n of the way back to the
    QP's solution (rows not binding), and n = 1 is the QP's solution."""
    q, v, red, h, F, tau_d = _dsp_state(exo, params)
    P_qp = al.ContactAwareAllocator(exo, phases.DSP, params, al.ContactAllocation(normal_margin=5.0))(
        red, h, tau_d, q, v=v, F_hm=F
    )
    N = scipy.linalg.null_space(red.B * h)
    P_prev = P_qp + N @ np.full(N.shape[1], 30.0)
    assert np.abs((red.B * h) @ P_prev - tau_d).max() < 1e-8 * np.abs(tau_d).max()
    for n in (1, 10):
        settings = al.ContactAllocation(normal_margin=5.0, smoothing_samples=n)
        P = al.ContactAwareAllocator(exo, phases.DSP, params, settings)(
            red, h, tau_d, q, v=v, F_hm=F, P_prev=P_prev
        )
        target = P_prev + (P_qp - P_prev) / n
        assert np.allclose(P, target, atol=1e-3), (n, P - target)
    with pytest.raises(ParameterError, match=r"ContactAllocation\.smoothing_samples"):
        al.ContactAllocation(smoothing_samples=-1)
    with pytest.raises(ParameterError, match=r"ContactAllocation\.unload_samples"):
        al.ContactAllocation(unload_samples=0)


class _Wearer:
    def __init__(self):
        self.switches = (True, True, True, True)

    def foot_switches(self, t):
        return self.switches


def test_supervisor_unloads_what_the_wearer_lifts_and_moves_on_when_the_plant_lifts_it():
    """In DSP, the wearer's left heel rising selects DSP_LEFT_HEEL_OFF while the exoskeleton's
    heel is still down (it is not released: the controller unloads it); the plant lifting it
    gives LTO; the wearer's toe rising gives LEFT_TOE_OFF, the plant lifting it RSP."""
    wearer = _Wearer()
    plant = SimpleNamespace(phase=phases.DSP, switches=(True, True, True, True))
    plant.foot_switches = lambda: plant.switches
    sup = ContactSwitchSupervisor(sequence=phases.UNILATERAL_WALKING_SEQUENCE, max_skip=1, wearer=wearer)
    script = [
        ((True, True, True, True), (True, True, True, True), phases.DSP),
        ((False, True, True, True), (True, True, True, True), phases.DSP_LEFT_HEEL_OFF),
        ((False, True, True, True), (True, True, True, True), phases.DSP_LEFT_HEEL_OFF),
        ((False, True, True, True), (False, True, True, True), phases.LTO),
        ((False, True, True, True), (False, True, True, True), phases.LTO),
        ((False, False, True, True), (False, True, True, True), phases.LEFT_TOE_OFF),
        ((False, False, True, True), (False, False, True, True), phases.RSP),
    ]
    for k, (w, exo_switches, expected) in enumerate(script):
        wearer.switches, plant.switches = w, exo_switches
        got = sup.phase(1e-4 * k, plant, None)
        assert got is expected, (k, got.description, expected.description)
    assert [name for _, name in sup.transitions] == ["DSP", "LTO", "LTO", "RSP"]


def test_entry_blend_hands_a_new_component_its_force_smoothly(exo):
    """A component that becomes controlled (the left cuff's angle, DSP -> LTO) gets the reference
    (1 - s(tau / entry_blend)) F_hm: all its force at the switch, half at mid-blend, none after."""
    q, _v, _ = consistent_state(exo, phases.DSP, np.random.default_rng(0))
    dt, blend = 1e-3, 0.02
    ref = BalancingForceReference(BalanceReference(entry_blend=blend))
    ref.reset(exo, dt)
    F = np.zeros(9)
    F[5] = -7.7
    ref.update(q, F, phases.DSP, np.zeros(9), np.zeros(9))
    assert ref.value[5] == 0.0
    values = [ref.update(q, F, phases.LTO, np.zeros(9), np.zeros(9))[5] for _ in range(25)]
    assert values[0] == pytest.approx(F[5], rel=1e-12)
    assert values[10] == pytest.approx(0.5 * F[5], rel=1e-9)  # s(1/2) = 1/2
    assert values[20] == 0.0 and values[-1] == 0.0
    assert all(abs(a) >= abs(b) for a, b in itertools.pairwise(values))
