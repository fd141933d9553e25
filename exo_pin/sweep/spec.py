"""The sweep spec: a TOML file read and validated into a :class:`SweepSpec` (:func:`load_sweep`).

The layout and the keys a sweep may set are in :mod:`exo_pin.sweep`; every problem raises
:class:`~exo_pin.exceptions.SweepError` (a :class:`~exo_pin.exceptions.FieldError`) on one line
naming the spec file and the key.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..exceptions import ExoPinError, SweepError
from ..io import read_toml
from ..scenarios import (
    SCENARIO_KEYS,
    SCENARIO_TABLES,
    TASK_CONTROLLERS,
    Scenario,
    find_scenario,
    load_scenario,
)
from .walk import WALK_CONTROLLERS, WALK_KEYS, check_walk_keys, check_walk_value

__all__ = ["SUPPORTED_KEYS", "RandomRange", "SweepSpec", "load_sweep"]

_EXCLUDED = {"description", "phase", "task", "paper_set", "controllers", "human.reference"}
#: Dotted key -> kind ("number", "int", "string", "vector3") of the keys a sweep may set.
SUPPORTED_KEYS: dict[str, str] = {
    **{k: v.kind for k, v in SCENARIO_KEYS.items() if k not in _EXCLUDED},
    **{
        f"{t}.{k}": v.kind
        for t, keys in SCENARIO_TABLES.items()
        for k, v in keys.items()
        if f"{t}.{k}" not in _EXCLUDED
    },
}
_SPEC_KEYS = ("scenario", "task", "controllers", "mode", "samples", "seed", "fixed", "parameters")
_MODES = ("grid", "random")
_MIN_LOG_EVERY = 10  # keep the workers' logs small


@dataclass(frozen=True)
class RandomRange:
    """A random parameter: uniform in [low, high], or log-uniform with ``log``."""

    low: float
    high: float
    log: bool = False


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (the layout is in :mod:`exo_pin.sweep`).

    Attributes:
        path: the spec file. scenario: the base scenario (before fixed and swept values);
            None in a walk sweep.
        controllers: the controllers to run at every point.
        mode: "grid" or "random". samples, seed: random mode only (None in grid mode).
        fixed: dotted key -> value set in every run.
        parameters: dotted key -> list of values (grid) or :class:`RandomRange` (random).

    A walk sweep (``task = "walk"``, :mod:`exo_pin.sweep.walk`) has no scenario.
    """

    path: Path
    scenario: Scenario | None
    controllers: tuple[str, ...]
    mode: str
    samples: int | None
    seed: int | None
    fixed: dict[str, Any]
    parameters: dict[str, Any]

    @property
    def task(self) -> str:
        """What each run is: ``"walk"``, or the scenario's task (``"tracking"``, ``"interaction"``)."""
        return "walk" if self.scenario is None else self.scenario.task

    @property
    def phase(self) -> str:
        """The scenario's phase ("" for a walk: it goes through all of them)."""
        return "" if self.scenario is None else self.scenario.phase

    @property
    def name(self) -> str:
        """What is swept: the scenario's name, or ``"walk"``."""
        return "walk" if self.scenario is None else self.scenario.name

    def to_json(self) -> dict[str, Any]:
        params = {
            k: dataclasses.asdict(v) if isinstance(v, RandomRange) else list(v)
            for k, v in self.parameters.items()
        }
        base: dict[str, Any] = {"task": "walk"}
        if self.scenario is not None:
            source = self.scenario.source
            base = {"scenario": self.scenario.name, "scenario_source": str(source) if source else None}
        return {
            "path": str(self.path),
            **base,
            "controllers": list(self.controllers),
            "mode": self.mode,
            "samples": self.samples,
            "seed": self.seed,
            "fixed": dict(self.fixed),
            "parameters": params,
        }


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"payload": {"mass_kg": [..]}}`` -> ``{"payload.mass_kg": [..]}``; a ``{low, high, log}``
    table is a value, not a nesting level."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value and not set(value) <= {"low", "high", "log"}:
            out.update(_flatten(value, f"{dotted}."))
        else:
            out[dotted] = value
    return out


