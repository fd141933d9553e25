"""FARC's invkine (Eq. 37) at the edge of a leg's reach: the damped step of
exo_pin._kernels.intent.invkine and its numpy reference (ForceIntentInference._invkine)."""

from __future__ import annotations

import numpy as np
import pytest

from exo_pin import sim
from exo_pin._kernels import intent as _ki
from exo_pin.control.presets import build_controller
from exo_pin.human import HumanMotion
from exo_pin.hydraulics import HydraulicParameters

R_KNEE = 7  # q: root_x, root_y, root_rz, l_ankle, l_knee, l_hip, r_hip, r_knee, r_ankle
R_CUFF_X = 6  # the stacked interaction components: back, l_cuff, r_cuff x (x, y, theta)


@pytest.fixture(scope="module")
def hyd():
    return HydraulicParameters.from_toml()


@pytest.fixture(scope="module")
def human(exo):
    return HumanMotion.from_paper(exo, "LSP", duration=0.05)


def _farc_in_left_support(exo, hyd, human, backend):
    """FARC after 1 ms of FARC+C2 in LSP (the right leg swings; its cuff's pose is controlled)."""
    h0 = human.at(0.0)
    plant = sim.Plant(exo, hyd, human.phase, human=human, backend=backend)
    x0 = sim.static_initial_state(plant, np.array(h0.q), np.array(h0.v))
    ctrl = build_controller("FARC+C2", backend=backend)
    sim.simulate(plant, ctrl, x0, sim.SimulationOptions(duration=0.001, progress=False))
    return ctrl.high


def _compiled_invkine(farc, x_m_c):
    tree, cfr, crow, ctg, hm_ids, _, rows = farc._spec
    q = farc.q_m.copy()
    status = _ki.invkine(
        tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, q, x_m_c, rows, hm_ids, cfr, crow, ctg, 8, 1e-10
    )
    assert status == _ki.OK
    return q


def test_a_cuff_target_beyond_the_legs_reach_stops_the_knee_at_straight(exo, hyd, human, monkeypatch):
    """The swing cuff's target moved 3 mm a sample away from the hip, to 0.6 m beyond where it
    was: invkine's iterations move no coordinate by more than MAX_STEP, the knee straightens
    without passing through zero, and the compiled step equals the reference's to 1e-9 all the
    way. The plain Newton step (MAX_STEP infinite, on the reference) flips the knee to the
    other branch or jumps by more than MAX_STEP: what the guard is for."""
    compiled = _farc_in_left_support(exo, hyd, human, "compiled")
    reference = _farc_in_left_support(exo, hyd, human, "reference")
    plain = _farc_in_left_support(exo, hyd, human, "reference")
    rows = list(compiled.rows)
    assert R_CUFF_X in rows and list(reference.rows) == rows
    k = rows.index(R_CUFF_X)
    x_m = compiled.x_m[compiled.rows].copy()
    knee0 = compiled.q_m[R_KNEE]
    assert abs(knee0) > 0.05, knee0
    largest, flipped = 0.0, False
    for _ in range(200):
        x_m[k] -= 0.003  # the cuff's target runs backwards, away from the hip, 3 mm a sample
        before = compiled.q_m.copy()
        compiled.q_m = _compiled_invkine(compiled, x_m)
        reference.q_m = reference._invkine(x_m)
        largest = max(largest, float(np.abs(compiled.q_m - before).max()))
        np.testing.assert_allclose(compiled.q_m, reference.q_m, rtol=0, atol=1e-9)
        assert np.sign(compiled.q_m[R_KNEE]) == np.sign(knee0), (
            f"the knee flipped: {compiled.q_m[R_KNEE]:.4f}"
        )
    assert np.isfinite(compiled.q_m).all() and abs(compiled.q_m[R_KNEE]) < 0.05, compiled.q_m[R_KNEE]
    assert largest <= 8 * _ki.MAX_STEP * (1 + 1e-12), largest  # at most 8 iterations a sample
    monkeypatch.setattr(_ki, "MAX_STEP", np.inf)
    x_m = plain.x_m[plain.rows].copy()
    largest = 0.0
    for _ in range(200):
        x_m[k] -= 0.003
        before = plain.q_m.copy()
        plain.q_m = plain._invkine(x_m)
        largest = max(largest, float(np.abs(plain.q_m - before).max()))
        flipped |= bool(np.sign(plain.q_m[R_KNEE]) != np.sign(knee0))
    assert flipped or largest > 8 * 0.05, (flipped, largest)


