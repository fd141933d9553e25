"""The runs of a sweep: every point of the spec (grid or random) times every controller, each
with its id (:func:`run_id`, from the run's contents) and its scenario built, so validated, up
front (:func:`plan_runs`). The runs are counted first (:func:`count_runs`), so an enormous grid
is refused at once instead of being planned.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .. import limits, provenance
from ..exceptions import SweepError
from ..scenarios import Scenario, ScenarioError, scenario_from_dict
from .spec import SweepSpec
from .walk import WalkPoint, walk_error_key, walk_model_files, walk_point, walk_run_id

__all__ = ["SweepRun", "count_runs", "plan_runs", "run_id"]


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: its id, controller, swept values and the scenario they give (a
    walk sweep: ``scenario`` None and ``walk`` the :class:`~exo_pin.sweep.walk.WalkPoint`)."""

    run_id: str
    controller: str
    params: dict[str, Any]
    scenario: Scenario | None
    index: int = 0
    walk: WalkPoint | None = None

    @property
    def task(self) -> str:
        """``"walk"`` or the scenario's task."""
        return "walk" if self.scenario is None else self.scenario.task


def run_id(
    scenario: Scenario,
    controller: str,
    params: Mapping[str, Any] | None = None,
    *,
    models: Mapping[str, str] | None = None,
    code: str | None = None,
) -> str:
    """A run's id: 12 hex digits of the SHA-256 of what it depends on
    (:func:`exo_pin.provenance.run_identity`): every value of the resolved ``scenario``, the
    ``controller``, the swept ``params``, the model files' digests (default: the packaged URDF
    and hydraulics.toml) and the code version. An edited scenario, model file or code gives
    another id, so a resumed sweep runs it again."""
    return provenance.run_identity(
        scenario.to_toml_dict(), controller, params=params, models=models, code=code
    )


def count_runs(spec: SweepSpec) -> int:
    """The sweep's number of runs, without planning them: points (the grid's combinations, or
    ``samples``) times controllers."""
    if spec.mode == "grid":
        points = math.prod(len(values) for values in spec.parameters.values())
    else:
        points = int(spec.samples or 0)
    return points * len(spec.controllers)


def _check_count(spec: SweepSpec, max_runs: int | None) -> None:
    """Refuse a sweep of more runs than ``max_runs`` (default :data:`exo_pin.limits.MAX_SWEEP_RUNS`)."""
    n = count_runs(spec)
    allowed = limits.MAX_SWEEP_RUNS if max_runs is None else int(max_runs)
    if spec.mode == "grid":
        sizes = " x ".join(str(len(v)) for v in spec.parameters.values())
        key, how = "parameters", f"a grid of {sizes} points"
    else:
        key, how = "samples", f"{spec.samples} samples"
    if n > limits.HARD_MAX_SWEEP_RUNS:
        raise SweepError(
            spec.path,
            key,
            f"{how} x {len(spec.controllers)} controller(s) = {n} runs, over exo_pin's limit of "
            f"{limits.HARD_MAX_SWEEP_RUNS} runs per sweep; split it into smaller sweeps",
        )
    if n > allowed:
        raise SweepError(
            spec.path,
            key,
            f"{how} x {len(spec.controllers)} controller(s) = {n} runs, over the limit of {allowed}; "
            f"pass --max-runs {n} to run them all",
        )


def _points(spec: SweepSpec) -> list[dict[str, Any]]:
    """The swept values of every point: the grid's combinations, or the random draws."""
    keys = list(spec.parameters)
    if spec.mode == "grid":
        return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*spec.parameters.values())]
    import numpy as np

    rng = np.random.default_rng(spec.seed)
    columns = {}
    for key, r in spec.parameters.items():
        if r.log:
            columns[key] = np.exp(rng.uniform(math.log(r.low), math.log(r.high), spec.samples))
        else:
            columns[key] = rng.uniform(r.low, r.high, spec.samples)
    return [{k: float(columns[k][i]) for k in keys} for i in range(spec.samples or 0)]


def _scenario_at(spec: SweepSpec, values: Mapping[str, Any]) -> Scenario:
    """The base scenario with the fixed and swept ``values`` set (payload.mass_kg = 0: no payload)."""
    doc = spec.scenario.to_toml_dict()
    doc["controllers"] = list(spec.controllers)
    no_payload = values.get("payload.mass_kg") == 0.0
    for key, value in values.items():
        table, _, sub = key.rpartition(".")
        if table:
            doc.setdefault(table, {})[sub] = value
        else:
            doc[key] = value
    if no_payload:
        doc.pop("payload", None)
    return scenario_from_dict(doc, name=spec.scenario.name, source=spec.scenario.source)


