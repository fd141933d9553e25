"""What a motion asks of the cylinders and valves (``exo_pin.hydraulics.capacity``) and the
ideal walk's joint torques (``scripts/walk_balance_need.py --actuators``), against independent
computations: the plant's own valve law, torque law and fault bounds, and Pinocchio's ``crba``
and ``nonLinearEffects`` instead of the ``rnea`` the script uses."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from exo_pin import hydraulics as hy
from exo_pin.hydraulics.capacity import cylinder_need, stall_forces

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = str(ROOT / "scripts" / "walk_balance_need.py")


@pytest.fixture(scope="module")
def ideal() -> hy.HydraulicParameters:
    """The packaged cylinders with the paper's ideal valve (no null leakage), as the need assumes."""
    return hy.HydraulicParameters.from_toml().with_changes(null_flow_pressure_coefficient=0.0)


def _sample(params, rng, share):
    """Joint angles, speeds and the torques whose piston forces are ``share`` of the stall force."""
    q = rng.uniform(params.lower_limits + 0.05, params.upper_limits - 0.05)
    qdot = rng.uniform(-4.0, 4.0, 6)
    push, pull = stall_forces(params)
    h = hy.moment_arm(params, q)
    sign = rng.choice([-1.0, 1.0], 6)
    force = np.where(sign > 0, share * push, -share * pull)
    tau = h * (force - params.viscous_friction * h * qdot)  # Eq. 30 with the seal friction
    return q, qdot, tau, force


def test_the_opening_makes_the_force_at_the_speed_by_the_plants_valve_law(ideal):
    rng = np.random.default_rng(7)
    checked = cavitating = 0
    for _ in range(200):
        q, qdot, tau, force = _sample(ideal, rng, rng.uniform(0.0, 0.95))
        need = cylinder_need(ideal, q, qdot, tau)
        np.testing.assert_allclose(need.piston_force, force, rtol=1e-12, atol=1e-9)
        P1, P2 = need.cap_pressure, need.rod_pressure
        # the plant's torque law (Eq. 30) with these pressures and the seal friction gives tau
        np.testing.assert_allclose(
            hy.joint_torques(ideal, q, P1, P2) + hy.friction_torques(ideal, q, qdot),
            tau,
            rtol=1e-9,
            atol=1e-6,
        )
        u = np.sign(need.piston_speed) * need.valve_opening * ideal.voltage_limit
        ok = np.abs(u) <= ideal.voltage_limit  # valve_flows clips the opening at the limit
        flows = hy.valve_flows(ideal, u, P1, P2)  # the plant's Eq. 27, signed square roots
        x_dot = need.piston_speed
        cav = need.cavitates
        # the return land passes the piston's outflow; the supply land its inflow unless cavitating
        out = np.where(
            x_dot >= 0.0, flows.Q2 - ideal.rod_side_area * x_dot, flows.Q1 - ideal.cap_area * x_dot
        )
        into = np.where(
            x_dot >= 0.0, flows.Q1 - ideal.cap_area * x_dot, flows.Q2 - ideal.rod_side_area * x_dot
        )
        np.testing.assert_allclose(out[ok], 0.0, atol=1e-12, err_msg="return land's flow")
        np.testing.assert_allclose(into[ok & ~cav], 0.0, atol=1e-12, err_msg="supply land's flow")
        # a cavitating chamber holds at the vapour pressure and its land passes less than it grows
        held = np.where(x_dot >= 0.0, P1, P2)[cav]
        np.testing.assert_allclose(held, ideal.vapour_pressure, rtol=0, atol=1e-6)
        assert (
            np.abs(np.where(x_dot >= 0.0, flows.Q1, flows.Q2))[ok & cav]
            < np.abs(np.where(x_dot >= 0.0, ideal.cap_area, ideal.rod_side_area) * x_dot)[ok & cav] + 1e-15
        ).all()
        checked += int(ok.sum())
        cavitating += int((ok & cav).sum())
    assert checked > 300 and cavitating > 10, (checked, cavitating)


