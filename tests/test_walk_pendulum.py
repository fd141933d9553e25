"""The wearer's hip as a linear inverted pendulum (WalkingPattern.pendulum_height): the built
motion's hip, by Pinocchio's kinematics of its configuration, against the pendulum's equation
with the centre of pressure recomputed from the wearer's plate loads (WearerLoad) and the
motion's own sole poses -- not from the builder's formulas."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from exo_pin.exceptions import ParameterError
from exo_pin.human import WalkingMotion, WalkingPattern
from exo_pin.human.wearer import WearerLoad
from exo_pin.walk import WalkParameters

HEIGHT, G = 0.9, 9.81


@pytest.fixture(scope="module")
def walks(exo):
    """The default unilateral walk's pattern (standing start, 0.6 s ramp), 2 steps, with and
    without the pendulum."""
    plain = WalkParameters(pattern=WalkingPattern(steps=2)).pattern
    pend = WalkParameters(pattern=WalkingPattern(steps=2), pendulum_height=HEIGHT).pattern
    assert plain.pendulum_height == 0.0 and pend.pendulum_height == HEIGHT
    return (WalkingMotion.build(exo, plain, dt=1e-4), WalkingMotion.build(exo, pend, dt=1e-4))


def _hip_x(exo, walk, idx):
    model, data = exo.model, exo.data
    fid = exo.frame_id("pelvis")
    out = np.empty(len(idx))
    for j, i in enumerate(idx):
        pin.framesForwardKinematics(model, data, walk.q[i])
        out[j] = data.oMf[fid].translation[0]
    return out


def _hip_acceleration(exo, walk, idx, stride=20):
    x = _hip_x(exo, walk, idx)
    xp, xm = _hip_x(exo, walk, idx + stride), _hip_x(exo, walk, idx - stride)
    return x, (xp - 2.0 * x + xm) / (stride * walk.spacing) ** 2


def test_the_hip_follows_the_pendulum_on_the_wearers_centre_of_pressure(exo, walks):
    """After the start ramp (0.6 s here) the drive is the plates' centre of pressure exactly."""
    _, walk = walks
    loads = WearerLoad(walk, 75.0, exo)
    idx = np.arange(round(walk.pattern.start_ramp / walk.spacing), walk.n_samples - 20, 40)
    x, acc = _hip_acceleration(exo, walk, idx)
    F, cop, feet = loads.force[idx], loads.cop[idx], walk.feet[idx]
    p = np.sum(F * (feet[:, :, 0] + cop * np.cos(feet[:, :, 2])), axis=1) / F.sum(axis=1)
    model = G / HEIGHT * (x - p)
    assert np.abs(acc).max() > 0.3  # it does accelerate [m/s^2]
    np.testing.assert_allclose(acc, model, atol=2e-3 * np.abs(model).max())


def test_it_starts_at_rest_on_the_standing_hip_after_an_anticipatory_shift(exo, walks):
    """At t = 0 the hip is where the walk without the pendulum stands (midway between the feet),
    at rest (velocity and acceleration ~0); over the ramp the drive leads the plates' centre of
    pressure by the anticipatory shift, which is gone at the ramp's end."""
    plain, walk = walks
    assert _hip_x(exo, walk, [0])[0] == pytest.approx(_hip_x(exo, plain, [0])[0], abs=1e-9)
    assert np.abs(walk.v[0]).max() < 1e-6
    _, acc0 = _hip_acceleration(exo, walk, np.array([20]))
    assert abs(acc0[0]) < 1e-3
    loads = WearerLoad(walk, 75.0, exo)
    F, cop, feet = loads.force[0], loads.cop[0], walk.feet[0]
    p0 = float(np.sum(F * (feet[:, 0] + cop)) / F.sum())
    assert p0 - _hip_x(exo, walk, [0])[0] > 0.05  # the plates' centre of pressure is ahead
    # the feet are the same footprints, and the hip covers the same distance at the end
    assert walk.footprints == plain.footprints
    n = walk.n_samples - 1
    gap = _hip_x(exo, walk, [n])[0] - _hip_x(exo, plain, [n])[0]
    assert abs(gap) < 0.15


def test_off_by_default_and_refused_when_negative():
    assert WalkingPattern().pendulum_height == 0.0
    assert WalkParameters().pattern.pendulum_height == 0.0
    with pytest.raises(ParameterError, match="pendulum_height"):
        WalkingPattern(pendulum_height=-0.1)
    with pytest.raises(ParameterError, match="pendulum_height"):
        WalkParameters(pendulum_height=float("nan"))
    assert replace(WalkingPattern(), pendulum_height=0.9).pendulum_height == 0.9
