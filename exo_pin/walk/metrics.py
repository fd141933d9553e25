"""What a walk's log says: its contact feasibility and the walk's summary metrics
(see :mod:`exo_pin.walk`)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .. import constrained
from ..contact import OPEN, SLIDE, STICK
from ..human import WalkingMotion
from ..model import ExoModel
from ..phases import phase_by_name

__all__ = [
    "DRIFT_SIGNALS",
    "contact_geometry",
    "contact_metrics",
    "drift_metrics",
    "feasibility",
    "feasibility_unilateral",
    "walk_metrics",
]

_SINGLE_SUPPORT = ("LSP", "RSP")


def feasibility(exo: ExoModel, log, mu: float) -> dict:
    """The contact feasibility report (:func:`exo_pin.constrained.contact_feasibility`) at every
    logged sample with a foot on the ground.

    Returns ``min_normal_force`` [N] (n,) (inf with no contact), the per-sample conditions
    ``normal_ok`` (every normal force >= 0), ``friction_ok`` and ``cop_ok`` (n,) bool (True
    where they cannot be checked: no contact, or a contact already pulling), and the first
    five violations of any kind as text.
    """
    n = log.n
    q, v, tau, F = log["q"], log["v"], log["tau"], log["F_hm"]
    phases = log["phase"]
    normal = np.full(n, math.inf)
    ok = {kind: np.ones(n, dtype=bool) for kind in ("normal", "friction", "cop")}
    first: list[str] = []
    cache = {}
    for k in range(n):
        name = log.phase_names[int(phases[k])]
        phase = cache.get(name) or cache.setdefault(name, phase_by_name(name))
        if not phase.contacts:
            continue
        fd = constrained.forward_dynamics(exo, phase, q[k], v[k], tau[k], F[k])
        rep = constrained.contact_feasibility(exo, phase, q[k], fd, mu=mu)
        normal[k] = rep.min_normal_force
        if rep.violations:
            ok["normal"][k] = all(c.ok_normal for c in rep.contacts)
            ok["friction"][k] = all(c.ok_friction or not c.ok_normal for c in rep.contacts)
            ok["cop"][k] = all(c.ok_cop or not c.ok_normal for c in rep.contacts)
            if len(first) < 5:
                first.append(f"t={log['t'][k]:.4f} s {name}: " + "; ".join(rep.violations))
    return {
        "min_normal_force": normal,
        "normal_ok": ok["normal"],
        "friction_ok": ok["friction"],
        "cop_ok": ok["cop"],
        "first": first,
    }


def contact_geometry(exo: ExoModel, log) -> np.ndarray:
    """Per sample, the (x, y) [m] of l_sole, l_heel, l_toe, r_sole, r_heel, r_toe, (n, 6, 2)."""
    names = ("l_sole", "l_heel", "l_toe", "r_sole", "r_heel", "r_toe")
    ids = exo.frame_ids(names)
    model, data = exo.model, exo.data
    out = np.empty((log.n, 6, 2))
    for k, qk in enumerate(log["q"]):
        pin.forwardKinematics(model, data, qk)
        for j, fid in enumerate(ids):
            out[k, j] = pin.updateFramePlacement(model, data, fid).translation[:2]
    return out


def feasibility_unilateral(geometry: np.ndarray, log, mu: float) -> dict:
    """The contact conditions at every logged sample from the plant's own ground wrenches
    (``F_L``, ``F_R``: the total on each foot at its sole) and its contact state: a foot with a
    point on the ground has F_n >= 0, |F_t| <= mu F_n, and its centre of pressure — where the
    resultant crosses the ground, ``x = s_x + (T_z - s_y F_x) / F_y`` for the wrench at the sole
    s — between its touching points (within 1e-9 N and 1e-9 m: the plant holds them by
    construction, this checks it from the log). Same keys as :func:`feasibility`.
    ``geometry``: :func:`contact_geometry`."""
    n = log.n
    modes = log["contact_state"]
    normal = np.full(n, math.inf)
    ok = {kind: np.ones(n, dtype=bool) for kind in ("normal", "friction", "cop")}
    first: list[str] = []
    tol = 1e-9
    for k, (name, F) in enumerate((("left", log["F_L"]), ("right", log["F_R"]))):
        heel_on, toe_on = modes[:, 2 * k] != OPEN, modes[:, 2 * k + 1] != OPEN
        touching = heel_on | toe_on
        Fx, Fn, Tz = F[:, 0], F[:, 1], F[:, 2]
        normal = np.where(touching, np.minimum(normal, Fn), normal)
        sole, heel, toe = geometry[:, 3 * k], geometry[:, 3 * k + 1], geometry[:, 3 * k + 2]
        safe = np.where(Fn > tol, Fn, 1.0)
        cop = sole[:, 0] + (Tz - sole[:, 1] * Fx) / safe
        lo = np.where(heel_on, heel[:, 0], toe[:, 0])
        hi = np.where(toe_on, toe[:, 0], heel[:, 0])
        bad_n = touching & (Fn < -tol)
        bad_f = touching & (np.abs(Fx) > mu * Fn + tol * (1.0 + np.abs(Fn)))
        bad_c = touching & (Fn > tol) & ((cop < lo - tol) | (cop > hi + tol))
        for kind, bad in (("normal", bad_n), ("friction", bad_f), ("cop", bad_c)):
            ok[kind] &= ~bad
            for j in np.flatnonzero(bad)[: max(0, 5 - len(first))]:
                first.append(f"t={log['t'][j]:.4f} s {name} foot: {kind} (F={F[j].round(3).tolist()})")
    return {"min_normal_force": normal, "normal_ok": ok["normal"], "friction_ok": ok["friction"],
            "cop_ok": ok["cop"], "first": first}  # fmt: skip


def contact_metrics(geometry: np.ndarray, log, human: WalkingMotion) -> dict:
    """What the unilateral contact did over the walk, from the log.

    Returns ``contact_samples`` (per foot with a point on the ground: samples sticking flat,
    sliding, tipped onto the heel or the toe alone), ``slip_per_stance_m`` (per foot, for each
    stance — a run of samples with a point down — the distance its sliding points slid [m]),
    ``slip_max_m`` [m], and ``unplanned_liftoffs`` (a point of the exoskeleton's that left the
    ground while the wearer's same point was down). ``geometry``: :func:`contact_geometry`.
    """
    modes = log["contact_state"]
    pos = geometry[:, [1, 2, 4, 5], 0]  # the points' x: l_heel, l_toe, r_heel, r_toe
    counts, slips = {}, {}
    for k, name in enumerate(("left", "right")):
        heel, toe = modes[:, 2 * k], modes[:, 2 * k + 1]
        down = (heel != OPEN) | (toe != OPEN)
        sliding = (heel == SLIDE) | (toe == SLIDE)
        counts[name] = {
            "stick_flat": int(((heel == STICK) & (toe == STICK)).sum()),
            "slide": int(sliding.sum()),
            "tipped_heel": int(((heel != OPEN) & (toe == OPEN)).sum()),
            "tipped_toe": int(((heel == OPEN) & (toe != OPEN)).sum()),
            "samples_down": int(down.sum()),
        }
        # a sample's slip: the largest displacement of a point that slides over it (a point in
        # the air moves too when the foot turns about the other: that is not slip)
        step = np.abs(np.diff(pos[:, 2 * k : 2 * k + 2], axis=0)) if log.n > 1 else np.zeros((0, 2))
        slid = np.stack([heel == SLIDE, toe == SLIDE], axis=1)[:-1] if log.n > 1 else np.zeros((0, 2), bool)
        moved = np.where(slid, step, 0.0).max(axis=1) if log.n > 1 else np.zeros(0)
        per = []
        edges = np.diff(np.concatenate(([0], down.astype(np.int8), [0])))
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            per.append(float(moved[a : max(a, b - 1)].sum()))
        slips[name] = per
    liftoffs = 0
    wearer = np.array([human.foot_switches(float(t)) for t in log["t"]]) if log.n else np.zeros((0, 4), bool)
    for j in range(4):
        left_ground = (modes[:-1, j] != OPEN) & (modes[1:, j] == OPEN)
        liftoffs += int((left_ground & wearer[1:, j]).sum())
    every = [x for per in slips.values() for x in per]
    return {
        "contact_samples": counts,
        "slip_per_stance_m": slips,
        "slip_max_m": max(every, default=0.0),
        "unplanned_liftoffs": liftoffs,
    }


def walk_metrics(log, transitions, feasibility: dict, human: WalkingMotion) -> dict:
    """The walk's summary: steps completed, phase sequence, back force RMS / max, feasibility.

    Returns a JSON-ready dict with ``steps_completed`` (int), ``phase_sequence`` ([str]),
    ``force_rms`` / ``force_max`` (``{"back": [Fx, Fy, Tz]}`` and the cuffs) [N, N, N m],
    ``min_normal_force_N`` [N], ``feasibility_violations`` (samples where a foot on the ground
    has a negative normal force: the ground would have to pull), ``friction_violations``
    (samples where a pushing contact's friction ratio exceeds mu), ``cop_violations`` (samples
    where a pushing flat foot's centre of pressure is outside the foot; the plant is the
    exoskeleton alone, without the wearer's weight, so this one is not held: docs/walk.md),
    ``feasibility_first_violations`` (the first five of any kind), ``constraint_residual_max``
    [m, rad].
    """
    sequence = [log.meta.get("initial_phase", "LSP")] + [name for _, name in transitions]
    # a step: a double support, then the next single support (a standing start: its first)
    steps, double = 0, sequence[0] == "DSP"
    for name in sequence[1:]:
        if name == "DSP":
            double = True
        elif name in _SINGLE_SUPPORT and double:
            steps, double = steps + 1, False
    F = log["F_hm"]
    rms = np.sqrt(np.mean(F**2, axis=0)) if log.n else np.full(9, np.nan)
    peak = np.max(np.abs(F), axis=0) if log.n else np.full(9, np.nan)
    normal = feasibility["min_normal_force"]
    on_ground = np.isfinite(normal)
    human_sequence = [name for _, name in human.schedule()]
    return {
        "steps_completed": int(steps),
        "phase_sequence": sequence,
        "human_phase_sequence": human_sequence,
        "transitions_s": [[round(t, 6), name] for t, name in transitions],
        "force_rms": {f: rms[3 * k : 3 * k + 3].tolist() for k, f in enumerate(("back", "l_cuff", "r_cuff"))},
        "force_max": {
            f: peak[3 * k : 3 * k + 3].tolist() for k, f in enumerate(("back", "l_cuff", "r_cuff"))
        },
        "min_normal_force_N": float(normal[on_ground].min()) if on_ground.any() else math.nan,
        "feasibility_violations": int((~feasibility["normal_ok"]).sum()),
        "friction_violations": int((~feasibility["friction_ok"]).sum()),
        "cop_violations": int((~feasibility["cop_ok"]).sum()),
        "samples_on_ground": int(on_ground.sum()),
        "feasibility_first_violations": list(feasibility["first"]),
        "constraint_residual_max": float(np.nanmax(log["constraint_residual"])) if log.n else 0.0,
    }


#: The controller states :func:`drift_metrics` follows: (log signal, name in the metrics).
DRIFT_SIGNALS = (("force_integral", "force_integral"), ("x_m", "adapted_pose_gap"))


def drift_metrics(log) -> dict:
    """Whether a controller state grows with the walk's length: for FARC's force integral
    ``x1 = int F_hm dt`` (``force_integral`` [N s, N s, N m s]) and the gap between its adapted
    pose and the wearer's (``x_m - x_h`` [m, m, rad]), the largest magnitude of any component
    over the first and over the last quarter of the log, ``{"force_integral": [first, last],
    "adapted_pose_gap": [first, last]}``; a drift shows as last >> first. Signals the log
    does not hold are left out (a controller without FARC); ``{}`` below 8 samples."""
    out: dict = {}
    n = log.n
    if n < 8:
        return out
    quarter = n // 4
    for signal, name in DRIFT_SIGNALS:
        if signal not in log.signals:
            continue
        x = np.asarray(log[signal], dtype=float)
        if signal == "x_m":
            if "x_h" not in log.signals:
                continue
            x = x - np.asarray(log["x_h"], dtype=float)
        size = np.abs(x).reshape(n, -1).max(axis=1)
        out[name] = [float(size[:quarter].max()), float(size[-quarter:].max())]
    return out
