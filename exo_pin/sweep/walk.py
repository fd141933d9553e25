"""Walk sweeps (``task = "walk"``): the walk's keys, each point's
:class:`~exo_pin.walk.WalkParameters`, its run id and what a worker runs for it.

A walk sweep spec has ``task = "walk"`` instead of ``scenario = ...``; ``controllers`` (default
``["FARC+C2"]``, a FARC controller), ``mode``, ``samples``, ``seed``, ``[fixed]`` and
``[parameters]`` are as for a scenario sweep (:mod:`exo_pin.sweep`). The keys
(:data:`WALK_KEYS`) follow ``exo-pin walk``'s options:

=============================================  ============================  =============================================
key                                            ``exo-pin walk``              value
=============================================  ============================  =============================================
``steps``                                      ``--steps``                   integer >= 1 (default 6; grid only)
``speed_m_per_s``                              ``--walk-speed``              walking speed [m/s] > 0: cadence and step
                                                                             length by the walk ratio
                                                                             (:meth:`~exo_pin.human.WalkingPattern.at_speed`)
``walk_ratio``                                 ``--walk-ratio``              with ``speed_m_per_s``: step length / cadence
                                                                             [m/(steps/min)] (default 0.006)
``cadence``                                    ``--cadence``                 steps/min in (0, 240] (not with the speed)
``step_length``                                ``--step-length``             [m] > 0 (not with the speed)
``payload_kg``                                 ``--payload``                 the pack [kg] in [0, 100]
``payload_com_m``                              (Python)                      its centre of mass, 3 numbers [m] (grid only)
``payload_known``                              ``--payload-unknown``         true / false (grid only)
``wearer_mass_kg``                             ``--wearer-mass``             [kg] >= 0
``mu``                                         ``--friction``                the ground's friction coefficient > 0
``interface_stiffness_N_per_m``                ``--interface-stiffness``     the back's and cuffs' translational interface
                                                                             stiffness [N/m] > 0 (default 1e4)
``interface_rotational_stiffness_Nm_per_rad``  (Python)                      the rotational one [N m/rad] > 0 (default 500)
``pendulum_height_m``                          ``--pendulum-height``         the wearer's hip as an inverted pendulum [m]
                                                                             >= 0 (0: at the gait's pace)
``height_harmonics``                           ``--height-harmonics``        the wearer's hip height: the clinical profile's
                                                                             first K step harmonics, integer >= 0
``toe_clearance_m``                            ``--toe-clearance``           the wearer's extra swing-foot height early in
                                                                             the swing [m] >= 0 (default 0.003)
``plant_substeps``                             ``--plant-substeps``          plant steps per control sample, integer >= 1
                                                                             (the noise floor; default 1)
``initiation_steps``                           ``--initiation-steps``        gait initiation: the first N steps shorter,
                                                                             integer >= 0 (default 0)
``first_step_fraction``                        ``--first-step-fraction``     the first step / the step length, in (0, 1]
``initiation_shift_m``                         ``--initiation-shift``        the hip ahead of its pace until the first toe
                                                                             off [m], in [0, step length]
``contact``                                    ``--contact``                 ``"unilateral"`` or ``"phase"`` (grid only)
``log_rate``                                   ``--log-rate``                [Hz], 10 kHz / a whole number, <= 1000 here
``model.urdf``,                                ``--urdf``                    a file (relative: to the current folder, else
``model.hydraulics``                                                         to the spec's); ``exo-pin sweep --urdf`` sets
                                                                             ``model.urdf``
=============================================  ============================  =============================================

A key left out takes :class:`~exo_pin.walk.WalkParameters`' default (the wearer's mass, the
pack: 0). A run's id (:func:`walk_run_id`) hashes every field of its resolved
``WalkParameters`` (the pattern's included), the controller, the swept values, the contents
of the URDF and hydraulics file it runs and the code version. Its row has the walk's sizing
metrics (:data:`WALK_METRIC_COLUMNS`); a walk that stops on a violated invariant is a
``failed`` row with the error and ``failed_at_s``, the simulated time it stopped at.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..exceptions import SweepError, one_line

if TYPE_CHECKING:
    from ..walk import WalkParameters

__all__ = [
    "WALK_CONTROLLERS",
    "WALK_KEYS",
    "WALK_MAIN_METRICS",
    "WALK_METRIC_COLUMNS",
    "WalkPoint",
    "check_walk_keys",
    "check_walk_value",
    "execute_walk",
    "flatten_walk_metrics",
    "walk_error_key",
    "walk_identity",
    "walk_model_files",
    "walk_point",
    "walk_run_id",
]

#: Key -> kind ("int", "number", "bool", "string", "vector3") of a walk sweep's keys.
WALK_KEYS: dict[str, str] = {
    "steps": "int",
    "speed_m_per_s": "number",
    "walk_ratio": "number",
    "cadence": "number",
    "step_length": "number",
    "payload_kg": "number",
    "payload_com_m": "vector3",
    "payload_known": "bool",
    "wearer_mass_kg": "number",
    "mu": "number",
    "interface_stiffness_N_per_m": "number",
    "interface_rotational_stiffness_Nm_per_rad": "number",
    "pendulum_height_m": "number",
    "height_harmonics": "int",
    "plant_substeps": "int",
    "toe_clearance_m": "number",
    "initiation_steps": "int",
    "first_step_fraction": "number",
    "initiation_shift_m": "number",
    "contact": "string",
    "log_rate": "number",
    "model.urdf": "string",
    "model.hydraulics": "string",
}
#: The controllers a walk can run (FARC over C1 or C2); the default is the first.
WALK_CONTROLLERS: tuple[str, ...] = ("FARC+C2", "FARC+C1")
_CONTACTS = ("unilateral", "phase")
_MAX_CADENCE = 240.0
_MAX_PAYLOAD = 100.0
_MAX_LOG_RATE = 1000.0  # keep the workers' logs small, as log_every >= 10 for scenarios

_JOINTS = ("l_ankle", "l_knee", "l_hip", "r_hip", "r_knee", "r_ankle")
_CUFFS = ("l_cuff", "r_cuff")
#: The walk's results.csv metric columns: how far it went, the sizing metrics
#: (docs/walk.md), the contact report.
WALK_METRIC_COLUMNS: tuple[str, ...] = (
    "steps_completed",
    "mean_speed_m_per_s",
    "back_force_rms_N",
    "back_force_max_N",
    *(f"cuff_force_rms_N_{c}" for c in _CUFFS),
    *(f"cuff_force_max_N_{c}" for c in _CUFFS),
    "hydraulic_power_mean_W",
    "hydraulic_power_peak_W",
    "hydraulic_energy_J",
    *(f"joint_power_mean_abs_W_{j}" for j in _JOINTS),
    *(f"joint_power_peak_W_{j}" for j in _JOINTS),
    "payload_back_share",
    "back_vertical_force_mean_N",
    "payload_kg",
    "wearer_mass_kg",
    "min_normal_force_N",
    "feasibility_violations",
    "friction_violations",
    "cop_violations",
    "unplanned_liftoffs",
    "slip_max_m",
    "constraint_residual_max",
    "pressure_min_Pa",
    "pressure_max_Pa",
)
#: The two metrics of a walk sweep's summary figure (:func:`exo_pin.sweep.walk_figure.walk_sweep_figure`).
WALK_MAIN_METRICS: tuple[str, str] = ("back_force_rms_N", "hydraulic_power_mean_W")


@dataclass(frozen=True)
class WalkPoint:
    """One walk of a sweep: its parameters and the model files it runs (None: the packaged).

    Attributes:
        parameters: the resolved :class:`~exo_pin.walk.WalkParameters`.
        urdf, hydraulics: absolute paths of the URDF and the hydraulics TOML, or None.
    """

    parameters: WalkParameters
    urdf: str | None = None
    hydraulics: str | None = None


# ----------------------------------------------------------------------------- the spec
def _resolve_file(path: Path, where: str, text: str) -> str:
    candidate = Path(text)
    if not candidate.is_absolute() and not candidate.is_file() and (path.parent / candidate).is_file():
        candidate = path.parent / candidate
    if not candidate.is_file():
        raise SweepError(path, where, f"expected an existing file, got {text!r}")
    return str(candidate.resolve())


def check_walk_value(path: Path, where: str, key: str, value: Any) -> Any:
    """``value`` of walk key ``key`` checked and converted (a path made absolute), or a
    :class:`SweepError` naming the spec file and ``where`` (e.g. ``"parameters.mu"``)."""
    kind = WALK_KEYS[key]
    number = not isinstance(value, bool) and isinstance(value, (int, float))
    if kind == "int":
        low = 0 if key in ("initiation_steps", "height_harmonics") else 1
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise SweepError(path, where, expected=f"an integer >= {low}", value=value)
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise SweepError(path, where, expected="true or false", value=value)
        return value
    if kind == "vector3":
        ok = isinstance(value, list) and len(value) == 3
        ok = ok and all(not isinstance(v, bool) and isinstance(v, (int, float)) for v in value)
        if not ok or not all(math.isfinite(v) for v in value):
            raise SweepError(path, where, expected="a list of 3 numbers [m]", value=value)
        return [float(v) for v in value]
    if kind == "string":
        if key == "contact":
            if value not in _CONTACTS:
                raise SweepError(path, where, expected=f"one of {', '.join(_CONTACTS)}", value=value)
            return value
        if not isinstance(value, str) or not value.strip():
            raise SweepError(path, where, expected="a file path", value=value)
        return _resolve_file(path, where, value)
    if not number or not math.isfinite(value):
        raise SweepError(path, where, expected="a finite number", value=value)
    x = float(value)
    bounds = {
        "cadence": (0.0, _MAX_CADENCE, "steps per minute in (0, 240]"),
        "payload_kg": (None, _MAX_PAYLOAD, "kilograms in [0, 100]"),
        "wearer_mass_kg": (None, math.inf, "kilograms >= 0"),
        "pendulum_height_m": (None, math.inf, "metres >= 0"),
        "toe_clearance_m": (None, math.inf, "metres >= 0"),
        "first_step_fraction": (0.0, 1.0, "a fraction in (0, 1]"),
        "initiation_shift_m": (None, math.inf, "metres >= 0"),
        "log_rate": (
            0.0,
            _MAX_LOG_RATE,
            "a rate in (0, 1000] Hz in a sweep (10000 Hz / a whole number >= 10)",
        ),
    }
    low, high, expected = bounds.get(key, (0.0, math.inf, "a positive number"))
    if (x <= low if low is not None else x < 0.0) or x > high:
        raise SweepError(path, where, expected=expected, value=value)
    return x


def check_walk_keys(path: Path, fixed: Mapping[str, Any], parameters: Mapping[str, Any]) -> None:
    """The keys' combination: the speed or the cadence and step length, not both; the walk
    ratio only with the speed. Raises :class:`SweepError` naming the key."""

    def where(key: str) -> str:
        return f"{'fixed' if key in fixed else 'parameters'}.{key}"

    given = {**fixed, **parameters}
    if "speed_m_per_s" in given:
        for key in ("cadence", "step_length"):
            if key in given:
                raise SweepError(
                    path, where(key), "the speed sets the cadence and step length; give speed_m_per_s or them"
                )
    elif "walk_ratio" in given:
        raise SweepError(path, where("walk_ratio"), "only used with speed_m_per_s")


# ----------------------------------------------------------------------------- a point
#: WalkParameters' and WalkingPattern's fields -> the sweep key that sets them.
_FIELD_KEYS = {
    "payload_mass": "payload_kg",
    "wearer_mass": "wearer_mass_kg",
    "payload_com": "payload_com_m",
    "payload_known": "payload_known",
    "mu": "mu",
    "translational_stiffness": "interface_stiffness_N_per_m",
    "rotational_stiffness": "interface_rotational_stiffness_Nm_per_rad",
    "pendulum_height": "pendulum_height_m",
    "height_harmonics": "height_harmonics",
    "plant_substeps": "plant_substeps",
    "toe_clearance": "toe_clearance_m",
    "initiation_steps": "initiation_steps",
    "first_step_fraction": "first_step_fraction",
    "initiation_shift": "initiation_shift_m",
    "contact": "contact",
    "log_rate": "log_rate",
    "steps": "steps",
    "cadence": "cadence",
    "step_length": "step_length",
    "speed": "speed_m_per_s",
    "walk_ratio": "walk_ratio",
}


def walk_error_key(message: str, values: Mapping[str, Any]) -> str | None:
    """The sweep key of ``values`` that a :func:`walk_point` error (``WalkParameters.payload_mass:
    ...``) is about, or None when no single key is to blame."""
    head = message.split(":", 1)[0].split(".")[-1]
    if message.startswith("WalkingPattern.at_speed:"):
        head = message.split(":", 2)[1].strip()
    key = _FIELD_KEYS.get(head)
    if key in ("cadence", "step_length") and "speed_m_per_s" in values:
        key = "speed_m_per_s"
    if key is None and message.startswith("WalkParameters:"):  # the walk's size: its steps and pace
        key = (
            "steps"
            if "steps" in values
            else next((k for k in ("speed_m_per_s", "cadence") if k in values), None)
        )
    return key if key in values else None


#: The WalkingPattern fields among :data:`_FIELD_KEYS` (the rest are WalkParameters').
_INITIATION_FIELDS = ("initiation_steps", "first_step_fraction", "initiation_shift")
_PATTERN_FIELDS = ("steps", "cadence", "step_length", "speed", "walk_ratio", *_INITIATION_FIELDS)


def walk_point(values: Mapping[str, Any], controller: str) -> WalkPoint:
    """The walk of a point's ``values`` (fixed and swept keys) under ``controller``, within the
    resource limits (:func:`exo_pin.walk.check_walk_size`).

    Raises:
        ParameterError: a value the walk rejects (:func:`walk_error_key` names its key).
    """
    from ..exceptions import ParameterError
    from ..human import WalkingPattern
    from ..walk import WalkParameters, check_walk_size

    steps = {"steps": values["steps"]} if "steps" in values else {}
    steps.update({f: values[_FIELD_KEYS[f]] for f in _INITIATION_FIELDS if _FIELD_KEYS[f] in values})
    if "speed_m_per_s" in values:
        ratio = {"walk_ratio": values["walk_ratio"]} if "walk_ratio" in values else {}
        pattern = WalkingPattern.at_speed(values["speed_m_per_s"], **ratio, **steps)
    else:
        pace = {k: values[k] for k in ("cadence", "step_length") if k in values}
        pattern = WalkingPattern(**steps, **pace)
    if pattern.cadence > _MAX_CADENCE:
        raise ParameterError(
            f"WalkingPattern.cadence: expected steps per minute in (0, {_MAX_CADENCE:g}], got {pattern.cadence:.4g}"
        )
    fields = {f: values[k] for f, k in _FIELD_KEYS.items() if k in values and f not in _PATTERN_FIELDS}
    if "payload_com" in fields:
        fields["payload_com"] = tuple(fields["payload_com"])
    params = WalkParameters(pattern=pattern, controller=controller, **fields)
    check_walk_size(params)
    return WalkPoint(params, values.get("model.urdf"), values.get("model.hydraulics"))


def walk_identity(point: WalkPoint) -> dict[str, Any]:
    """Every field of the point's resolved parameters (plain data, the pattern's included), as
    strict JSON (:func:`exo_pin.results.jsonable`: an infinite bound such as the phase walk's
    ``unload_tangential`` as null; a resolved field is never None otherwise)."""
    from ..results import jsonable

    return {"task": "walk", "walk": jsonable(asdict(point.parameters))}


def walk_model_files(point: WalkPoint) -> dict[str, Path]:
    """Role -> the model file the walk runs (the packaged ones where the point names none)."""
    from ..provenance import default_model_files

    files = default_model_files()
    if point.urdf is not None:
        files["urdf"] = Path(point.urdf)
    if point.hydraulics is not None:
        files["hydraulics"] = Path(point.hydraulics)
    return files


def walk_run_id(
    point: WalkPoint,
    controller: str,
    params: Mapping[str, Any] | None = None,
    *,
    models: Mapping[str, str] | None = None,
    code: str | None = None,
) -> str:
    """A walk run's id (:func:`exo_pin.provenance.run_identity`): every field of its
    ``WalkParameters``, the ``controller``, the swept ``params``, the model files' digests
    (default: of the files the walk runs, :func:`walk_model_files`) and the code version."""
    from .. import provenance

    models = provenance.model_files_digest(walk_model_files(point)) if models is None else models
    return provenance.run_identity(walk_identity(point), controller, params=params, models=models, code=code)


# ----------------------------------------------------------------------------- a worker's run
_MODELS: dict[tuple, Any] = {}  # (urdf, hydraulics) -> (exo, hydraulics), kept per worker process


def _models(point: WalkPoint):
    key = (point.urdf, point.hydraulics)
    if key not in _MODELS:
        from ..scenarios import ModelSpec

        spec = ModelSpec(
            Path(point.urdf) if point.urdf else None, Path(point.hydraulics) if point.hydraulics else None
        )
        _MODELS.clear()
        _MODELS[key] = spec.build()
    return _MODELS[key]


_FAILED_AT = re.compile(r"\bat t=([0-9.]+(?:[eE][+-]?[0-9]+)?) s\b")


def execute_walk(point: WalkPoint) -> dict[str, Any]:
    """Walk ``point``; the row's status columns and metrics (plain values). Never raises for
    the walk's own failure: a violated invariant is ``error`` with ``failed_at_s`` the
    simulated time it stopped at [s] (the simulator's ``at t=...`` in the error; else the last
    logged sample's), ``simulated_s`` the logged span; any other error (bad input, a bug) is
    ``error`` too, at 0 s."""
    from ..exceptions import SimulationInterrupted
    from ..walk import run_walk

    t0 = time.perf_counter()
    setup = 0.0
    try:
        exo, hydraulics = _models(point)
        setup = time.perf_counter() - t0
        result = run_walk(point.parameters, exo=exo, hydraulics=hydraulics, progress=False)
    except (KeyboardInterrupt, SimulationInterrupted):
        raise
    except Exception as err:  # bad input or a bug: the row says so, the other runs go on
        return {
            "error": one_line(f"{type(err).__name__}: {err}"),
            "failed_at_s": 0.0,
            "simulated_s": 0.0,
            "wall_time_s": time.perf_counter() - t0,
            "setup_time_s": setup,
            "metrics": {},
        }
    m = result.metrics
    simulated = float(m.get("simulated_s", math.nan))
    failed_at = None
    if result.error:  # the failure's time as the simulator reports it, else the last logged sample's
        found = _FAILED_AT.search(result.error)
        failed_at = float(found.group(1)) if found else simulated
    return {
        "error": result.error,
        "failed_at_s": failed_at,
        "simulated_s": simulated,
        "wall_time_s": result.wall_time_s,
        "setup_time_s": setup,
        "metrics": m,
    }


def flatten_walk_metrics(metrics: Mapping[str, Any]) -> dict[str, float]:
    """A walk's metrics.json (:func:`exo_pin.walk.run_walk`) as :data:`WALK_METRIC_COLUMNS`
    (NaN where the walk has none, e.g. a walk that failed before its second sample)."""

    def num(value: Any) -> float:
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            return math.nan
        return float(value)

    out = {c: math.nan for c in WALK_METRIC_COLUMNS}
    for c in WALK_METRIC_COLUMNS:
        if c in metrics:
            out[c] = num(metrics[c])
    for name in ("cuff_force_rms_N", "cuff_force_max_N"):
        for cuff, v in (metrics.get(name) or {}).items():
            out[f"{name}_{cuff}"] = num(v)
    for joint, d in (metrics.get("joint_power") or {}).items():
        out[f"joint_power_mean_abs_W_{joint}"] = num(d.get("mean_abs_W"))
        out[f"joint_power_peak_W_{joint}"] = num(d.get("peak_W"))
    return {c: out[c] for c in WALK_METRIC_COLUMNS}
