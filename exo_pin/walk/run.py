"""Running a walk (see :mod:`exo_pin.walk`)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..contact import UnilateralContact
from ..control.differentiator import BumplessFilter
from ..exceptions import ParameterError, one_line
from ..human import WalkingMotion
from ..human.wearer import WearerLoad
from ..hydraulics import HydraulicParameters
from ..model import ExoModel
from ..phases import UNILATERAL_WALKING_SEQUENCE, WALKING_SEQUENCE, phase_by_name
from ..results import summary_metrics, write_json
from .metrics import (
    contact_geometry,
    contact_metrics,
    drift_metrics,
    feasibility,
    feasibility_unilateral,
    walk_metrics,
)
from .parameters import PAYLOAD_BODY, WalkParameters, walk_gain_overrides
from .sizing import hydraulic_power, sizing_metrics

__all__ = ["PayloadModels", "WalkResult", "check_walk_size", "payload_models", "run_walk"]


@dataclass(frozen=True)
class WalkResult:
    """A finished (or failed) walk.

    Attributes:
        parameters: the :class:`WalkParameters`.
        human: the human's :class:`~exo_pin.human.WalkingMotion`.
        log: the simulation log (``exo_pin.sim.SimulationLog``) with the feasibility signals.
        metrics: :func:`walk_metrics` plus the simulator's summary.
        transitions: the exoskeleton's phase switches as (t [s], phase name).
        wall_time_s: wall time of the closed loop [s].
        error: the one-line error that stopped the run, or None when it completed.
        out_dir: where the files went (or None).
    """

    parameters: WalkParameters
    human: WalkingMotion
    log: object
    metrics: dict
    transitions: tuple[tuple[float, str], ...]
    wall_time_s: float
    error: str | None = None
    out_dir: Path | None = None

    @property
    def completed(self) -> bool:
        """All steps done, no invariant violated."""
        return self.error is None and self.metrics["steps_completed"] >= self.parameters.steps


def run_walk(
    parameters: WalkParameters | None = None,
    *,
    out_dir: str | Path | None = None,
    progress: bool | None = None,
    exo: ExoModel | None = None,
    hydraulics: HydraulicParameters | None = None,
    echo: Callable[[str], None] | None = None,
) -> WalkResult:
    """Walk ``parameters.pattern.steps`` steps; write ``log.npz`` (the compact form of
    :mod:`exo_pin.log_format`) and ``metrics.json`` to ``out_dir``. The metrics are computed
    from the float64 log in memory, before it is written.

    A run stopped by a violated invariant is not raised: the result carries ``error`` and the
    log so far (its metrics say how many steps were completed).

    Args:
        parameters: the walk (default :class:`WalkParameters`).
        out_dir: output folder (created), or None for no files.
        progress: progress bar (None: when the run is slow).
        exo, hydraulics: the plant's and controller's models (default: the packaged ones).
        echo: called with one-line progress messages.
    """
    from ..control.presets import build_controller
    from ..control.supervisor import ContactSwitchSupervisor, FootSwitchSupervisor
    from ..plant import Plant, static_initial_state
    from ..sim import SimulationError, SimulationInterrupted, SimulationOptions, simulate

    p = parameters or WalkParameters()
    check_walk_size(p)
    exo = exo or ExoModel.from_urdf()
    hydraulics = hydraulics or HydraulicParameters.from_toml()
    say = echo or (lambda msg: None)
    human = WalkingMotion.build(exo, p.pattern, dt=p.dt)
    say(f"human: {human!r}")
    interface = p.interface
    first = phase_by_name(human.phase_name_at(0.0))
    unilateral = p.contact == "unilateral"
    models = payload_models(p, exo)
    plant_exo, controller_exo = models.plant, models.controller
    contact = UnilateralContact(plant_exo, p.mu) if unilateral else None
    loads = WearerLoad(human, p.wearer_mass, plant_exo) if p.wearer_mass > 0.0 else None
    plant = Plant(
        plant_exo, hydraulics, first, human=human, interface=interface, contact=contact, foot_loads=loads
    )
    h0, h1 = human.at(0.0), human.at(p.dt)
    a0 = (np.array(h1.v) - np.array(h0.v)) / p.dt if p.dynamic_start else None
    x0 = static_initial_state(plant, np.array(h0.q), np.array(h0.v), a0)
    controller = build_controller(
        p.controller,
        interface=interface,
        gains=walk_gain_overrides(
            p.normal_force_margin,
            point_margin=p.point_margin,
            double_support_margin=p.double_support_margin,
            allocation_mu=p.allocation_mu,
            relax=p.relax,
            human_feedforward=p.human_feedforward,
            heel_strike_K4=p.heel_strike_K4 or None,
            allocation_smoothing=p.allocation_smoothing,
            unload_tangential=p.unload_tangential,
            swing_ground_known=p.swing_ground,
        ),
        differentiator=BumplessFilter.factory(p.blend_time),
        balance=p.balance or None,
    )
    if unilateral:
        supervisor = ContactSwitchSupervisor(
            sequence=UNILATERAL_WALKING_SEQUENCE, max_skip=1, wearer=human, keep_swing_on_graze=p.swing_ground
        )
    else:
        supervisor = FootSwitchSupervisor(
            tolerance=p.switch_tolerance, human=human, sequence=WALKING_SEQUENCE, max_skip=1
        )
    duration = math.floor(human.t_end / p.dt) * p.dt
    options = SimulationOptions(
        duration=duration,
        dt=p.dt / p.plant_substeps,
        control_period=p.dt if p.plant_substeps > 1 else None,
        max_constraint_residual=p.max_constraint_residual,
        progress=progress,
        tell_initial_velocity=bool(p.dynamic_start),
        log_every=p.log_every,
    )
    out = Path(out_dir) if out_dir is not None else None
    error = None
    wall0 = time.perf_counter()
    try:
        result = simulate(
            plant, controller, x0, options, supervisor=supervisor, controller_exo=controller_exo
        )
        log, base = result.log, dict(result.metrics)
    except SimulationError as err:
        error = one_line(err)
        log = err.log
        if log is None:
            raise
        if isinstance(err, SimulationInterrupted):  # Ctrl-C or SIGTERM: keep the log, stop at once
            raise _save_interrupted(out, log, err, time.perf_counter() - wall0) from None
        base = summary_metrics(log, time.perf_counter() - wall0)
        base["error"] = error
    wall = time.perf_counter() - wall0
    geometry = contact_geometry(exo, log) if unilateral else None
    feas = feasibility_unilateral(geometry, log, p.mu) if unilateral else feasibility(exo, log, p.mu)
    for name in ("min_normal_force", "normal_ok", "friction_ok", "cop_ok"):
        log.signals[name] = feas[name]
    log.signals["hydraulic_power"] = hydraulic_power(hydraulics, log["u"], log["P1"], log["P2"])
    log.signals["joint_power"] = log["tau"] * log["v"][:, 3:]
    transitions = tuple(supervisor.transitions)
    metrics = {**base, **walk_metrics(log, transitions, feas, human)}
    metrics["controller_drift"] = drift_metrics(log)
    metrics["actuators"] = {  # the cylinders and valves the walk ran on (--hydraulics)
        "bore_m": hydraulics.bore_diameter.tolist(),
        "rod_m": hydraulics.rod_diameter.tolist(),
        "supply_pressure_Pa": float(hydraulics.supply_pressure),
        "valve_flow_gain_m3_per_s_V_sqrtPa": hydraulics.flow_gain.tolist(),
    }
    metrics["wall_time_s"] = wall
    metrics["desired_jumps_rad"] = [[name, round(j, 9)] for name, j in controller.high.filter.jumps]
    metrics["contact_model"] = p.contact
    metrics.update(sizing_metrics(exo, hydraulics, log, p))
    if unilateral:
        metrics.update(contact_metrics(geometry, log, human))
        metrics["contact_events"] = [[round(t, 6), name] for t, name in plant.contact_events]
        metrics["penetration_max_m"] = plant.penetration_max
        metrics["unmodelled_switch_patterns"] = [[round(t, 6), list(k)] for t, k in supervisor.unmodelled]
    balance = getattr(controller.high, "balance", None)
    if balance is not None:
        metrics["balance_reference"] = {"infeasible": balance.infeasible, "relaxed": balance.relaxed}
    metrics["allocation_contact_fallbacks"] = getattr(controller.low, "contact_fallbacks", {})
    metrics["parameters"] = {
        "pattern": {k: getattr(p.pattern, k) for k in p.pattern.__dataclass_fields__},
        "translational_stiffness_N_per_m": p.translational_stiffness,
        "rotational_stiffness_Nm_per_rad": p.rotational_stiffness,
        "controller": p.controller,
        "dt_s": p.dt,
        "switch_tolerance_m": p.switch_tolerance,
        "mu": p.mu,
        "blend_time_s": p.blend_time,
        "normal_force_margin_N": p.normal_force_margin,
        "unload_tangential_N": p.unload_tangential,
        "swing_ground": p.swing_ground,
        "payload_com_m": list(p.payload_com),
        "payload_known": p.payload_known,
        "log_rate_Hz": p.log_rate,
    }
    metrics["human"] = {
        "pelvis_drop_m": human.pelvis_drop,
        "min_knee_flexion_rad": float(human.knee_flexion.min()),
        "speed_m_per_s": p.pattern.speed,
    }
    if error is not None:
        metrics["error"] = error
    metrics["status"] = "failed" if error is not None else "complete"
    log.meta["walk"] = {"steps": p.steps, "transitions": [list(t) for t in transitions]}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        log.save_npz(out / "log.npz", compact=True)
        write_json(out / "metrics.json", metrics)
    return WalkResult(p, human, log, metrics, transitions, wall, error, out)


@dataclass(frozen=True)
class PayloadModels:
    """The walk's rigid-body models with its pack (:func:`payload_models`).

    Attributes:
        plant: the plant's model: the exoskeleton with the pack on its pelvis link.
        controller: the controller's nominal model: ``plant`` when the pack is known, the
            exoskeleton alone otherwise.
    """

    plant: ExoModel
    controller: ExoModel


def payload_models(parameters: WalkParameters, exo: ExoModel) -> PayloadModels:
    """The plant's and the controller's models of a walk: ``exo`` with
    ``parameters.payload_mass`` [kg] at ``payload_com`` [m] in the pelvis frame
    (:meth:`~exo_pin.model.ExoModel.with_added_mass` on :data:`PAYLOAD_BODY`, the mechanism of
    Set 3's ``[payload]``), and for the controller the same or, with ``payload_known`` False,
    ``exo`` itself. No pack: both are ``exo``."""
    p = parameters
    if p.payload_mass <= 0.0:
        return PayloadModels(exo, exo)
    plant_exo = exo.with_added_mass(PAYLOAD_BODY, p.payload_mass, p.payload_com)
    return PayloadModels(plant_exo, plant_exo if p.payload_known else exo)


def check_walk_size(parameters: WalkParameters) -> None:
    """Before anything is built: the walk fits the resource limits of :mod:`exo_pin.limits`.

    Raises:
        ParameterError: naming the steps, the cadence, the walk's length and the limit.
    """
    from .. import limits

    pattern = parameters.pattern
    estimate = limits.estimate_walk(pattern.duration, parameters.dt)
    problem = estimate.problem()
    if problem is not None:
        raise ParameterError(
            f"WalkParameters: {pattern.steps} steps at {pattern.cadence:g} steps/min is a walk of "
            f"{pattern.duration:.4g} s ({estimate.plant_steps:.3g} plant steps) and {problem}"
        )


def _save_interrupted(out: Path | None, log, err, wall: float):
    """An interrupted walk: its log so far and metrics.json with ``"status": "interrupted"``
    (no feasibility report: a SIGTERM leaves little time); returns ``err`` naming the log."""
    if out is None:
        return err
    metrics = {**summary_metrics(log, wall), "status": "interrupted", "error": one_line(err)}
    log.meta["status"] = "interrupted"
    saved = log.save_npz(out / "log.npz", compact=True)
    write_json(out / "metrics.json", metrics)
    return err.with_log(log, saved)
