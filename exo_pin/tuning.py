"""Choosing gains from a tuning sweep (``sweeps/tune_*.toml``) by one stated criterion.

A tuning sweep runs a grid of gains (``gains.*`` scenario keys, :class:`~exo_pin.scenarios.GainsSpec`)
for one or more controllers, possibly under several plant conditions (e.g. Set 2 without and
with Set 4's damper). :func:`select_gains` reads its rows (``results.csv``) and applies the
criterion the project uses for every controller (:data:`CRITERION`):

1. a *candidate* is one controller with one value of every gain key;
2. it is *admissible* when every one of its runs (one per condition) completed without a
   fault, and so did every run of its *margin neighbour*: the same candidate with the margin
   gain (C1's K_p, FARC's K1) at exactly twice its value (a gain margin of 2), which must be a
   value of the grid (the grids hold each value's double: 10, 15, 20, 30, 40, 60, ...). A
   candidate whose double is not in the grid (e.g. its top) has no neighbour and is not
   admissible;
   a sweep may add a known rule a set must meet besides completing its runs (FARC: K1 below
   its damping-loop bound at the top of a real strap damper's range, 200 N s/m,
   :mod:`exo_pin.control.stability`: a run that completes may still oscillate; C1 in double
   support: no integral action, whose six integrators drift along the closed chain's internal
   load, measured);
3. the chosen candidate is the admissible one with the smallest *score*, taken from its run
   under the scoring condition: the mean tracking RMS of q1..q6 for tracking, the magnitude of
   the back force RMS ``sqrt(rms(Fx)^2 + rms(Fy)^2)`` for interaction;
4. when no candidate is admissible (every set faults somewhere), the *fallback* is the one
   whose runs last longest (the largest of each candidate's shortest simulated time): the
   least bad set, reported as such, never as "chosen".

The result keeps every candidate with its score and why it was or was not admissible, for the
tables of ``docs/tuning.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

from .exceptions import ParameterError

__all__ = ["CRITERION", "Candidate", "TuningResult", "score_of", "select_gains"]

CRITERION = (
    "among the gain sets whose runs complete without a fault under every condition of the sweep, "
    "and whose neighbour with the margin gain at exactly twice its value (a value of the grid) "
    "completes too (a gain margin of 2), and that meet the sweep's stated rule (FARC: K1 below its "
    "damping-loop bound at 200 N s/m; C1 in double support: no drifting integral action), the one "
    "with the smallest score: the mean tracking RMS of q1..q6 (tracking) or the back force RMS "
    "magnitude (interaction) under the scoring condition"
)


class Candidate(NamedTuple):
    """One controller with one value of every gain key.

    Attributes:
        controller: its name. gains: gain key -> value.
        score: its score under the scoring condition (NaN when that run failed or is missing).
        admissible: whether it meets the criterion's conditions.
        reason: why it is not admissible ("" when it is).
        lasted_s: the shortest simulated time of its runs [s] (their duration when none faulted).
    """

    controller: str
    gains: dict[str, float]
    score: float
    admissible: bool
    reason: str
    lasted_s: float = math.nan


class TuningResult(NamedTuple):
    """The outcome of :func:`select_gains` for one controller.

    Attributes:
        controller: its name. margin_key: the gain whose double is the margin neighbour.
        criterion: :data:`CRITERION`.
        chosen: the chosen candidate, or None when none is admissible.
        candidates: every candidate, sorted by score (NaN last).
        fallback: with no admissible candidate, the one whose runs lasted longest (else None).
    """

    controller: str
    margin_key: str
    criterion: str
    chosen: Candidate | None
    candidates: list[Candidate]
    fallback: Candidate | None = None


def _number(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def score_of(row: Mapping[str, str]) -> float:
    """A results.csv row's score: ``tracking_rms_mean_rad`` of a tracking run, else the magnitude
    of ``force_rms_back_Fx`` and ``force_rms_back_Fy`` (NaN for a failed run)."""
    if row.get("status") != "ok":
        return math.nan
    if "force_rms_back_Fx" in row:
        return math.hypot(_number(row["force_rms_back_Fx"]), _number(row["force_rms_back_Fy"]))
    return _number(row.get("tracking_rms_mean_rad", ""))


def select_gains(
    rows: Sequence[Mapping[str, str]],
    *,
    gain_keys: Sequence[str],
    margin_key: str,
    condition_keys: Sequence[str] = (),
    scoring_condition: Mapping[str, float] | None = None,
    rule: Callable[[Mapping[str, float]], str] | None = None,
) -> dict[str, TuningResult]:
    """The chosen gains of every controller of a tuning sweep (module docstring).

    Args:
        rows: the sweep's results.csv rows (``exo_pin.sweep.read_results``), strings.
        gain_keys: the columns that make a candidate (e.g. ``gains.c1_kp``, ``gains.c1_kd``).
        margin_key: one of them, the gain whose double is the margin (its grid should hold
            each value's double; a candidate whose double is missing is not admissible).
        condition_keys: the columns of plant conditions every candidate must pass
            (``interface.damping_translational_Ns_per_m``).
        scoring_condition: the condition values of the run that scores a candidate (default:
            the smallest value of each condition key).
        rule: ``gains -> reason``: a candidate for which it returns a non-empty reason is not
            admissible (a known limit besides completing the runs).

    Returns:
        controller -> :class:`TuningResult`.

    Raises:
        ParameterError: a key that is not a column of the rows.
    """
    if margin_key not in gain_keys:
        raise ParameterError(
            f"select_gains: margin_key {margin_key!r} is not one of the gain keys {list(gain_keys)}"
        )
    for key in (*gain_keys, *condition_keys):
        if rows and key not in rows[0]:
            raise ParameterError(f"select_gains: {key!r} is not a column of the sweep's results")
    conditions = {k: sorted({_number(r[k]) for r in rows}) for k in condition_keys}
    scoring = dict(scoring_condition or {k: v[0] for k, v in conditions.items()})

    def key_of(row) -> tuple:
        return tuple(_number(row[k]) for k in gain_keys)

    runs: dict[tuple, dict[tuple, Mapping[str, str]]] = {}
    for r in rows:
        cond = tuple(_number(r[k]) for k in condition_keys)
        runs.setdefault((r["controller"], key_of(r)), {})[cond] = r
    all_conditions = [tuple(c) for c in _product([conditions[k] for k in condition_keys])]
    scoring_cond = tuple(float(scoring[k]) for k in condition_keys)
    m = list(gain_keys).index(margin_key)

    def passes(ctrl: str, key: tuple) -> str:
        by_cond = runs.get((ctrl, key))
        if by_cond is None:
            return "not run"
        for cond in all_conditions:
            r = by_cond.get(cond)
            if r is None:
                return f"missing run at {dict(zip(condition_keys, cond, strict=True))}"
            if r.get("status") != "ok":
                where = ", ".join(f"{k} = {v:g}" for k, v in zip(condition_keys, cond, strict=True))
                at = _number(r.get("failed_at_s") or "")
                return f"faulted{' with ' + where if where else ''} at {'?' if math.isnan(at) else f'{at:.4g}'} s"
        return ""

    out: dict[str, TuningResult] = {}
    for ctrl in sorted({c for c, _ in runs}):
        grid = {key[m] for c, key in runs if c == ctrl}  # this controller's margin-gain values
        cands = []
        for (c, key), by_cond in runs.items():
            if c != ctrl:
                continue
            gains = dict(zip(gain_keys, key, strict=True))
            scored = by_cond.get(scoring_cond)
            score = score_of(scored) if scored is not None else math.nan
            reason = passes(ctrl, key)
            if not reason and rule is not None:
                reason = rule(gains)
            if not reason:
                double = 2.0 * key[m]
                if double not in grid:
                    reason = f"no margin neighbour at 2x = {double:g} in the grid"
                else:
                    why = passes(ctrl, (*key[:m], double, *key[m + 1 :]))
                    if why:
                        reason = f"its neighbour with {margin_key} = {double:g} {why}"
            lasted = min((_number(r.get("simulated_s", "")) for r in by_cond.values()), default=math.nan)
            cands.append(Candidate(ctrl, gains, score, not reason, reason, lasted))
        cands.sort(key=lambda c: (not math.isfinite(c.score), c.score))
        admissible = [c for c in cands if c.admissible and math.isfinite(c.score)]
        chosen = admissible[0] if admissible else None
        fallback = None
        if chosen is None and cands:
            fallback = max(cands, key=lambda c: c.lasted_s if math.isfinite(c.lasted_s) else -1.0)
        out[ctrl] = TuningResult(ctrl, margin_key, CRITERION, chosen, cands, fallback)
    return out


def _product(lists: Sequence[Sequence[Any]]) -> list[list[Any]]:
    out: list[list[Any]] = [[]]
    for values in lists:
        out = [[*prefix, v] for prefix in out for v in values]
    return out
