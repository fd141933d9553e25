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

With ``--actuators`` it also sizes the cylinders and valves for that motion (docs/walk.md,
"What the cylinders and valves would need"): the joint torques of the same solution (the
floating base's rows hold by the reference's own ground forces,
``BalancingForceReference.point_forces``; the six actuated rows give tau, checked against
``crba`` and ``nonLinearEffects``), then per joint ``exo_pin.hydraulics.capacity.cylinder_need``:
the piston force against the stall force, the valve opening that force needs at the piston's
speed, and the chamber pressures of that flow. ``--hydraulics FILE`` sizes another set (a
hydraulics.toml).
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
    ap.add_argument(
        "--actuators",
        action="store_true",
        help="also the cylinder forces and valve openings this motion needs (module docstring)",
    )
    ap.add_argument(
        "--hydraulics", default=None, help="with --actuators: a hydraulics.toml (default the packaged)"
    )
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
    sizing = _Sizing(model, args.hydraulics, len(times)) if args.actuators else None
    for k, t in enumerate(times):
        h0, hp, hm = human.at(t), human.at(t + p.dt), human.at(t - p.dt)
        q, v = np.array(h0.q), np.array(h0.v)
        a = (np.array(hp.v) - np.array(hm.v)) / (2.0 * p.dt)
        phase = phase_by_name(human.phase_name_at(t))
        wrench = plate(q, loads.at(t), phase) if loads is not None else None
        ref.update(q, np.zeros(9), phase, v, a, wrench)
        need[k] = ref.target
        names.append(phase.name)
        if sizing is not None:
            sizing.add(k, q, v, a, ref, wrench)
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
    if sizing is not None:
        sizing.report(times, labels)
    return 0


_JOINTS = ("l_ankle", "l_knee", "l_hip", "r_hip", "r_knee", "r_ankle")


def needed_torques(model, data, q, v, a, ref, wrench) -> tuple[np.ndarray, float]:
    """(tau (6,) [N m], the floating base's residual [N]) of the motion (q, v, a) with the
    balancing reference ``ref``'s last solution: its strap force on ``ref.settings.component``,
    its ground forces at ``ref.point_frames``, and the plates' ``wrench`` (9,) or None."""
    import pinocchio as pin

    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    rhs = pin.rnea(model.model, data, q, v, a).copy()  # M a + C v + G
    pin.computeJointJacobians(model.model, data, q)
    pin.updateFramePlacements(model.model, data)
    F = np.zeros(9) if wrench is None else np.array(wrench, dtype=float)
    F[ref.settings.component] += ref.target  # the strap's need, unfiltered
    hm = [model.frame_id(name) for name in ("back", "l_cuff", "r_cuff")]
    J_hm = np.vstack([pin.getFrameJacobian(model.model, data, f, lwa)[[0, 1, 5], :] for f in hm])
    rhs -= J_hm.T @ F
    for fid, f in zip(ref.point_frames, ref.point_forces, strict=True):
        rhs -= pin.getFrameJacobian(model.model, data, fid, lwa)[:2, :].T @ f
    return rhs[3:].copy(), float(np.abs(rhs[:3]).max())  # B = [0; I]: the actuated rows


class _Sizing:
    """Per sample: the joint torques and what they need of the cylinders and valves."""

    def __init__(self, model, hydraulics, n: int):
        from exo_pin.hydraulics import HydraulicParameters

        self.model, self.data = model, model.model.createData()
        self.params = HydraulicParameters.from_toml(hydraulics)
        self.tau, self.share, self.opening = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
        self.force, self.pressure = np.empty((n, 6)), np.empty((n, 6))
        self.within, self.cavitates = np.empty((n, 6), bool), np.empty((n, 6), bool)
        self.base_residual = 0.0

    def add(self, k, q, v, a, ref, wrench):
        from exo_pin.hydraulics.capacity import cylinder_need

        tau, residual = needed_torques(self.model, self.data, q, v, a, ref, wrench)
        self.base_residual = max(self.base_residual, residual)
        need = cylinder_need(self.params, q[3:], v[3:], tau)
        self.tau[k], self.force[k], self.share[k] = tau, need.piston_force, need.stall_share
        self.opening[k], self.within[k], self.cavitates[k] = need.valve_opening, need.within, need.cavitates
        self.pressure[k] = np.fmax(need.cap_pressure, need.rod_pressure)

    def report(self, times, labels):
        from exo_pin.hydraulics.capacity import stall_forces

        pr = self.params
        push, pull = stall_forces(pr)
        bore = 1e3 * np.sqrt(4.0 * pr.cap_area[0] / np.pi)
        print(
            f"cylinders (bore {bore:.0f} mm, P_s {pr.supply_pressure / 1e6:g} MPa, valve k_q "
            f"{pr.flow_gain[0]:.3g} m^3/(s V sqrt(Pa))): the floating base's rows hold to "
            f"{self.base_residual:.1e} N"
        )
        for j, name in enumerate(_JOINTS):
            o = np.where(np.isfinite(self.opening[:, j]), self.opening[:, j], np.nan)
            worst = int(np.nanargmax(o)) if np.isfinite(o).any() else 0
            print(
                f"  {name:>7s}: |tau| max {np.abs(self.tau[:, j]).max():6.1f} N m, piston force "
                f"[{self.force[:, j].min():6.0f}, {self.force[:, j].max():6.0f}] N (stall -{pull[j]:.0f}, "
                f"{push[j]:.0f}: max {100 * self.share[:, j].max():5.1f} %), valve opening max "
                f"{100 * np.nanmax(o):5.1f} % at {times[worst]:.3f} s ({labels[worst]}), chamber max "
                f"{np.nanmax(self.pressure[:, j]) / 1e6:5.2f} MPa; beyond the actuator in "
                f"{100 * np.mean(~self.within[:, j]):.1f} % of the samples (cavitating in "
                f"{100 * np.mean(self.cavitates[:, j]):.1f} %)"
            )


if __name__ == "__main__":
    raise SystemExit(main())