def test_beyond_the_stall_force_no_opening_makes_it(ideal):
    q = 0.5 * (ideal.lower_limits + ideal.upper_limits)
    h = hy.moment_arm(ideal, q)
    qdot = np.sign(h) * 0.5  # every piston extends at 0.5 h m/s
    push, _ = stall_forces(ideal)
    for share, finite in ((0.99, True), (1.01, False)):
        tau = h * (share * push - ideal.viscous_friction * h * qdot)
        need = cylinder_need(ideal, q, qdot, tau)
        assert np.isfinite(need.valve_opening).all() == finite, (share, need.valve_opening)
        assert not need.within.any() if not finite else need.stall_share.max() < 1.0
    # a piston at rest needs no opening, whatever force within the stall force
    need = cylinder_need(ideal, q, np.zeros(6), h * 0.9 * push)
    assert (need.valve_opening == 0.0).all() and need.within.all()


def test_a_braking_cylinder_raises_its_cap_pressure_past_the_plants_fault_bound(ideal):
    """Retracting while pushing out (a braking load), the cap chamber's steady pressure is
    ``P_r + A1^2 (P_L + A2 P_s - A1 P_r) / (A1^3 + A2^3)`` at any speed: past a force share the
    plant faults on it, however far the valve opens."""
    q = 0.5 * (ideal.lower_limits + ideal.upper_limits)
    h = hy.moment_arm(ideal, q)
    push, pull = stall_forces(ideal)
    A1, A2 = ideal.cap_area, ideal.rod_side_area
    limit = ideal.supply_pressure + ideal.pressure_margin - ideal.return_pressure
    threshold = (limit * (A1**3 + A2**3) / A1**2 - pull) / push  # the share where P1 reaches it
    assert 0.5 < threshold.min() and threshold.max() < 0.95, threshold
    for speed in (-0.02, -0.3):
        qdot = speed / h
        for share, faults in ((threshold - 0.01, False), (threshold + 0.01, True)):
            tau = h * (share * push - ideal.viscous_friction * h * qdot)
            need = cylinder_need(ideal, q, qdot, tau)
            in_range = hy.pressures_in_range(ideal, need.cap_pressure, need.rod_pressure)
            assert (in_range == (not faults)).all(), (speed, share, need.cap_pressure)
            assert (need.within == (in_range & (need.valve_opening <= 1.0))).all()
            assert (need.cap_pressure > ideal.supply_pressure).all(), "braking: the cap chamber above supply"


