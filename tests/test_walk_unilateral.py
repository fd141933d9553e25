"""The unilateral walk (issue 14's acceptance): 4 steps on feet that can lift, tip and slide
complete, and from the log, in every loaded sample, the ground never pulls, friction stays in
the cone and the centre of pressure lies between the foot's touching points.

The conditions are recomputed here from the logged ground wrenches (``F_L``, ``F_R``: world-
aligned, moment about each sole frame), the logged contact states and the heel, toe and sole
positions by Pinocchio's forward kinematics of the logged q.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from exo_pin.walk import WalkParameters, run_walk

OPEN = 0


@pytest.fixture(scope="module")
def walk4(tmp_path_factory):
    out = tmp_path_factory.mktemp("uni4")
    params = WalkParameters(contact="unilateral", log_rate=1e4).with_steps(4)  # every control sample
    return run_walk(params, out_dir=out, progress=False)


@pytest.mark.slow
def test_four_step_unilateral_walk_completes(walk4):
    m = walk4.metrics
    assert walk4.error is None, walk4.error
    assert walk4.completed and m["steps_completed"] == 4 and m["status"] == "complete"
    assert m["contact_model"] == "unilateral"
    seq = m["phase_sequence"]
    # heel offs and toe offs by unloading: DSP followed by DSP, LTO by LTO (RTO by RTO)
    assert any(a == b == "DSP" for a, b in itertools.pairwise(seq)), seq
    assert any(a == b == "LTO" for a, b in itertools.pairwise(seq)), seq
    # the standing start stands flat: no contact event before the wearer's first heel rises
    assert seq[0] == "DSP" and m["wearer_mass_kg"] == 75.0
    first_heel_off = next(t for t, name in walk4.human.schedule() if name == "LTO")
    assert not [e for e in m["contact_events"] if e[0] < first_heel_off - 1e-9], m["contact_events"][:3]
    # the ground carries exoskeleton + wearer
    assert abs(m["ground_weight_share"] - 1.0) < 0.02, m["ground_weight_share"]


@pytest.mark.slow
def test_four_step_unilateral_walk_keeps_the_contact_conditions_in_every_loaded_sample(walk4, exo):
    log, mu = walk4.log, walk4.parameters.mu
    modes = log["contact_state"]
    model, data = exo.model, exo.data
    ids = {n: exo.frame_id(n) for n in ("l_sole", "l_heel", "l_toe", "r_sole", "r_heel", "r_toe")}
    loaded = 0
    for k in range(log.n):
        pin.framesForwardKinematics(model, data, log["q"][k])
        for side, F in (("l", log["F_L"][k]), ("r", log["F_R"][k])):
            j = 0 if side == "l" else 2
            touching = [
                p for p, on in (("heel", modes[k, j] != OPEN), ("toe", modes[k, j + 1] != OPEN)) if on
            ]
            if not touching:
                assert np.abs(F).max() == 0.0, (k, side, F)
                continue
            loaded += 1
            Fx, Fn, Tz = F
            assert Fn >= -1e-9, (k, side, F)  # the ground never pulls
            assert abs(Fx) <= mu * Fn + 1e-9, (k, side, F)  # in the friction cone
            s = data.oMf[ids[f"{side}_sole"]].translation
            xs = [data.oMf[ids[f"{side}_{p}"]].translation[0] for p in touching]
            if Fn > 1e-6:
                cop = s[0] + (Tz - s[1] * Fx) / Fn  # where the resultant crosses the ground (y = 0)
                assert min(xs) - 1e-9 <= cop <= max(xs) + 1e-9, (k, side, cop, xs)
    assert loaded > 0.9 * log.n


class _Log(SimpleNamespace):
    """The slice of a SimulationLog contact_metrics reads: n and signals by name."""

    def __getitem__(self, key):
        return self.signals[key]


def test_slip_counts_only_the_sliding_points_displacement():
    """A left foot pivoting on its sliding toe: the toe slides 1 mm while the heel, in the air,
    swings 5 mm forward: the stance's slip is 1 mm (the heel's motion is not slip)."""
    from exo_pin.walk.metrics import contact_metrics

    n = 11
    states = np.zeros((n, 4))
    states[:, 1] = 2.0  # left toe sliding, the rest open
    geometry = np.zeros((n, 6, 2))
    geometry[:, 2, 0] = np.linspace(0.0, 1e-3, n)  # toe x
    geometry[:, 1, 0] = np.linspace(-0.27, -0.265, n)  # heel x

    log = _Log(n=n, signals={"contact_state": states, "t": np.arange(n) * 1e-4})

    class _Wearer:
        def foot_switches(self, t):
            return (False, True, False, False)

    m = contact_metrics(geometry, log, _Wearer())
    assert m["slip_per_stance_m"]["left"] == [pytest.approx(1e-3, rel=1e-12)]
    assert m["slip_per_stance_m"]["right"] == [] and m["slip_max_m"] == pytest.approx(1e-3, rel=1e-12)


@pytest.mark.slow
def test_four_step_walk_reports_its_sizing_metrics_consistently_with_its_log(walk4):
    """The pump's power in metrics.json and the log agree, and over the walk the supply gives
    the chambers at least what they receive (the valves' energy balance, integrated)."""
    from exo_pin.hydraulics import HydraulicParameters, supply_flow, valve_flows

    hyd = HydraulicParameters.from_toml()
    log, m = walk4.log, walk4.metrics
    u, P1, P2 = log["u"], log["P1"], log["P2"]
    Qs = supply_flow(hyd, u, P1, P2)
    Q1, Q2 = valve_flows(hyd, u, P1, P2)
    Qr = Qs - (Q1 - Q2)  # mass balance: what the chambers do not take goes to return
    dt = float(log["t"][1] - log["t"][0])
    supply = hyd.supply_pressure * Qs.sum(axis=1)
    assert m["hydraulic_power_mean_W"] == pytest.approx(supply.mean(), rel=1e-12)
    assert m["hydraulic_power_peak_W"] == pytest.approx(supply.max(), rel=1e-12)
    np.testing.assert_allclose(log["hydraulic_power"], supply, rtol=1e-12)
    net = ((hyd.supply_pressure * Qs - hyd.return_pressure * Qr).sum(axis=1)).sum() * dt
    chambers = ((P1 * Q1 - P2 * Q2).sum(axis=1)).sum() * dt
    assert net >= chambers > 0.0, f"supply - return {net:.1f} J, into the chambers {chambers:.1f} J"
    assert m["payload_kg"] == 0.0 and m["payload_back_share"] == 0.0
    assert 0.25 < m["mean_speed_m_per_s"] < 0.4, "the wearer walks at 0.32 m/s"
    assert set(m["joint_power"]) == {"l_ankle", "l_knee", "l_hip", "r_hip", "r_knee", "r_ankle"}
