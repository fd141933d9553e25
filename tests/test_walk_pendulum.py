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
from exo_pin.model import ExoModel
from exo_pin.walk import WalkParameters

HEIGHT, G = 0.9, 9.81


@pytest.fixture(scope="module")
def exo():
    return ExoModel.from_urdf()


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


def test_the_hip_follows_the_pendulum_on_the_wearers_centre_of_pressure(exo, walks):
    _, walk = walks
    loads = WearerLoad(walk, 75.0, exo)
    h = walk.spacing
    stride = 20
    idx = np.arange(stride, walk.n_samples - stride, 40)
    x = _hip_x(exo, walk, idx)
    xp, xm = _hip_x(exo, walk, idx + stride), _hip_x(exo, walk, idx - stride)
    acc = (xp - 2.0 * x + xm) / (stride * h) ** 2
    F, cop, feet = loads.force[idx], loads.cop[idx], walk.feet[idx]
    p = np.sum(F * (feet[:, :, 0] + cop * np.cos(feet[:, :, 2])), axis=1) / F.sum(axis=1)
    model = G / HEIGHT * (x - p)
    assert np.abs(acc).max() > 0.3  # it does accelerate [m/s^2]
    np.testing.assert_allclose(acc, model, atol=2e-3 * np.abs(model).max())


def test_it_starts_at_rest_near_the_centre_of_pressure_and_keeps_the_pace(exo, walks):
    plain, walk = walks
    assert np.abs(walk.v[0]).max() < 1e-3  # the one-sided difference of a 0.43 m/s^2 start
    loads = WearerLoad(walk, 75.0, exo)
    F, cop, feet = loads.force[0], loads.cop[0], walk.feet[0]
    p0 = float(np.sum(F * (feet[:, 0] + cop)) / F.sum())
    # at rest at the divergent component xi(0), 4 cm ahead of p(0): an initial acceleration
    # g / height (xi(0) - p(0)) ~ 0.43 m/s^2 (docs/walk.md: the start has no anticipatory shift)
    assert 0.0 < _hip_x(exo, walk, [0])[0] - p0 < 0.05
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
