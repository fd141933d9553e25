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


def bench_plant(exo: exo_pin.ExoModel, reps: dict, slow_reps: dict) -> dict:
    """One Plant.rk4_step (hydraulics, interface, human attached, KKT forward dynamics) per
    phase, fast path and reference path, next to pinocchio.constraintDynamics on the same state.

    The state is the human's at t = 0 (the paper's Set 1 motion), so that the interface
    forces are realistic, with the chamber pressures holding it (static_initial_state).
    """
    from exo_pin import sim
    from exo_pin.human import HumanMotion
    from exo_pin.hydraulics import HydraulicParameters

    hyd = HydraulicParameters.from_toml()
    u = np.array([0.3, -0.2, 0.1, -0.1, 0.2, -0.3])
    dt = 1e-4
    out = {}
    for name in ("LSP", "DSP"):
        human = HumanMotion.from_paper(exo, name, duration=0.01, dt=dt)
        h0 = human.at(0.0)
        plant = sim.Plant(exo, hyd, human.phase, human=human)
        x = sim.static_initial_state(plant, np.array(h0.q), np.array(h0.v))
        ref = sim.Plant(exo, hyd, human.phase, human=human, contact_targets=plant.contact_targets, fast=False)
        L = plant.layout
        q, v = x[L.q], x[L.v]
        outputs: dict = {}
        plant.derivative(0.0, x, u, outputs)
        tau_full = exo.B_a @ outputs["tau"]
        models, datas, data, prox = _pin_constraint_setup(exo, human.phase)

        def anchor(models=models, datas=datas, data=data, prox=prox, q=q, v=v, tau_full=tau_full):
            pin.constraintDynamics(exo.model, data, q, v, tau_full, models, datas, prox)

        t_step, t_pin = time_pair(lambda plant=plant, x=x: plant.rk4_step(0.001, x, u, dt), anchor, **reps)
        t_out, _ = time_pair(
            lambda plant=plant, x=x, o=outputs: plant.rk4_step(0.001, x, u, dt, o), anchor, **reps
        )
        t_der, _ = time_pair(lambda plant=plant, x=x: plant.derivative(0.001, x, u), anchor, **reps)
        t_ref, _ = time_pair(lambda ref=ref, x=x: ref.rk4_step(0.001, x, u, dt), anchor, **slow_reps)
        t_ref_der, _ = time_pair(lambda ref=ref, x=x: ref.derivative(0.001, x, u), anchor, **slow_reps)
        out[name] = {
            "plant_step": t_step,
            "plant_step_with_outputs": t_out,
            "plant_derivative": t_der,
            "plant_step_reference": t_ref,
            "plant_derivative_reference": t_ref_der,
            "pin_constraint_dynamics": t_pin,
        }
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
    slow_reps = (  # the reference plant step costs about 0.5 ms
        {"repeats": 3, "number": 10, "warmup": 5}
        if args.quick
        else {"repeats": 15, "number": 40, "warmup": 20}
    )

    exo = exo_pin.ExoModel.from_urdf()
    rng = np.random.default_rng(0)
    q = exo.configuration(exo_pin.joints_from_paper([-2.0, 0.5, -0.3, 0.3, -0.5, 2.0]))
    v = rng.uniform(-1, 1, 9)

    t = bench_terms(exo, q, v, reps)
    ph = bench_phases(exo, reps)
    pl = bench_plant(exo, reps, slow_reps)
    rows = [
        ("ExoModel.terms()", t["terms"], t["pinocchio_calls_in_terms"]),
        ("  anchor: its bare Pinocchio calls", t["pinocchio_calls_in_terms"], None),
    ]
    for name in ph["reduced_model"]:
        anchor = ph["pin_constraint_dynamics"][name]
        rows.append((f"reduced_model {name}", ph["reduced_model"][name], anchor))
        rows.append((f"forward_dynamics {name}", ph["forward_dynamics"][name], anchor))
        rows.append((f"  anchor: pinocchio.constraintDynamics {name}", anchor, None))
    for name, f in pl.items():
        anchor = f["pin_constraint_dynamics"]
        rows.append((f"plant step (RK4, human) {name}", f["plant_step"], anchor))
        rows.append((f"  the same, with outputs {name}", f["plant_step_with_outputs"], anchor))
        rows.append((f"  plant derivative {name}", f["plant_derivative"], anchor))
        rows.append((f"  reference path: plant step {name}", f["plant_step_reference"], anchor))
        rows.append((f"  reference path: plant derivative {name}", f["plant_derivative_reference"], anchor))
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
    lsp = pl["LSP"]
    results["plant_step_us"] = lsp["plant_step"].median_us
    results["pin_constraint_dynamics_plant_state_us"] = lsp["pin_constraint_dynamics"].median_us
    results["ratios"]["plant_step_vs_constraint_dynamics"] = (
        lsp["plant_step"].median_us / lsp["pin_constraint_dynamics"].median_us
    )
    results["plant"] = {
        name: {
            **{f"{k}_us": timing.median_us for k, timing in f.items()},
            "step_vs_constraint_dynamics": f["plant_step"].median_us / f["pin_constraint_dynamics"].median_us,
            "speedup_vs_reference": f["plant_step_reference"].median_us / f["plant_step"].median_us,
            "spread": {k: _spread(timing) for k, timing in f.items()},
        }
        for name, f in pl.items()
    }
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    return 0


def _spread(t: Timing) -> dict:
    return {"median_us": t.median_us, "p10_us": t.p10_us, "p90_us": t.p90_us}


if __name__ == "__main__":
    raise SystemExit(main())