def _check_key(path: Path, section: str, key: str, keys: Mapping[str, str] = SUPPORTED_KEYS) -> str:
    if key not in keys:
        raise SweepError(
            path,
            f"{section}.{key}",
            f"unknown or unsupported key; expected one of: {', '.join(keys)}",
        )
    return keys[key]


def _check_value(path: Path, where: str, key: str, kind: str, value: Any) -> Any:
    """A value of ``kind`` (converted) or a SweepError."""
    number = not isinstance(value, bool) and isinstance(value, (int, float))
    if kind == "number":
        if not number or not math.isfinite(value):
            raise SweepError(path, where, expected="a finite number", value=value)
        return float(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise SweepError(path, where, expected="an integer", value=value)
        if key == "log_every" and value < _MIN_LOG_EVERY:
            raise SweepError(
                path, where, f"expected an integer >= {_MIN_LOG_EVERY} in a sweep, got {value!r}"
            )
        return int(value)
    if kind == "string":
        if not isinstance(value, str):
            raise SweepError(path, where, expected="a string", value=value)
        return value
    if kind == "vector3":
        ok = isinstance(value, list) and len(value) == 3
        ok = ok and all(not isinstance(v, bool) and isinstance(v, (int, float)) for v in value)
        if not ok or not all(math.isfinite(v) for v in value):
            raise SweepError(path, where, expected="a list of 3 numbers", value=value)
        return [float(v) for v in value]
    raise AssertionError(kind)  # pragma: no cover


def _check_range(path: Path, where: str, kind: str, value: Mapping[str, Any]) -> RandomRange:
    if kind != "number":
        raise SweepError(
            path, where, "a random range {low, high} needs a number key; give a list in grid mode"
        )
    for k in ("low", "high"):
        if k not in value:
            raise SweepError(path, f"{where}.{k}", "missing key; expected a finite number")
    low = _check_value(path, f"{where}.low", "", "number", value["low"])
    high = _check_value(path, f"{where}.high", "", "number", value["high"])
    log = value.get("log", False)
    if not isinstance(log, bool):
        raise SweepError(path, f"{where}.log", expected="true or false", value=log)
    if low > high:
        raise SweepError(path, where, f"expected low <= high, got low={low:g} > high={high:g}")
    if log and low <= 0.0:
        raise SweepError(path, where, f"log = true needs low > 0, got low={low:g}")
    return RandomRange(low, high, log)


def _resolve_scenario(path: Path, text: str) -> Path:
    candidate = Path(text)
    if not candidate.is_absolute() and not candidate.is_file() and (path.parent / candidate).is_file():
        return path.parent / candidate
    try:
        return find_scenario(text)
    except ExoPinError as err:
        raise SweepError(path, "scenario", str(err)) from None


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec (:mod:`exo_pin.sweep` has the layout; a walk sweep's
    keys are in :mod:`exo_pin.sweep.walk`).

    Only the spec itself is checked here; :func:`plan_runs` builds (and so validates) every
    run's scenario or walk.

    Raises:
        FileMissingError: no such file. NotAFileError: a folder.
        SweepError: anything wrong in it, on one line.
    """
    path = Path(path)
    doc = read_toml(path, "sweep spec", lambda problem: SweepError(path, "", problem))
    for key in doc:
        if key not in _SPEC_KEYS:
            raise SweepError(path, key, f"unknown key; expected one of: {', '.join(_SPEC_KEYS)}")
    scenario: Scenario | None = None
    if "task" in doc:
        if doc["task"] != "walk":
            raise SweepError(
                path,
                "task",
                'expected "walk" (a sweep of exo-pin walk), or no task and a scenario',
                value=doc["task"],
            )
        if "scenario" in doc:
            raise SweepError(path, "scenario", 'not used with task = "walk"; give one of them')
        keys, allowed, what = WALK_KEYS, WALK_CONTROLLERS, "task 'walk'"
    else:
        if "scenario" not in doc:
            raise SweepError(
                path, "scenario", 'missing key; expected a scenario name or a .toml path (or task = "walk")'
            )
        if not isinstance(doc["scenario"], str) or not doc["scenario"].strip():
            raise SweepError(path, "scenario", expected="a scenario name or path", value=doc["scenario"])
        scen_path = _resolve_scenario(path, doc["scenario"])
        try:
            scenario = load_scenario(scen_path)
        except ExoPinError as err:
            raise SweepError(path, "scenario", str(err)) from None
        keys, allowed, what = SUPPORTED_KEYS, TASK_CONTROLLERS[scenario.task], f"task {scenario.task!r}"

    def check(where: str, key: str, kind: str, value: Any) -> Any:
        if scenario is None:
            return check_walk_value(path, where, key, value)
        return _check_value(path, where, key, kind, value)

    default = list(scenario.controllers) if scenario is not None else [WALK_CONTROLLERS[0]]
    controllers = doc.get("controllers", default)
    if isinstance(controllers, str):
        controllers = [controllers]
    if (
        not isinstance(controllers, list)
        or not controllers
        or not all(isinstance(c, str) for c in controllers)
    ):
        raise SweepError(path, "controllers", expected="a non-empty list of names", value=controllers)
    for c in controllers:
        if c not in allowed:
            expected = f"names for {what}, each one of {', '.join(allowed)}"
            raise SweepError(path, "controllers", f"expected {expected}, got {c!r}")
    if len(set(controllers)) != len(controllers):
        raise SweepError(path, "controllers", f"expected distinct names, got {controllers!r}")

    mode = doc.get("mode", "grid")
    if mode not in _MODES:
        raise SweepError(path, "mode", expected=f"one of {', '.join(_MODES)}", value=mode)
    samples = seed = None
    if mode == "random":
        samples = doc.get("samples")
        if samples is None:
            raise SweepError(path, "samples", "missing key; random mode needs samples = N (an integer >= 1)")
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise SweepError(path, "samples", expected="an integer >= 1", value=samples)
        seed = doc.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SweepError(path, "seed", expected="an integer >= 0", value=seed)
    else:
        for key in ("samples", "seed"):
            if key in doc:
                raise SweepError(path, key, 'only used with mode = "random"')

    fixed: dict[str, Any] = {}
    raw_fixed = doc.get("fixed", {})
    if not isinstance(raw_fixed, dict):
        raise SweepError(path, "fixed", expected="a table of dotted keys", value=raw_fixed)
    for key, value in _flatten(raw_fixed).items():
        kind = _check_key(path, "fixed", key, keys)
        fixed[key] = check(f"fixed.{key}", key, kind, value)

    raw = doc.get("parameters")
    if raw is None:
        raise SweepError(path, "parameters", "missing table; expected [parameters] with dotted scenario keys")
    if not isinstance(raw, dict) or not raw:
        raise SweepError(path, "parameters", expected="a non-empty table of dotted keys", value=raw)
    parameters: dict[str, Any] = {}
    for key, value in _flatten(raw).items():
        kind = _check_key(path, "parameters", key, keys)
        where = f"parameters.{key}"
        if key in fixed:
            raise SweepError(path, where, "also in [fixed]; give it in one place")
        if mode == "grid":
            if not isinstance(value, list):
                raise SweepError(path, where, expected="a non-empty list of values (grid mode)", value=value)
            if not value:
                raise SweepError(
                    path, where, "expected a non-empty list of values (grid mode), got an empty list"
                )
            vals = [check(where, key, kind, v) for v in value]
            if len({json.dumps(v) for v in vals}) != len(vals):
                raise SweepError(path, where, f"expected distinct values, got {value!r}")
            parameters[key] = vals
        else:
            if not isinstance(value, dict):
                expected = "{low = .., high = .., log = false} (random mode)"
                raise SweepError(path, where, expected=expected, value=value)
            parameters[key] = _check_range(path, where, kind, value)
            if scenario is None:  # the walk's bounds hold at both ends
                for end in ("low", "high"):
                    check(f"{where}.{end}", key, kind, getattr(parameters[key], end))
    if scenario is None:
        check_walk_keys(path, fixed, parameters)
    return SweepSpec(path, scenario, tuple(controllers), mode, samples, seed, fixed, parameters)
