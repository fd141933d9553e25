"""A pack on the back frame (issue 15, item 2): part of the plant's inertia, known to the
controller's nominal model or not, and carried to the ground in a static stance."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from exo_pin.exceptions import ExoPinError, ParameterError
from exo_pin.human import WalkingMotion
from exo_pin.hydraulics import HydraulicParameters
from exo_pin.model import ExoModel
from exo_pin.phases import phase_by_name
from exo_pin.plant import Plant, static_initial_state
from exo_pin.walk import MAX_PAYLOAD_KG, PAYLOAD_BODY, PAYLOAD_COM, WalkParameters, payload_models, run_walk


@pytest.fixture(scope="module")
def exo():
    return ExoModel.from_urdf()


@pytest.fixture(scope="module")
def hyd():
    return HydraulicParameters.from_toml()


@pytest.mark.parametrize("mass", [10.0, 20.0])
def test_the_pack_adds_its_mass_to_the_plant_and_the_known_model(exo, mass):
    bare = pin.computeTotalMass(exo.model)
    known = payload_models(WalkParameters(payload_mass=mass), exo)
    assert pin.computeTotalMass(known.plant.model) == pytest.approx(bare + mass, rel=1e-12)
    assert known.controller is known.plant
    unknown = payload_models(WalkParameters(payload_mass=mass, payload_known=False), exo)
    assert pin.computeTotalMass(unknown.plant.model) == pytest.approx(bare + mass, rel=1e-12)
    assert pin.computeTotalMass(unknown.controller.model) == pytest.approx(bare, rel=1e-12)
    none = payload_models(WalkParameters(), exo)
    assert none.plant is exo and none.controller is exo


def test_the_pack_sits_at_its_centre_of_mass_in_the_pelvis_frame(exo):
    """The centre of mass of exoskeleton + pack is the mass-weighted mean of the exoskeleton's and
    the pack's point (the pelvis frame's placement of PAYLOAD_COM), at a walking pose."""
    mass = 20.0
    plant = payload_models(WalkParameters(payload_mass=mass), exo).plant
    q = np.array(WalkingMotion.build(exo, WalkParameters().with_steps(1).pattern, dt=1e-3).at(0.3).q)
    m0 = pin.computeTotalMass(exo.model)
    c0 = pin.centerOfMass(exo.model, exo.data, q)
    pin.forwardKinematics(exo.model, exo.data, q)
    point = pin.updateFramePlacement(exo.model, exo.data, exo.frame_id(PAYLOAD_BODY)).act(
        np.array(PAYLOAD_COM)
    )
    c = pin.centerOfMass(plant.model, plant.data, q)
    np.testing.assert_allclose(c, (m0 * c0 + mass * point) / (m0 + mass), atol=1e-12)


@pytest.mark.parametrize("phase", ["LSP", "DSP"])
@pytest.mark.parametrize("mass", [0.0, 20.0])
def test_a_static_stance_puts_exoskeleton_and_pack_on_the_ground(exo, hyd, phase, mass):
    """At the pressures that hold a stance still, the plant's ground wrenches carry (32 kg + pack) g
    and its acceleration is zero."""
    plant_exo = payload_models(WalkParameters(payload_mass=mass), exo).plant
    pattern = WalkParameters().with_steps(2).pattern
    human = WalkingMotion.build(exo, pattern, dt=1e-3)
    t = next(t for t in np.arange(0.0, human.t_end, 1e-3) if human.phase_name_at(float(t)) == phase)
    plant = Plant(plant_exo, hyd, phase_by_name(phase))
    x0 = static_initial_state(plant, np.array(human.at(float(t)).q))
    out: dict = {}
    dx = plant.derivative(0.0, x0, np.zeros(6), out)
    weight = -plant_exo.model.gravity.linear[1] * pin.computeTotalMass(plant_exo.model)
    assert weight == pytest.approx(9.81 * (32.0 + mass), rel=1e-3)
    vertical = out["F_L"][1] + out["F_R"][1]
    assert vertical == pytest.approx(weight, rel=1e-9), f"ground carries {vertical:.3f} N of {weight:.3f} N"
    L = plant.layout
    assert np.abs(dx[L.v]).max() < 1e-6, "the stance is not static"


def test_walk_parameters_refuse_a_bad_pack():
    for bad in (-1.0, math.nan, math.inf, MAX_PAYLOAD_KG + 1.0, "20", True):
        with pytest.raises(
            ParameterError, match=r"WalkParameters.payload_mass: expected a number in \[0, 100\]"
        ):
            WalkParameters(payload_mass=bad)
    with pytest.raises(ParameterError, match="payload_known"):
        WalkParameters(payload_known=1)
    with pytest.raises(ExoPinError, match=r"WalkParameters\.payload_com: expected shape"):
        WalkParameters(payload_com=(0.0, 0.1))


@pytest.mark.slow
def test_a_walk_with_a_pack_starts_with_the_ground_carrying_it(exo):
    """The walk's plant carries the pack and the wearer: in its first logged sample (standing
    at rest, no interaction force yet) the ground carries (32 kg + pack + wearer) g; the
    metrics name both."""
    result = run_walk(WalkParameters(payload_mass=10.0).with_steps(1), progress=False, exo=exo)
    log, m = result.log, result.metrics
    assert m["payload_kg"] == 10.0 and m["parameters"]["payload_known"] is True
    assert m["wearer_mass_kg"] == 75.0  # the unilateral walk's default wearer
    ground = log["F_L"][0, 1] + log["F_R"][0, 1]
    assert np.abs(log["F_hm"][0]).max() < 1e-9
    assert ground == pytest.approx(9.81 * (42.0 + 75.0), rel=1e-9), ground
    # the default log keeps 1 kHz of the 10 kHz control samples
    assert m["parameters"]["log_rate_Hz"] == 1000.0
    np.testing.assert_allclose(np.diff(log["t"]), 1e-3, rtol=1e-9)


def test_the_log_rate_is_the_simulators_decimation():
    assert WalkParameters().log_every == 10
    assert WalkParameters(log_rate=1e4).log_every == 1
    assert WalkParameters(log_rate=500.0).log_every == 20
    for bad in (3000.0, 2e4, 0.0, -1.0, math.nan, "1000"):
        with pytest.raises(ParameterError, match=r"WalkParameters\.log_rate: expected"):
            WalkParameters(log_rate=bad)
