"""The back force an ideal exoskeleton would need on a walk: docs/walk.md, "Why the feet tip:
what an ideal exoskeleton would need".

    PYTHONPATH=. python scripts/walk_balance_need.py --walk-speed 1.0 --steps 20 --payload 20
    PYTHONPATH=. python scripts/walk_balance_need.py --steps 4 --payload 20 --pendulum-height 0.9
    PYTHONPATH=. python scripts/walk_balance_need.py --walk-speed 1.0 --steps 20 --payload 20 \
        --initiation-steps 2 --first-step-fraction 0.5

The exoskeleton (with the pack, ``exo_pin.walk.payload_models``) moves exactly as the wearer
(``WalkingMotion``: q, v and the acceleration by central differences on its grid) and the
wearer stands on its plates (``WearerLoad``, the walk's 75 kg by default). At every sample
(``--every`` control periods) the balancing reference's problem
(``exo_pin.control.balance``) is solved on that motion, with the wearer's phase: the smallest
back-strap force F_x with which the ground points the phase has down carry the floating base's
three rows of the dynamics with every normal force >= the margin and inside the friction cone
(the walk's margins by default; ``--margin 0``: only that the feet do not tip or slide). No
controller, no lag, no bound on F_x: what any controller would have to ask of the strap to
keep this motion on these feet. Prints its RMS and max over the walk and per phase.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from exo_pin.control.balance import BalancingForceReference
from exo_pin.human import WalkingMotion, WalkingPattern
from exo_pin.human.wearer import PlateWrench, WearerLoad, lean_cop_shift
from exo_pin.model import ExoModel
from exo_pin.phases import phase_by_name
from exo_pin.walk import WalkParameters, payload_models


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument(
        "--walk-speed", type=float, default=None, help="m/s (walk ratio); default the walk's pace"
    )
    ap.add_argument("--payload", type=float, default=0.0, help="pack [kg] at the walk's PAYLOAD_COM")
    ap.add_argument("--payload-com", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"))
    ap.add_argument("--wearer-mass", type=float, default=75.0)
    ap.add_argument("--pendulum-height", type=float, default=0.0)
    ap.add_argument(
        "--initiation-steps", type=int, default=0, help="gait initiation: the first N steps shorter"
    )
    ap.add_argument(
        "--first-step-fraction", type=float, default=0.6, help="first step / step length (with N >= 1)"
    )
    ap.add_argument(
        "--initiation-shift",
        type=float,
        default=0.0,
        help="the hip ahead of its pace until the first toe off [m]",
    )
    ap.add_argument(
        "--wearer-lean",
        action="store_true",
        help="the wearer leans to stand the combined centre of mass over its hip (WearerLoad's cop_shift)",
    )
    ap.add_argument("--margin", type=float, default=None, help="normal margin [N] (default the walk's)")
    ap.add_argument(
        "--series",
        type=float,
        nargs=2,
        default=None,
        metavar=("T0", "T1"),
        help="also print the need per sample from T0 to T1 [s], with the exoskeleton's centre of mass x",
    )
    ap.add_argument("--every", type=int, default=20, help="one sample in this many control periods")
    args = ap.parse_args(argv)

    init = {
        "initiation_steps": args.initiation_steps,
        "first_step_fraction": args.first_step_fraction,
        "initiation_shift": args.initiation_shift,
    }
    pattern = (
        WalkingPattern(steps=args.steps, **init)
        if args.walk_speed is None
        else WalkingPattern.at_speed(args.walk_speed, steps=args.steps, **init)
    )
    extra = {} if args.payload_com is None else {"payload_com": tuple(args.payload_com)}
    p = WalkParameters(
        pattern=pattern,
        payload_mass=args.payload,
        wearer_mass=args.wearer_mass,
        pendulum_height=args.pendulum_height,
        **extra,
    )
    settings = replace(p.balance, max_force=1e6)
    if args.margin is not None:
        settings = replace(settings, normal_margin=args.margin, point_contact_margin=args.margin)
    exo = ExoModel.from_urdf()
    model = payload_models(p, exo).plant
    human = WalkingMotion.build(exo, p.pattern, dt=p.dt)
    shift = 0.0
    if args.wearer_lean:  # the combined centre of mass over the hip on average over the walk
        grid = np.linspace(0.0, human.t_end, 400)
        shift = lean_cop_shift(model, np.array([human.at(t).q for t in grid]), p.wearer_mass)
    loads = WearerLoad(human, p.wearer_mass, model, cop_shift=shift) if p.wearer_mass > 0.0 else None
    plate = PlateWrench(model)
    ref = BalancingForceReference(settings)
    ref.reset(model, p.dt)
    times = np.arange(1, int((human.t_end - 2 * p.dt) / p.dt), args.every) * p.dt
    need, names = np.empty(len(times)), []
    for k, t in enumerate(times):
        h0, hp, hm = human.at(t), human.at(t + p.dt), human.at(t - p.dt)
        q, v = np.array(h0.q), np.array(h0.v)
        a = (np.array(hp.v) - np.array(hm.v)) / (2.0 * p.dt)
        phase = phase_by_name(human.phase_name_at(t))
        wrench = plate(q, loads.at(t), phase) if loads is not None else None
        ref.update(q, np.zeros(9), phase, v, a, wrench)
        need[k] = ref.target
        names.append(phase.name)
    if args.series is not None:
        import pinocchio as pin

        data = model.model.createData()
        for k in np.flatnonzero((times >= args.series[0]) & (times <= args.series[1])):
            q = np.array(human.at(times[k]).q)
            com = pin.centerOfMass(model.model, data, q)
            feet = human.feet[min(round(times[k] / human.spacing), human.n_samples - 1)]
            print(
                f"  t {times[k]:.3f} s {names[k]:>4s} F_x {need[k]:7.1f} N  centre of mass x {com[0]:.3f} m, "
                f"soles x (left, right) {feet[0, 0]:.3f} {feet[1, 0]:.3f} m"
            )
    rms = float(np.sqrt(np.mean(need**2)))
    print(
        f"{p.pattern.steps} steps at {p.pattern.speed:.3g} m/s ({p.pattern.cadence:.4g} steps/min x "
        f"{p.pattern.step_length:.3g} m), pack {p.payload_mass:g} kg at {p.payload_com}, wearer "
        f"{p.wearer_mass:g} kg, pendulum height {p.pattern.pendulum_height:g} m (pelvis lowered "
        f"{1e3 * human.pelvis_drop:.1f} mm), margin {settings.normal_margin:g} N, initiation "
        f"{p.pattern.initiation_steps} steps from {p.pattern.first_step_fraction:g} L, shift "
        f"{p.pattern.initiation_shift:g} m, the wearer's centre of pressure {1e3 * shift:.1f} mm forward"
    )
    print(
        f"back F_x needed: RMS {rms:.1f} N, max |F_x| {np.abs(need).max():.1f} N at "
        f"{times[np.argmax(np.abs(need))]:.3f} s ({names[int(np.argmax(np.abs(need)))]}) over {len(times)} samples "
        f"(at zero margin: {ref.relaxed}; infeasible even so: {ref.infeasible})"
    )
    labels = np.array(names)
    for name in sorted(set(names)):
        sel = labels == name
        f = need[sel]
        print(
            f"  {name:>4s}: RMS {np.sqrt(np.mean(f**2)):6.1f} N, max {np.abs(f).max():6.1f} N ({sel.sum()} samples)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