def test_the_ideal_walks_torques_satisfy_the_dynamics_by_crba(capsys):
    ns = runpy.run_path(SCRIPT, run_name="not_main")
    from dataclasses import replace

    from exo_pin.control.balance import BalancingForceReference
    from exo_pin.human import WalkingMotion
    from exo_pin.human.wearer import PlateWrench, WearerLoad
    from exo_pin.model import ExoModel
    from exo_pin.phases import phase_by_name
    from exo_pin.walk import WalkParameters, payload_models

    p = WalkParameters(payload_mass=20.0)
    model = payload_models(p, ExoModel.from_urdf()).plant
    human = WalkingMotion.build(model, p.pattern, dt=p.dt)
    loads, plate = WearerLoad(human, p.wearer_mass, model), PlateWrench(model)
    ref = BalancingForceReference(replace(p.balance, max_force=1e6))
    ref.reset(model, p.dt)
    data, check = model.model.createData(), model.model.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    seen = set()
    for t in np.arange(0.05, human.t_end - 0.01, 0.037):
        h0, hp, hm = human.at(t), human.at(t + p.dt), human.at(t - p.dt)
        q, v = np.array(h0.q), np.array(h0.v)
        a = (np.array(hp.v) - np.array(hm.v)) / (2.0 * p.dt)
        phase = phase_by_name(human.phase_name_at(t))
        wrench = plate(q, loads.at(t), phase)
        ref.update(q, np.zeros(9), phase, v, a, wrench)
        tau, residual = ns["needed_torques"](model, data, q, v, a, ref, wrench)
        # independently: M a + nle = B tau + J_hm^T F + sum J_p^T f_p, all nine rows
        M = pin.crba(model.model, check, q)
        M = np.triu(M) + np.triu(M, 1).T
        lhs = M @ a + pin.nonLinearEffects(model.model, check, q, v)
        pin.computeJointJacobians(model.model, check, q)
        pin.updateFramePlacements(model.model, check)
        F = wrench.copy()
        F[ref.settings.component] += ref.target
        rhs = np.concatenate([np.zeros(3), tau])
        for k, name in enumerate(("back", "l_cuff", "r_cuff")):
            J = pin.getFrameJacobian(model.model, check, model.frame_id(name), lwa)[[0, 1, 5], :]
            rhs += J.T @ F[3 * k : 3 * k + 3]
        for fid, f in zip(ref.point_frames, ref.point_forces, strict=True):
            rhs += pin.getFrameJacobian(model.model, check, fid, lwa)[:2, :].T @ f
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-8, err_msg=f"t = {t:.3f} s ({phase.name})")
        assert residual < 1e-6, (t, residual)
        seen.add(phase.name)
    assert {"DSP", "LSP", "RSP", "LTO"} <= seen, seen
    # the script prints one line per joint with the stall share and the valve opening
    assert ns["main"](["--steps", "1", "--every", "400", "--actuators"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "valve opening max" in ln]
    assert len(lines) == 6 and all("stall" in ln for ln in lines), lines


def _report(capsys, ns, argv):
    """{joint: (stall share max %, valve opening max %, beyond %)} printed by the script."""
    import re

    assert ns["main"](argv) == 0
    rows = {}
    for line in capsys.readouterr().out.splitlines():
        m = re.match(
            r"\s+(\w+): .*max\s+([\d.]+) %\), valve opening max\s+([\d.]+) %.*beyond the actuator in ([\d.]+) %",
            line,
        )
        if m:
            rows[m[1]] = tuple(float(x) for x in m.groups()[1:])
    assert len(rows) == 6, rows
    return rows


@pytest.mark.slow
def test_the_sized_set_makes_the_target_walk_that_the_packaged_one_cannot(capsys):
    """models/hydraulics_sized.toml is what its header says: the Moog G772's 19 L/min at 35 bar
    per land and 10 V, 32/16 mm cylinders; on the wearer's motion of the issue's target (with
    gait initiation) the packaged set needs more than the full valve opening and more than
    its stall force, the sized one keeps Moog's 30 % stall-force margin and opens at most 95 %."""
    sized = hy.HydraulicParameters.from_toml(ROOT / "models" / "hydraulics_sized.toml")
    assert sized.flow_gain[0] == pytest.approx(19.0 / 60000.0 / (10.0 * np.sqrt(35e5)), rel=0.01)
    assert sized.cap_area[0] == pytest.approx(np.pi / 4 * 0.032**2, rel=1e-12)
    assert sized.rod_side_area[0] == pytest.approx(np.pi / 4 * (0.032**2 - 0.016**2), rel=1e-12)
    ns = runpy.run_path(SCRIPT, run_name="not_main")
    target = ["--walk-speed", "1.0", "--steps", "20", "--payload", "20", "--initiation-steps", "2"]
    target += ["--first-step-fraction", "0.5", "--initiation-shift", "0.15", "--actuators", "--every", "10"]
    packaged = _report(capsys, ns, target)
    assert max(r[1] for r in packaged.values()) > 105.0, packaged  # the valves cannot
    assert max(r[0] for r in packaged.values()) > 100.0, packaged  # nor a stall force (an ankle)
    resized = _report(capsys, ns, [*target, "--hydraulics", str(ROOT / "models" / "hydraulics_sized.toml")])
    assert max(r[0] for r in resized.values()) < 100.0 / 1.3, resized
    assert max(r[1] for r in resized.values()) < 95.0 and max(r[2] for r in resized.values()) == 0.0, resized
