"""Turning a scenario into a run: the human motion, then the plant, the controller, the initial
state and the simulation options of one controller (:func:`build_run`).

Modelling errors are plant-only, as in the paper: the controller always keeps the nominal
rigid-body model (no payload) and the nominal interface (the file's stiffness, no damping).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..exceptions import ScenarioError
from .scenario import TASK_CONTROLLERS, Scenario

__all__ = ["RunSetup", "build_human_motion", "build_run", "gain_overrides"]


class RunSetup(NamedTuple):
    """Everything :func:`exo_pin.sim.simulate` needs for one controller of a scenario.

    Attributes:
        plant: the plant (with payload and interface damping where the scenario has them).
        controller: the controller.
        x0: the initial state (the human's initial pose, at rest, pressures holding it).
        options: simulation options (duration, dt, decimation).
        controller_exo: the controller's nominal rigid-body model.
        motion: the human's motion (``exo_pin.human.HumanMotion``).
    """

    plant: Any
    controller: Any
    x0: np.ndarray
    options: Any
    controller_exo: Any
    motion: Any


def build_human_motion(scenario: Scenario, exo=None):
    """The human's motion of a scenario (the paper's sinusoids through the kinematics with the
    stance fixed), covering ``duration_s`` plus 10 ms. Building it checks reachability; its
    ``min_knee_flexion_rad`` is the smallest knee flexion the run will see.

    Raises:
        UnreachableStanceError, SingularConstraintError: the stance cannot be held.
    """
    from .. import human
    from ..model import ExoModel
    from ..phases import phase_by_name

    exo = exo if exo is not None else ExoModel.from_urdf(scenario.model.urdf)
    return human.HumanMotion.from_joint_reference(
        exo,
        phase_by_name(scenario.phase),
        human.paper_reference(scenario.phase),
        duration=scenario.duration_s + 0.01,
        dt=scenario.dt_s,
        stance_targets=scenario.human.stance_targets(scenario.phase),
    )


def gain_overrides(scenario: Scenario) -> dict | None:
    """The ``gains=`` table of :func:`exo_pin.control.presets.build_controller` for a scenario's
    ``[gains]`` (None without one): the presets with the given values replaced, for the
    scenario's phase (its "DSP" entry in double support, else "default"), in every joint of
    C1 (also FARC+C1's low level) and every component of FARC+C1 and FARC+C2."""
    import dataclasses

    from ..control.presets import GAINS, LOW_LEVEL_OF_FARC_C1

    g = scenario.gains.given() if scenario.gains is not None else {}
    if not g:
        return None
    key = "DSP" if scenario.phase == "DSP" else "default"
    out: dict = {}
    c1 = {
        field: (g[f"c1_{field}"],) * 6 if field in ("kp", "ki", "kd", "vf") else g[f"c1_{field}"]
        for field in ("kp", "ki", "kd", "vf", "flow_feedforward", "velocity_filter_hz")
        if f"c1_{field}" in g
    }
    if c1:
        for name in ("C1", LOW_LEVEL_OF_FARC_C1):
            base = GAINS[name].get(key, GAINS[name]["default"])
            out[name] = {**GAINS[name], key: dataclasses.replace(base, **c1)}
    farc: dict = {}
    if "farc_K1" in g:
        farc["K1"] = (g["farc_K1"],) * 9
    if "farc_gamma" in g:
        farc["gamma"] = (g["farc_gamma"],) * 9
    if "farc_differentiator_bandwidth_rad_s" in g:
        farc["differentiator_bandwidth"] = g["farc_differentiator_bandwidth_rad_s"]
    if farc:
        for name in ("FARC+C1", "FARC+C2"):
            base = GAINS[name].get(key, GAINS[name]["default"])
            out[name] = {**GAINS[name], key: dataclasses.replace(base, **farc)}
    return out


def build_run(
    scenario: Scenario,
    controller: str,
    *,
    exo=None,
    hydraulics=None,
    motion=None,
    progress: bool | None = False,
) -> RunSetup:
    """Plant, controller, initial state and options of one controller of a scenario.

    Tracking (Set 1): the plant has no human; the controller tracks the human's joint
    trajectory. Interaction (Sets 2-4): the human drives the plant's interface and the FARC
    controller knows the nominal interface only. A payload goes on the plant's model only;
    the controller keeps ``exo`` (the nominal model).

    Args:
        scenario: the scenario.
        controller: one of ``scenario.controllers`` (any name valid for its task).
        exo, hydraulics: nominal models (default: the scenario's, ``scenario.model.build()``).
        motion: the human motion (default :func:`build_human_motion`).
        progress: the simulator's progress bar (None: when a run takes over 2 s).
    Raises:
        ScenarioError: a controller the task does not accept.
    """
    from .. import human, sim
    from ..control.presets import build_controller
    from ..hydraulics import HydraulicParameters
    from ..model import ExoModel
    from ..phases import phase_by_name

    allowed = TASK_CONTROLLERS[scenario.task]
    if controller not in allowed:
        raise ScenarioError(
            str(scenario.source or f"<{scenario.name}>"),
            "controllers",
            f"expected controller names for task {scenario.task!r}, each one of {', '.join(allowed)}, "
            f"got {controller!r}",
        )
    if exo is None:
        exo = ExoModel.from_urdf(scenario.model.urdf)
    if hydraulics is None:
        hydraulics = HydraulicParameters.from_toml(scenario.model.hydraulics, exo=exo)
    motion = motion if motion is not None else build_human_motion(scenario, exo)
    phase = phase_by_name(scenario.phase)
    plant_exo = exo
    if scenario.payload is not None:
        p = scenario.payload
        plant_exo = exo.with_added_mass(p.body, p.mass_kg, p.com_m)
    contact = None
    if scenario.contact.model == "unilateral":
        from ..contact import UnilateralContact

        contact = UnilateralContact(plant_exo, scenario.contact.friction)
    gains = gain_overrides(scenario)
    if scenario.task == "tracking":
        plant = sim.Plant(plant_exo, hydraulics, phase, contact=contact)
        ctrl = build_controller(
            controller, human=motion, reference=human.paper_reference(scenario.phase), gains=gains
        )
    else:
        assert scenario.interface is not None
        plant = sim.Plant(
            plant_exo,
            hydraulics,
            phase,
            human=motion,
            interface=scenario.interface.plant_parameters(),
            contact=contact,
        )
        ctrl = build_controller(controller, interface=scenario.interface.nominal_parameters(), gains=gains)
    x0 = sim.static_initial_state(plant, motion.at(0.0).q)
    options = sim.SimulationOptions(
        duration=scenario.duration_s, dt=scenario.dt_s, log_every=scenario.log_every, progress=progress
    )
    return RunSetup(plant, ctrl, x0, options, exo, motion)
