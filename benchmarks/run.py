"""exo_pin benchmark suite: ``python benchmarks/run.py [--json FILE] [--quick]``.

Each figure is a median per call with its 10-90 % spread, after warm-up, next to an anchor
timed in the same run (the bare Pinocchio calls, ``pinocchio.constraintDynamics``), so the
ratios mean something on a shared, noisy machine.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import Timing, time_pair

import exo_pin
from exo_pin import constrained as K
from exo_pin import phases as P
from exo_pin.model import REQUIRED_FRAMES


def bench_terms(exo: exo_pin.ExoModel, q: np.ndarray, v: np.ndarray, reps: dict) -> dict:
    """ExoModel.terms() against the bare Pinocchio calls it makes, same state, same run."""
    model, data = exo.model, exo.model.createData()
    ids = [exo.frame_id(n) for n in REQUIRED_FRAMES]
    zero = np.zeros(9)
    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def bare():
        pin.forwardKinematics(model, data, q, v, zero)
        for fid in ids:
            pin.getFrameClassicalAcceleration(model, data, fid, LWA)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        for fid in ids:
            pin.getFrameJacobian(model, data, fid, LWA)
        pin.crba(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, v)
        pin.computeGeneralizedGravity(model, data, q)
        pin.nonLinearEffects(model, data, q, v)

    t_terms, t_bare = time_pair(lambda: exo.terms(q, v), bare, **reps)
    return {"terms": t_terms, "pinocchio_calls_in_terms": t_bare}


def _pin_constraint_setup(exo, phase):
    models = []
    for c in phase.contacts:
        f = exo.model.frames[exo.frame_id(c.frame)]
        ct = pin.ContactType.CONTACT_6D if 5 in c.rows else pin.ContactType.CONTACT_3D
        models.append(
            pin.RigidConstraintModel(ct, exo.model, f.parentJoint, f.placement, pin.LOCAL_WORLD_ALIGNED)
        )
    datas = [cm.createData() for cm in models]
    data = exo.model.createData()
    pin.initConstraintDynamics(exo.model, data, models, datas)
    return models, datas, data, pin.ProximalSettings(1e-12, 1e-10, 50)


def bench_phases(exo: exo_pin.ExoModel, reps: dict) -> dict:
    """reduced_model and forward_dynamics per phase, next to pinocchio.constraintDynamics (same state)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from phase_states import consistent_state

    rng = np.random.default_rng(1)
    out = {"reduced_model": {}, "forward_dynamics": {}, "pin_constraint_dynamics": {}}
    for phase in P.ALL_PHASES:
        q, v, _ = consistent_state(exo, phase, rng)
        tau = rng.normal(scale=20, size=6)
        tau_full = exo.B_a @ tau
        models, datas, data, prox = _pin_constraint_setup(exo, phase)

        def anchor(models=models, datas=datas, data=data, prox=prox, q=q, v=v, tau_full=tau_full):
            pin.constraintDynamics(exo.model, data, q, v, tau_full, models, datas, prox)

        t_red, t_pin = time_pair(
            lambda phase=phase, q=q, v=v: K.reduced_model(exo, phase, q, v), anchor, **reps
        )
        t_fd, _ = time_pair(
            lambda phase=phase, q=q, v=v, tau=tau: K.forward_dynamics(exo, phase, q, v, tau), anchor, **reps
        )
        out["reduced_model"][phase.name] = t_red
        out["forward_dynamics"][phase.name] = t_fd
        out["pin_constraint_dynamics"][phase.name] = t_pin
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the figures to this JSON file")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (smoke run)")
    args = parser.parse_args(argv)
    reps = (
        {"repeats": 5, "number": 50, "warmup": 20}
        if args.quick
        else {"repeats": 30, "number": 200, "warmup": 200}
    )

    exo = exo_pin.ExoModel.from_urdf()
    rng = np.random.default_rng(0)
    q = exo.configuration(exo_pin.joints_from_paper([-2.0, 0.5, -0.3, 0.3, -0.5, 2.0]))
    v = rng.uniform(-1, 1, 9)

    t = bench_terms(exo, q, v, reps)
    ph = bench_phases(exo, reps)
    rows = [
        ("ExoModel.terms()", t["terms"], t["pinocchio_calls_in_terms"]),
        ("  anchor: its bare Pinocchio calls", t["pinocchio_calls_in_terms"], None),
    ]
    for name in ph["reduced_model"]:
        anchor = ph["pin_constraint_dynamics"][name]
        rows.append((f"reduced_model {name}", ph["reduced_model"][name], anchor))
        rows.append((f"forward_dynamics {name}", ph["forward_dynamics"][name], anchor))
        rows.append((f"  anchor: pinocchio.constraintDynamics {name}", anchor, None))
    print(f"{'figure':<44} {'median per call':>16}  {'[p10 .. p90]':<20} ratio")
    for name, timing, anchor in rows:
        ratio = f"{timing.median_us / anchor.median_us:5.2f}x" if anchor else ""
        print(f"{name:<44} {timing!s:<38} {ratio}")
    results = {
        "terms_us": t["terms"].median_us,
        "pinocchio_calls_in_terms_us": t["pinocchio_calls_in_terms"].median_us,
        "ratios": {
            "terms_vs_pinocchio_calls": t["terms"].median_us / t["pinocchio_calls_in_terms"].median_us
        },
        "spread": {k: _spread(v) for k, v in t.items()},
    }
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    return 0


def _spread(t: Timing) -> dict:
    return {"median_us": t.median_us, "p10_us": t.p10_us, "p90_us": t.p90_us}


if __name__ == "__main__":
    raise SystemExit(main())