def plan_runs(
    spec: SweepSpec,
    *,
    max_runs: int | None = None,
    models: Mapping[str, str] | None = None,
    code: str | None = None,
) -> list[SweepRun]:
    """Every run of the sweep, each point's scenario built (validated) up front.

    Args:
        spec: the sweep. max_runs: the most runs allowed (default
            :data:`exo_pin.limits.MAX_SWEEP_RUNS`; never above ``HARD_MAX_SWEEP_RUNS``).
        models, code: the model files' digests and the code version of the ids (default: the
            contents of the files each run reads -- its scenario's ``[model]`` files or the
            walk's, else the packaged ones -- and this code), see :func:`run_id`.
    Raises:
        SweepError: more runs than allowed (counted before anything is planned), or a point
            the scenario rejects, naming the spec file, the key and the values.
    """
    _check_count(spec, max_runs)
    code = provenance.code_version() if code is None else code
    if spec.scenario is None:
        return _plan_walks(spec, models, code)
    digests: dict[tuple, Mapping[str, str]] = {}
    runs: list[SweepRun] = []
    for point in _points(spec):
        values = {**spec.fixed, **point}
        try:
            scenario = _scenario_at(spec, values)
        except ScenarioError as err:
            section = "fixed" if err.key in spec.fixed else "parameters"  # a key is in one of them
            problem = err.problem if err.key else str(err)
            shown = ", ".join(f"{k}={v!r}" for k, v in point.items())
            raise SweepError(
                spec.path, f"{section}.{err.key}" if err.key else section, f"at {shown}: {problem}"
            ) from None
        digest = models if models is not None else _digest(_scenario_model_files(scenario), digests)
        for controller in spec.controllers:
            rid = run_id(scenario, controller, point, models=digest, code=code)
            runs.append(SweepRun(rid, controller, dict(point), scenario, len(runs)))
    return _distinct(spec, runs)


def _scenario_model_files(scenario: Scenario) -> dict:
    """Role -> the model file a scenario runs: its ``[model]`` files, else the packaged ones."""
    files = provenance.default_model_files()
    for role in ("urdf", "hydraulics"):
        if getattr(scenario.model, role) is not None:
            files[role] = getattr(scenario.model, role)
    return files


def _digest(files: Mapping[str, Any], cache: dict[tuple, Mapping[str, str]]) -> Mapping[str, str]:
    """The files' digests (:func:`exo_pin.provenance.model_files_digest`), each set hashed once."""
    key = tuple(sorted((k, str(v)) for k, v in files.items()))
    if key not in cache:
        cache[key] = provenance.model_files_digest(dict(key))
    return cache[key]


def _distinct(spec: SweepSpec, runs: list[SweepRun]) -> list[SweepRun]:
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):  # random draws that coincide (impossible for floats in practice)
        raise SweepError(spec.path, "parameters", "two runs have the same values; use distinct values")
    return runs


def _plan_walks(spec: SweepSpec, models: Mapping[str, str] | None, code: str) -> list[SweepRun]:
    """The runs of a walk sweep (:mod:`exo_pin.sweep.walk`), each point's walk built up front;
    the model files hashed once per distinct pair."""
    from ..exceptions import ParameterError

    digests: dict[tuple, Mapping[str, str]] = {}
    runs: list[SweepRun] = []
    for point in _points(spec):
        values = {**spec.fixed, **point}
        shown = ", ".join(f"{k}={v!r}" for k, v in point.items())
        for controller in spec.controllers:
            try:
                walk = walk_point(values, controller)
            except ParameterError as err:
                key = walk_error_key(str(err), values)
                where = (
                    "parameters" if key is None else f"{'fixed' if key in spec.fixed else 'parameters'}.{key}"
                )
                raise SweepError(spec.path, where, f"at {shown}: {err}") from None
            digest = models if models is not None else _digest(walk_model_files(walk), digests)
            rid = walk_run_id(walk, controller, point, models=digest, code=code)
            runs.append(SweepRun(rid, controller, dict(point), None, len(runs), walk))
    return _distinct(spec, runs)
