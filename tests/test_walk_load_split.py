"""Double support's load split with the balancing reference's margins
(``ContactAllocation.double_support_margin``, ``WalkParameters.double_support_margin``), and the
walk's plant substeps (``WalkParameters.plant_substeps``, the noise floor's measure).

The shares are checked on the KKT forward dynamics of the phase (an independent path from the
allocation's ``contact_force_map``)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from phase_states import consistent_state

from exo_pin import constrained, phases
from exo_pin import hydraulics as hy
from exo_pin.control import allocation as al
from exo_pin.exceptions import ParameterError
from exo_pin.walk import WalkParameters


@pytest.fixture(scope="module")
def params() -> hy.HydraulicParameters:
    return hy.HydraulicParameters.from_toml()


def _shares(exo, params, phase, q, v, h, P, F):
    """{"l_heel": N, "l_toe": N, ...}: each flat sole's heel and toe shares of its normal force
    from the forward dynamics' centre of pressure and Pinocchio's heel and toe frames."""
    tau = h * P + hy.friction_torques(params, q[3:], v[3:])
    fd = constrained.forward_dynamics(exo, phase, q, v, tau, F)
    data = exo.model.createData()
    pin.framesForwardKinematics(exo.model, data, q)
    out = {}
    for c in constrained.contact_feasibility(exo, phase, q, fd).contacts:
        if not c.frame.endswith("_sole"):
            continue
        side = c.frame[0]
        S = data.oMf[exo.frame_id(c.frame)]
        x_h = S.actInv(data.oMf[exo.frame_id(f"{side}_heel")]).translation[0]
        x_t = S.actInv(data.oMf[exo.frame_id(f"{side}_toe")]).translation[0]
        heel = c.normal_force * (x_t - c.cop) / (x_t - x_h)
        out[f"{side}_heel"], out[f"{side}_toe"] = heel, c.normal_force - heel
    return out


def _state(exo, params, phase, seed):
    q, v, _ = consistent_state(exo, phase, np.random.default_rng(seed))
    v = 0.2 * v
    red = constrained.reduced_model(exo, phase, q, v)
    h = hy.moment_arm(params, q[3:])
    F = np.array([8.0, -5.0, 0.3, 0.0, 0.0, 0.0, 2.0, 1.0, 0.1])
    return q, v, red, h, F, red.G + 0.5


def test_double_support_keeps_every_share_above_its_own_margin(exo, params):
    """On states where the allocation at 5 N (point_margin) leaves a share below 25 N, with
    double_support_margin = 40 every share of both soles is >= 40 N by the forward dynamics
    (the exoskeleton's own 315 N spread over four points: 40 N each is within reach), and
    B_r h P = tau_d still holds exactly. A phase with one flat sole (LTO) keeps 5 N."""
    margin = 40.0
    plain = al.ContactAllocation(normal_margin=5.0, point_margin=5.0)
    split = al.ContactAllocation(normal_margin=5.0, point_margin=5.0, double_support_margin=margin)
    checked = 0
    for seed in range(2, 60):
        q, v, red, h, F, tau_d = _state(exo, params, phases.DSP, seed)
        P5 = al.ContactAwareAllocator(exo, phases.DSP, params, plain)(red, h, tau_d, q, v=v, F_hm=F)
        low = _shares(exo, params, phases.DSP, q, v, h, P5, F)
        alloc = al.ContactAwareAllocator(exo, phases.DSP, params, split)
        P = alloc(red, h, tau_d, q, v=v, F_hm=F)
        if min(low.values()) >= margin - 15.0 or alloc.fallbacks or alloc.relaxed:
            continue  # a state the 5 N split already leaves centred, or 40 N out of reach
        shares = _shares(exo, params, phases.DSP, q, v, h, P, F)
        assert min(shares.values()) >= margin - 1e-6, (seed, shares, low)
        assert np.abs((red.B * h) @ P - tau_d).max() < 1e-8 * np.abs(tau_d).max()
        checked += 1
    assert checked >= 3, f"test data: only {checked} states where 40 N moves the split"
    shares = _shares(exo, params, phases.DSP, q, v, h, P, F)
    assert min(shares.values()) >= margin - 1e-6, (shares, low)
    assert np.abs((red.B * h) @ P - tau_d).max() < 1e-8 * np.abs(tau_d).max()
    single = al.ContactAwareAllocator(exo, phases.LTO, params, split)
    margins = {
        round(m, 9) for _, _, _, m in single.contact_rows(h, *_state(exo, params, phases.LTO, 3)[:2])[0]
    }
    assert 80.0 not in margins and 5.0 in margins, margins


def test_walk_parameters_take_the_balancing_references_margin():
    assert WalkParameters().double_support_margin == WalkParameters().balance.normal_margin == 80.0
    assert WalkParameters(wearer_mass=0.0).double_support_margin == 40.0  # the reference's own default
    assert WalkParameters(contact="phase").double_support_margin is None  # no share rows at all
    assert WalkParameters(double_support_margin=5.0).double_support_margin == 5.0
    for bad in (-1.0, float("nan"), "80"):
        with pytest.raises(ParameterError, match=r"WalkParameters\.double_support_margin"):
            WalkParameters(double_support_margin=bad)


def test_plant_substeps_change_the_integration_step_only(monkeypatch):
    """The simulator gets dt / n and the controller's period dt; the log keeps the control grid."""
    import exo_pin.sim as sim
    from exo_pin.walk import run_walk

    seen = {}

    class Stop(Exception):
        pass

    def capture(plant, controller, x0, options, **kw):
        seen["options"] = options
        raise Stop

    monkeypatch.setattr(sim, "simulate", capture)
    for n in (1, 3):
        with pytest.raises(Stop):
            run_walk(WalkParameters(plant_substeps=n).with_steps(1), progress=False)
        o = seen["options"]
        assert o.dt == pytest.approx(1e-4 / n, rel=1e-12) and o.steps_per_control == n, (n, o)
        assert o.log_every == 10  # 1 kHz of the 10 kHz control samples, whatever n
    with pytest.raises(ParameterError, match="plant_substeps"):
        WalkParameters(plant_substeps=0)