def test_the_plain_newton_step_is_kept_away_from_the_edge(exo, hyd, human, monkeypatch):
    """A reachable target (the cuff 2 mm back, ten times a walk's move in a sample): invkine
    converges (a second call moves q by < 1e-7: it stops one step after a residual of 1e-4) with
    steps well below MAX_STEP, to the same q as the plain Newton step
    (MAX_STEP infinite, on the reference) to 1e-12: away from the edge the guard changes nothing."""
    farc = _farc_in_left_support(exo, hyd, human, "compiled")
    plain = _farc_in_left_support(exo, hyd, human, "reference")
    rows = list(farc.rows)
    x_m = farc.x_m[farc.rows].copy()
    x_m[rows.index(R_CUFF_X)] -= 0.002
    q0 = farc.q_m.copy()
    q = _compiled_invkine(farc, x_m)
    assert 0 < np.abs(q - q0).max() < 0.5 * _ki.MAX_STEP
    farc.q_m = q
    np.testing.assert_allclose(_compiled_invkine(farc, x_m), q, rtol=0, atol=1e-7)
    monkeypatch.setattr(_ki, "MAX_STEP", np.inf)
    np.testing.assert_allclose(plain._invkine(x_m), q, rtol=0, atol=1e-12)


@pytest.mark.parametrize("value", [_ki.MAX_STEP, _ki.DAMPING])
def test_the_guard_constants_are_small_positive_numbers(value):
    assert 0.0 < value < 0.1


def test_a_knee_at_straight_takes_the_damped_step(exo, hyd, human, monkeypatch):
    """With the swing knee at exactly 0 (a straight leg: the hip's and the knee's motion move the
    cuff along the same line) the Newton system is singular to round-off (its smallest singular
    value ~1e-17): invkine takes the damped step, q stays finite and moves by at most MAX_STEP
    a step, and the compiled step equals the reference's to 1e-9. Where LAPACK reports the
    system exactly singular (info != 0: a 4-step walk with 20 kg stopped so at 3.85 s on a
    ClosureError) the reference takes the same damped step instead of raising (forced here by
    a _dgesv that reports it; the kernel's branch calls the same damped_step)."""
    import exo_pin.control.intent as intent

    compiled = _farc_in_left_support(exo, hyd, human, "compiled")
    reference = _farc_in_left_support(exo, hyd, human, "reference")
    forced = _farc_in_left_support(exo, hyd, human, "reference")
    for farc in (compiled, reference, forced):
        farc.q_m = farc.q_m.copy()
        farc.q_m[R_KNEE] = 0.0
    rows = list(compiled.rows)
    x_m = compiled.x_m[compiled.rows].copy()
    x_m[rows.index(R_CUFF_X)] -= 0.002
    q0 = compiled.q_m.copy()
    q_c = _compiled_invkine(compiled, x_m)
    q_r = reference._invkine(x_m)
    assert np.isfinite(q_c).all() and np.abs(q_c - q0).max() <= 8 * _ki.MAX_STEP * (1 + 1e-12)
    np.testing.assert_allclose(q_c, q_r, rtol=0, atol=1e-9)
    real, calls = intent._dgesv, []

    def singular_first(J, b):
        out = real(J, b)
        calls.append(out[3])
        return (*out[:3], 2) if len(calls) == 1 else out  # LAPACK's "U(2,2) is exactly zero"

    monkeypatch.setattr(intent, "_dgesv", singular_first)
    np.testing.assert_allclose(forced._invkine(x_m), q_r, rtol=0, atol=1e-9)
    assert len(calls) >= 2, calls
