"""The walk's sizing metrics (issue 15, item 5): the pump's supply flow and power, joint power,
speed and the pack's share on the back, against independent computations.

The supply flow is checked by the valve's mass and energy balance with the plant's own valve
law (:func:`exo_pin.hydraulics.valve_flows`): what the supply gives minus what the return
takes is what enters the chambers, and the supply's power minus the return's is the chambers'
``P1 Q1 - P2 Q2`` plus the orifices' throttling losses ``sum dP Q`` -- never less.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from exo_pin.hydraulics import HydraulicParameters, supply_flow, valve_flows
from exo_pin.model import ExoModel
from exo_pin.results import SimulationLog
from exo_pin.walk import WalkParameters
from exo_pin.walk.sizing import GRAVITY, hydraulic_power, sizing_metrics


@pytest.fixture(scope="module")
def hyd():
    return HydraulicParameters.from_toml()


@pytest.fixture(scope="module")
def exo():
    return ExoModel.from_urdf()


def _return_flow_by_hand(p, x_v, P1, P2):
    """The flow into the return line, orifice by orifice (Eq. 27 and the null leakage)."""
    Pr, K_c = p.return_pressure, np.broadcast_to(p.null_flow_pressure_coefficient, 6)
    x_v = np.clip(x_v, -p.voltage_limit, p.voltage_limit)
    out = np.empty(6)
    for j in range(6):
        kx = abs(p.flow_gain[j] * x_v[j])
        dP = P2[j] - Pr if x_v[j] >= 0 else P1[j] - Pr  # the chamber connected to return
        out[j] = kx * math.copysign(math.sqrt(abs(dP)), dP) + K_c[j] * ((P1[j] - Pr) + (P2[j] - Pr))
    return out


def _losses_by_hand(p, x_v, P1, P2):
    """Throttling loss [W] of every orifice: the pressure drop times the flow through it."""
    Ps, Pr = p.supply_pressure, p.return_pressure
    K_c = np.broadcast_to(p.null_flow_pressure_coefficient, 6)
    x_v = np.clip(x_v, -p.voltage_limit, p.voltage_limit)
    loss = np.zeros(6)
    for j in range(6):
        kx = abs(p.flow_gain[j] * x_v[j])
        if x_v[j] >= 0:
            pairs = [(Ps - P1[j]), (P2[j] - Pr)]
        else:
            pairs = [(Ps - P2[j]), (P1[j] - Pr)]
        for dP in pairs:  # the open metering edges
            loss[j] += dP * kx * math.copysign(math.sqrt(abs(dP)), dP)
        for dP in (Ps - P1[j], Ps - P2[j], P1[j] - Pr, P2[j] - Pr):  # the four null-leakage lands
            loss[j] += K_c[j] * dP * dP
    return loss


def test_supply_flow_keeps_the_valves_mass_and_energy_balance(hyd):
    rng = np.random.default_rng(15)
    Ps, Pr = hyd.supply_pressure, hyd.return_pressure
    for _ in range(200):
        x_v = rng.uniform(-1.3, 1.3, 6) * hyd.voltage_limit  # beyond the saturation too
        P1 = rng.uniform(0.5 * Pr, 1.1 * Ps, 6)  # also above P_s: the flow reverses
        P2 = rng.uniform(0.5 * Pr, 1.1 * Ps, 6)
        Qs = supply_flow(hyd, x_v, P1, P2)
        Q1, Q2 = valve_flows(hyd, x_v, P1, P2)
        Qr = _return_flow_by_hand(hyd, x_v, P1, P2)
        # mass: supply in, return out = into the cap chamber + into the rod chamber (-Q2)
        np.testing.assert_allclose(Qs - Qr, Q1 - Q2, rtol=1e-12, atol=1e-15, err_msg="mass balance")
        # energy: supply power - return power = chamber power + the orifices' losses (>= 0)
        balance = Ps * Qs - Pr * Qr - (P1 * Q1 - P2 * Q2)
        loss = _losses_by_hand(hyd, x_v, P1, P2)
        np.testing.assert_allclose(balance, loss, rtol=1e-9, atol=1e-9, err_msg="energy balance")
        assert (loss >= 0).all()


def test_supply_flow_by_hand_at_one_state(hyd):
    """Valve 0 opens to the cap chamber, valve 1 to the rod chamber, valve 2 is shut."""
    Ps, K_c = hyd.supply_pressure, hyd.null_flow_pressure_coefficient
    x_v = np.array([0.5, -0.25, 0.0, 0.0, 0.0, 0.0]) * hyd.voltage_limit
    P1 = np.full(6, 3.0e6)
    P2 = np.full(6, 2.0e6)
    kq = hyd.flow_gain
    leak = K_c * ((Ps - 3.0e6) + (Ps - 2.0e6))
    expected = np.full(6, leak)
    expected[0] += kq[0] * 0.5 * hyd.voltage_limit * math.sqrt(Ps - 3.0e6)
    expected[1] += kq[1] * 0.25 * hyd.voltage_limit * math.sqrt(Ps - 2.0e6)
    np.testing.assert_allclose(supply_flow(hyd, x_v, P1, P2), expected, rtol=1e-14)
    power = hydraulic_power(hyd, np.tile(x_v, (3, 1)), np.tile(P1, (3, 1)), np.tile(P2, (3, 1)))
    np.testing.assert_allclose(power, Ps * expected.sum(), rtol=1e-14)


def _synthetic_log(exo, hyd, n=400, dt=0.01):
    t = np.arange(n) * dt
    q = np.zeros((n, 9))
    q[:, 0] += 0.7 * t  # the floating base (and so the pelvis) moves forward at 0.7 m/s
    v = np.zeros((n, 9))
    v[:, 3] = np.sin(2 * np.pi * t)  # joint 1 swings at 1 Hz
    tau = np.zeros((n, 6))
    tau[:, 0] = 10.0
    F = np.zeros((n, 9))
    F[:, 0], F[:, 1] = 3.0, 4.0  # |F_back| = 5 N
    F[:, 3] = np.where(np.arange(n) % 2 == 0, 6.0, 0.0)  # left cuff: RMS 6/sqrt(2)
    u = np.zeros((n, 6))
    u[:, 0] = 0.5 * hyd.voltage_limit
    P1 = np.full((n, 6), 3.0e6)
    P2 = np.full((n, 6), 2.0e6)
    F_L, F_R = np.zeros((n, 3)), np.zeros((n, 3))
    F_L[:, 1] = np.where(np.arange(n) % 2 == 0, 1200.0, 400.0)  # ground: mean 800 N + 300 N
    F_R[:, 1] = 300.0
    signals = {
        "t": t,
        "q": q,
        "v": v,
        "tau": tau,
        "F_hm": F,
        "u": u,
        "P1": P1,
        "P2": P2,
        "F_L": F_L,
        "F_R": F_R,
    }
    return SimulationLog(signals, ("LSP",), n, {})


def test_sizing_metrics_on_a_synthetic_log(exo, hyd):
    log = _synthetic_log(exo, hyd)
    walk = WalkParameters(payload_mass=10.0, wearer_mass=75.0, start_ramp=1.0)
    m = sizing_metrics(exo, hyd, log, walk)
    assert m["payload_kg"] == 10.0 and m["wearer_mass_kg"] == 75.0
    assert m["mean_speed_window_s"] == pytest.approx([1.0, 3.99], abs=1e-12)
    assert m["mean_speed_m_per_s"] == pytest.approx(0.7, rel=1e-12)
    assert m["back_force_rms_N"] == pytest.approx(5.0, rel=1e-12)
    assert m["back_force_max_N"] == pytest.approx(5.0, rel=1e-12)
    assert m["cuff_force_max_N"]["l_cuff"] == pytest.approx(6.0)
    assert m["cuff_force_rms_N"]["l_cuff"] == pytest.approx(6.0 * math.sqrt(0.5), rel=1e-12)
    assert m["cuff_force_rms_N"]["r_cuff"] == 0.0
    Ps, K_c = hyd.supply_pressure, hyd.null_flow_pressure_coefficient
    q_supply = (
        hyd.flow_gain[0] * 0.5 * hyd.voltage_limit * math.sqrt(Ps - 3.0e6)
        + np.broadcast_to(K_c, 6).sum() * 9.0e6
    )
    assert m["hydraulic_power_mean_W"] == pytest.approx(Ps * q_supply, rel=1e-12)
    assert m["hydraulic_power_peak_W"] == pytest.approx(Ps * q_supply, rel=1e-12)
    assert m["hydraulic_energy_J"] == pytest.approx(Ps * q_supply * 400 * 0.01, rel=1e-12)
    # tau q' = 10 sin(2 pi t): |.| averages 20/pi, each half wave's work is 10/pi (4 s: 4 of each)
    jp = m["joint_power"]["l_ankle"]
    assert jp["mean_abs_W"] == pytest.approx(20 / math.pi, rel=1e-3)
    assert jp["peak_W"] == pytest.approx(10.0, rel=1e-3)
    assert jp["positive_work_J"] == pytest.approx(4 * 10 / math.pi, rel=1e-3)
    assert jp["negative_work_J"] == pytest.approx(-4 * 10 / math.pi, rel=1e-3)
    assert m["joint_power"]["r_ankle"]["peak_W"] == 0.0
    assert m["back_vertical_force_mean_N"] == pytest.approx(4.0)
    assert m["payload_back_share"] == pytest.approx(4.0 / (10.0 * GRAVITY), rel=1e-12)
    assert sizing_metrics(exo, hyd, log)["payload_back_share"] == 0.0
    assert m["ground_vertical_force_mean_N"] == pytest.approx(1100.0, rel=1e-12)
    carried = (pin.computeTotalMass(exo.model) + 10.0 + 75.0) * GRAVITY
    assert m["ground_weight_share"] == pytest.approx(1100.0 / carried, rel=1e-12)


def test_drift_metrics_see_a_state_that_grows_with_the_walk():
    from exo_pin.walk.metrics import drift_metrics

    n = 400
    t = np.arange(n) * 0.01
    grow = np.zeros((n, 9))
    grow[:, 0] = 2.0 * t  # a force integral growing linearly: 0..2 s, then 6..8 s
    x_h = np.zeros((n, 9))
    x_h[:, 3] = 5.0 + t  # the wearer walks away; the adapted pose follows 0.01 m behind
    x_m = x_h.copy()
    x_m[:, 3] -= 0.01
    log = SimulationLog({"t": t, "force_integral": grow, "x_m": x_m, "x_h": x_h}, ("LSP",), n, {})
    m = drift_metrics(log)
    assert m["force_integral"] == pytest.approx([2.0 * t[99], 2.0 * t[-1]], rel=1e-12)
    assert m["adapted_pose_gap"] == pytest.approx([0.01, 0.01], rel=1e-9)
    assert drift_metrics(SimulationLog({"t": t[:5]}, ("LSP",), 5, {})) == {}
    assert drift_metrics(SimulationLog({"t": t}, ("LSP",), n, {})) == {}  # no FARC signals
