"""The compiled backend of :class:`exo_pin.plant.Plant` (``Plant(backend="compiled")``).

What it runs, chosen when the plant is built:

- on a robot with a planar tree (the exoskeleton): a whole RK4 step in one compiled call on
  the planar rigid-body kernel (:func:`exo_pin._kernels.plant.planar_rk4`), and the
  simulator's step — RK4, invariants, constraint residual, the next interface wrench — in one
  (:func:`exo_pin._kernels.plant.planar_sim_step`);
- on a robot the planar kernel refuses (``planar_tree`` is None): one compiled stage per
  evaluation on Pinocchio's arrays (:mod:`exo_pin._kernels.pinocchio_stage`).

A human whose motion lives on a time grid (``poses``, ``velocities`` (n, 9) and
``inv_spacing``: :class:`exo_pin.human.GridMotion`) is sampled inside the kernels; any other
human (an object with ``at(t)``) is sampled in Python before each compiled call.

What it refuses, at construction and when the plant's phase changes (a ParameterError naming
what to use instead): a robot without nq = nv = 9 and six actuators, an interface other than
:class:`~exo_pin.interface.InterfaceParameters`, a phase with more than two contacts.

A kernel that cannot finish an evaluation (a non-finite value, a singular KKT system, a time
outside the human's grid, a malformed argument) returns None here; the plant then evaluates
the same thing on its reference path, which raises the documented error with its context
(or, for a non-finite state, returns it for the simulator's invariant check to report).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .. import constrained
from ..exceptions import ParameterError
from ..interface import InterfaceParameters, interaction_frame_ids
from . import pinocchio_stage as _kps
from . import plant as _kp
from .human import human_grid

__all__ = ["CompiledPlant", "StepOutcome"]

_F64 = np.dtype(np.float64)
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_fk = pin.forwardKinematics
_classical_acc = pin.getFrameClassicalAcceleration
_placement = pin.updateFramePlacement
_jacobians = pin.computeJointJacobians  # without q: reuses the placements of forwardKinematics
_frame_jacobian = pin.getFrameJacobian
_crba = pin.crba
_nle = pin.nonLinearEffects


class StepOutcome(NamedTuple):
    """One plant step as the simulator needs it (:meth:`exo_pin.plant.Plant.advance`).

    Attributes:
        x: the state after the step, shape (n,).
        F_next: the interface wrench [N, N m] (9,) at (t_next, x), or None when not computed.
        finite: every entry of x is finite.
        P_min, P_max: the smallest and largest chamber pressure in x [Pa].
        position_residual: max |contact pose error| [m, rad] at x.
        velocity_residual: max |J_c v| [m/s, rad/s] at x.
    """

    x: np.ndarray
    F_next: np.ndarray | None
    finite: bool
    P_min: float
    P_max: float
    position_residual: float
    velocity_residual: float


def _is_vec9(a) -> bool:
    return type(a) is np.ndarray and a.shape == (9,) and a.dtype == _F64


def refusal(plant) -> str | None:
    """Why the compiled backend cannot take ``plant`` (None when it can)."""
    exo, layout = plant.exo, plant.layout
    if not (exo.planar and exo.model.nq == 9 and exo.model.nv == 9 and exo.B_a.shape == (9, 6)):
        return "it takes the planar exoskeleton's layout (nq = nv = 9, six actuated joints)"
    if layout.size != 30 + (12 if layout.valve_dynamics else 0) + (12 if layout.cavitation else 0):
        return f"the state layout {layout} is not the exoskeleton's"
    if plant.human is not None and not isinstance(plant.interface, InterfaceParameters):
        return f"the interface must be InterfaceParameters, got {type(plant.interface).__name__}"
    return None


class CompiledPlant:
    """The compiled evaluation of a plant's right-hand side, RK4 step and simulator step.

    Built by :class:`exo_pin.plant.Plant` (never by hand); reads the plant's public attributes
    (robot, hydraulics, phase, human, interface, contact targets) and rebuilds its packed
    arrays when one of them is replaced. Every method returns None where the kernel could not
    finish (see the module docstring).

    Raises:
        ParameterError: the plant (or its current phase) is one the kernels cannot take.
    """

    def __init__(self, plant):
        reason = refusal(plant)
        if reason is not None:
            raise ParameterError(f"Plant(backend='compiled'): {reason}; use backend='reference'")
        self.plant = plant
        self._cache: dict = {}
        self.zero_F = np.zeros(9)
        self._cuffs = None
        if plant.foot_loads is not None:
            from ..human.wearer import cuff_offsets

            if plant.human is None:
                raise ParameterError("Plant: foot_loads need a human (the wearer's motion)")
            self._cuffs = cuff_offsets(plant.exo)
        self.ensure()

    # ------------------------------------------------------------------ packed arrays
    def ensure(self) -> None:
        """Bring the packed arrays up to date with the plant (robot, its data, hydraulics,
        phase, interface, human).

        Raises:
            ParameterError: the phase has more than two contacts or a sliding one.
        """
        p = self.plant
        c = self._cache
        exo = p.exo
        human = p.human
        human_on = human is not None
        iface = p.interface if human_on else None
        if (
            c.get("exo") is exo
            and c.get("data") is exo.data
            and c.get("hyd") is p.hydraulics
            and c.get("phase") is p.phase
            and c.get("iface") is iface
            and c.get("human") is human
            and c.get("loads") is p.foot_loads
        ):
            return
        reason = refusal(p)
        if reason is not None:
            raise ParameterError(f"Plant(backend='compiled'): {reason}; use backend='reference'")
        plan = constrained.phase_data(exo, p.phase).fast_plan
        if plan is None:
            raise ParameterError(
                f"Plant(backend='compiled'): phase {p.phase.name} has {len(p.phase.contacts)} contacts; "
                "the kernels take at most two; use backend='reference'"
            )
        n = p.layout.size
        model, data = exo.model, exo.data
        hm_ids = interaction_frame_ids(exo)
        support = np.zeros((3, model.nv), dtype=np.bool_)
        for k, fid in enumerate(hm_ids):
            for jid in model.supports[model.frames[fid].parentJoint]:
                j = model.joints[jid]
                if jid > 0 and j.nv > 0:
                    support[k, j.idx_v : j.idx_v + j.nv] = True
        if human_on:
            gains = np.array([iface.stiffness, iface.damping], dtype=float)
            damped = bool(iface.has_damping)
        else:
            gains, damped = np.zeros((2, 9)), False
        W, si, aux = _kp.pack(
            p.hydraulics.packed,
            exo.B_a,
            gains,
            p.layout.valve_dynamics,
            human_on,
            damped,
            plan.crow,
            plan.cidx,
            support,
            plan.friction,
            self._cuffs if p.foot_loads is not None else None,
            p.layout.cavitation,
        )
        # Stand-ins for absent contacts and no human, typed as what they replace (Pinocchio's
        # arrays are writeable, the human's samples on the grid read-only), so that the
        # kernel keeps one compiled specialisation.
        h9 = np.zeros(9)
        h9.flags.writeable = False
        c.clear()
        c.update(
            exo=exo,
            data=data,
            hyd=p.hydraulics,
            phase=p.phase,
            iface=iface,
            human=human,
            plan=plan,
            loads=p.foot_loads,
        )
        c["grid"] = human_grid(human) if human_on else None
        c["rk4"] = (np.zeros((4, n)), np.zeros(n), np.zeros((1, n)))
        tree = exo.planar_tree
        c["planar"] = None
        if (tree is None or not _kp.planar_supported(si)) and p.foot_loads is not None:
            raise ParameterError(
                "Plant(backend='compiled'): the wearer's foot-plate loads need the planar kernel "
                "(this robot has none); use backend='reference'"
            )
        if (tree is None or not _kp.planar_supported(si)) and p.phase.sliding:
            raise ParameterError(
                f"Plant(backend='compiled'): phase {p.phase.name} slides, which only the planar "
                "kernel takes (this robot has none); use backend='reference'"
            )
        if tree is not None and _kp.planar_supported(si):
            fr = np.array([plan.c0, plan.c1, *hm_ids], dtype=np.int64)
            # Hh: the human's poses and velocities at t, t + dt/2, t + dt (zero without a human)
            c["planar"] = (tree, fr, np.zeros((6, 9)), np.zeros(_kp.AUX_SIZE), np.empty(27), np.empty(2))
        # data.J: a live view of Pinocchio's joint Jacobians (valid while data lives)
        c["ev"] = (
            model, data, data.J, np.zeros(model.nv), plan.c0, plan.c1, hm_ids, W, si, aux,
            np.zeros(6), np.zeros((6, 9)), np.eye(4), h9,
        )  # fmt: skip

    def stage_outputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(lambda (m,) [N, N m], tau (6,) [N m], F_hm (9,) [N, N m]) of the first stage of the
        last RK4 step on the planar kernel (:meth:`advance`, :meth:`rk4_step`), as views; None
        on the Pinocchio-fed stage."""
        pl = self._cache.get("planar")
        if pl is None:
            return None
        aux0 = pl[3]
        m = len(self._cache["plan"].crow)
        return (
            aux0[_kp.AUX_LAM : _kp.AUX_LAM + m],
            aux0[_kp.AUX_TAU : _kp.AUX_TAU + 6],
            aux0[_kp.AUX_F : _kp.AUX_F + 9],
        )

    @property
    def on_planar_kernel(self) -> bool:
        """Whether the planar rigid-body kernel runs (else the Pinocchio-fed stage)."""
        self.ensure()
        return self._cache["planar"] is not None

    def _args(self, x, u):
        """(x, u) as the kernels take them (contiguous float64) with the arrays current; None
        when their shapes are wrong (the reference path then raises)."""
        n = self.plant.layout.size
        if not (type(x) is np.ndarray and x.dtype == _F64 and x.shape == (n,) and x.flags.c_contiguous):
            x = np.ascontiguousarray(x, dtype=float)
            if x.shape != (n,):
                return None
        if not (type(u) is np.ndarray and u.dtype == _F64 and u.shape == (6,) and u.flags.c_contiguous):
            u = np.ascontiguousarray(u, dtype=float)
            if u.shape != (6,):
                return None
        self.ensure()
        return x, u

    def _write_loads(self, t: float, dt: float) -> None:
        """The wearer's foot-plate loads at t, t + dt/2, t + dt into W's wearer block."""
        loads = self.plant.foot_loads
        if loads is None:
            return
        block = _kp.wearer_block(self._cache["ev"][7], self.plant.exo.model.nv)
        for k, tk in enumerate((t, t + 0.5 * dt, t + dt)):
            f = loads.at(tk)
            block[5 + 4 * k : 9 + 4 * k] = (f.force[0], f.cop[0], f.force[1], f.cop[1])

    def _human_rows(self, Hh, k, t) -> bool:
        """The human's poses and velocities at t into rows 2k, 2k + 1 of Hh; False when they
        are not two (9,) vectors (the reference path then runs and raises)."""
        h = self.plant.human.at(t)
        p, w = h.poses, h.velocities
        if not (_is_vec9(p) and _is_vec9(w)):
            return False
        Hh[2 * k] = p
        Hh[2 * k + 1] = w
        return True

    def _target_matrices(self, c1: int, unused: np.ndarray):
        """(T0, T1): the 4x4 placements of the phase's first and second contact targets as
        given now (SE3 objects are mutable: no caching); ``unused`` for T1 when the phase has
        one contact (c1 < 0). None when the targets are missing or not SE3."""
        targets = self.plant.contact_targets
        if targets is None:
            return None
        contacts = self.plant.phase.contacts
        try:
            T0 = targets[contacts[0].frame].homogeneous
            T1 = targets[contacts[1].frame].homogeneous if c1 >= 0 else unused
        except (KeyError, AttributeError, TypeError):
            return None
        return T0, T1

    # ------------------------------------------------------------------ evaluations
    def derivative(self, t: float, x, u, outputs: dict | None):
        """The state derivative at (t, x) under u, or None (see the module docstring)."""
        args = self._args(x, u)
        if args is None:
            return None
        x, u = args
        Kd = self._cache["rk4"][2]
        pl = self._cache["planar"]
        if pl is not None:
            return Kd[0].copy() if self._planar_eval(t, x, u, Kd, pl, outputs) else None
        if not self._pinocchio_eval(t, x, u, Kd, 0, -1, x, 0.0, x, outputs):
            return None
        return Kd[0].copy()

    def rk4_step(self, t: float, x, u, dt: float, outputs: dict | None):
        """One RK4 step of length dt [s] with u held, or None."""
        args = self._args(x, u)
        if args is None:
            return None
        x, u = args
        dt = float(dt)
        K, xs, _ = self._cache["rk4"]
        out = np.empty(x.shape[0])
        pl = self._cache["planar"]
        if pl is not None:
            return out if self._planar_step(t, x, u, dt, K, xs, out, pl, outputs) else None
        ev = self._pinocchio_eval
        if not (
            ev(t, x, u, K, 0, 0, x, dt, xs, outputs)
            and ev(t + 0.5 * dt, xs, u, K, 1, 1, x, dt, xs, None)
            and ev(t + 0.5 * dt, xs, u, K, 2, 2, x, dt, xs, None)
            and ev(t + dt, xs, u, K, 3, 3, x, dt, out, None)
        ):
            return None
        return out

    def _planar_step(self, t, x, u, dt, K, xs, out, pl, outputs) -> bool:
        """One RK4 step in one compiled call (planar_rk4, or planar_rk4_sampled on a grid)."""
        tree, fr, Hh, aux0, _, _ = pl
        W, si = self._cache["ev"][7:9]
        self._write_loads(t, dt)
        grid = self._cache["grid"]
        if grid is not None:  # sampled on its grid in the kernel
            HP, HV, inv_spacing = grid
            status, _ = _kp.planar_rk4_sampled(
                x, u, t, dt, Hh, HP, HV, inv_spacing,
                tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, fr, W, si, K, xs, out, aux0,
            )  # fmt: skip
        else:
            if self.plant.human is not None and not (
                self._human_rows(Hh, 0, t)
                and self._human_rows(Hh, 1, t + 0.5 * dt)
                and self._human_rows(Hh, 2, t + dt)
            ):
                return False
            status, _ = _kp.planar_rk4(
                x, u, dt, Hh, tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, fr, W, si, K, xs, out, aux0
            )
        if status != 0:
            return False
        if outputs is not None:
            self._planar_outputs(x, K[0], aux0, Hh[0].copy(), outputs)
        return True

    def advance(self, t: float, t_next: float, x, u, dt: float, outputs: dict | None) -> StepOutcome | None:
        """The simulator's plant step: RK4 over dt, then at the new state the invariants and
        the interface wrench at t_next, in one compiled call on the planar kernel (RK4 and the
        checks apart on the Pinocchio-fed stage). None when a kernel could not finish."""
        args = self._args(x, u)
        if args is None:
            return None
        x, u = args
        c = self._cache
        sim_args = self._sim_arguments()
        if sim_args is None:
            return self._advance_in_parts(t, t_next, x, u, dt, outputs)
        consts, Hh, no_grid, d44, c0, c1 = sim_args
        if c0 >= 0:
            Ts = self._target_matrices(c1, d44)
            if Ts is None:
                return None
            T0, T1 = Ts
        else:
            T0 = T1 = d44
        human = self.plant.human
        grid = c["grid"]
        if grid is not None:
            HP, HV, inv_spacing = grid
        else:
            HP = HV = no_grid
            inv_spacing = 1.0
            if human is not None:
                half, end = t + 0.5 * dt, t + dt
                if not (
                    self._human_rows(Hh, 0, t)
                    and self._human_rows(Hh, 1, half)
                    and self._human_rows(Hh, 2, end)
                ):
                    return None
                if t_next != end and not self._human_rows(Hh, 3, t_next):
                    return None
        out = np.empty(x.shape[0])
        self._write_loads(t, dt)
        status, _ = _kp.planar_sim_step(
            x, u, t, t_next, dt, Hh, grid is not None, HP, HV, inv_spacing, T0, T1, out, *consts
        )
        if status != 0:
            return None
        info, F27 = consts[11], consts[12]
        if outputs is not None:
            self._planar_outputs(x, consts[8][0], consts[10], Hh[0].copy(), outputs)
        finite, P_min, P_max, pos_res, vel_res, res_ok = info.tolist()
        F_next = self.zero_F
        if human is not None:
            F_next = F27[0:9].copy() if res_ok < 2.0 else None  # None: recomputed (and raised) by the plant
        if res_ok % 2.0 != 1.0:
            residual = self.plant.constraint_residual(out)
            pos_res, vel_res = residual
        return StepOutcome(out, F_next, finite == 1.0, P_min, P_max, pos_res, vel_res)

    def _sim_arguments(self):
        """(planar_sim_step's 13 last arguments, Hh, a grid stand-in, a 4x4 one, c0, c1), or None."""
        c = self._cache
        sim_args = c.get("sim")
        if sim_args is None:
            pl = c["planar"]
            if pl is None:
                return None
            tree, fr, _, aux0, F27, _ = pl
            _, _, _, _, c0, c1, _, W, si, _, _, _, d44, _ = c["ev"]
            K, xs, _ = c["rk4"]
            no_grid = np.zeros((1, 9))
            no_grid.flags.writeable = False  # typed as HumanMotion's read-only grids
            consts = (tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, fr, W, si, K, xs, aux0, np.empty(6), F27)
            sim_args = c["sim"] = (consts, np.zeros((8, 9)), no_grid, d44, c0, c1)
        return sim_args

    def loop_arguments(self):
        """((planar_sim_step's 13 last arguments, Hh, HP, HV, inverse spacing, T0, T1), the
        phase's FastPlan.feet) for the compiled loop (exo_pin._kernels.loop.run_steps); None off
        the planar kernel, for a human off a grid, with the wearer's loads."""
        self.ensure()
        sim_args, grid, p = self._sim_arguments(), self._cache["grid"], self.plant
        if sim_args is None or p.foot_loads is not None or (p.human is not None and grid is None):
            return None
        consts, Hh, no_grid, d44, c0, c1 = sim_args
        Ts = self._target_matrices(c1, d44) if c0 >= 0 else (d44, d44)
        if Ts is None:
            return None
        HP, HV, inv_spacing = grid if grid is not None else (no_grid, no_grid, 1.0)
        return (consts, Hh, HP, HV, inv_spacing, *Ts), self._cache["plan"].feet

    def _advance_in_parts(self, t, t_next, x, u, dt, outputs) -> StepOutcome | None:
        """advance on the Pinocchio-fed stage: the compiled RK4 step, then Plant.outcome."""
        out = self.rk4_step(t, x, u, dt, outputs)
        return None if out is None else self.plant.outcome(out)

    def _planar_eval(self, t, x, u, Kd, pl, outputs) -> bool:
        """One right-hand-side evaluation at (t, x) into Kd[0] on the planar kernel."""
        tree, fr, Hh, _, _, _ = pl
        if self.plant.human is not None and not self._human_rows(Hh, 0, t):
            return False
        W, si, aux = self._cache["ev"][7:10]
        self._write_loads(t, 0.0)
        status = _kp.planar_stage(x, u, tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, fr, Hh, W, si, Kd, 0)
        if status != 0:
            return False
        if outputs is not None:
            self._planar_outputs(x, Kd[0], aux, Hh[0].copy(), outputs)
        return True

    def _planar_outputs(self, x, dx, aux, hpose, outputs) -> None:
        """Fill ``outputs`` (as the reference path does) from a planar evaluation at x."""
        plan = self._cache["plan"]
        exo = self.plant.exo
        m = len(plan.crow)
        if any(foot[4] is not None for foot in plan.feet):  # heel/toe wrenches shift to the sole
            _fk(exo.model, exo.data, x[0:9])
        lam = aux[_kp.AUX_LAM : _kp.AUX_LAM + m].copy()
        fd = constrained.forward_dynamics_from_kernel(exo, plan, dx[9:18].copy(), lam)
        human = self.plant.human is not None
        outputs["tau"] = aux[_kp.AUX_TAU : _kp.AUX_TAU + 6].copy()
        outputs["F_hm"] = aux[_kp.AUX_F : _kp.AUX_F + 9].copy() if human else self.zero_F
        outputs["x_h"] = hpose if human else None
        outputs["F_L"] = fd.F_L
        outputs["F_R"] = fd.F_R
        outputs["dynamics"] = fd

    def _pinocchio_eval(self, t, xs, u, K, row, stage, x0, dt, xs_out, outputs) -> bool:
        """One right-hand-side evaluation at (t, xs) into K[row] and the RK4 stage update into
        xs_out, on Pinocchio's arrays (plant_stage); False when it could not finish."""
        model, data, Jw, zero_a, c0, c1, hm_ids, W, si, aux, d6, d69, d44, h9 = self._cache["ev"]
        q = xs[0:9]
        v = xs[9:18]
        _fk(model, data, q, v, zero_a)
        ac0 = _classical_acc(model, data, c0, _LWA).vector if c0 >= 0 else d6
        ac1 = _classical_acc(model, data, c1, _LWA).vector if c1 >= 0 else d6
        human = self.plant.human
        if human is not None:
            h = human.at(t)
            hpose, hvel = h.poses, h.velocities
            if not (_is_vec9(hpose) and _is_vec9(hvel)):
                return False
            b, l, r = hm_ids
            Hb = _placement(model, data, b).homogeneous
            Hl = _placement(model, data, l).homogeneous
            Hr = _placement(model, data, r).homogeneous
        else:
            hpose = hvel = h9
            Hb = Hl = Hr = d44
        _jacobians(model, data)
        status = _kps.plant_stage(
            xs, u, _crba(model, data, q), _nle(model, data, q, v),
            _frame_jacobian(model, data, c0, _LWA) if c0 >= 0 else d69,
            _frame_jacobian(model, data, c1, _LWA) if c1 >= 0 else d69,
            ac0, ac1, Jw, Hb, Hl, Hr, hpose, hvel, W, si, K, row, stage, x0, dt, xs_out,
        )  # fmt: skip
        if status != 0:
            return False
        if outputs is not None:
            m = int(si[_kp.I_M])
            lam = aux[_kp.AUX_LAM : _kp.AUX_LAM + m].copy()
            fd = constrained.forward_dynamics_from_kernel(
                self.plant.exo, self._cache["plan"], K[row, 9:18].copy(), lam
            )
            outputs["tau"] = aux[_kp.AUX_TAU : _kp.AUX_TAU + 6].copy()
            outputs["F_hm"] = aux[_kp.AUX_F : _kp.AUX_F + 9].copy() if human is not None else self.zero_F
            outputs["x_h"] = hpose if human is not None else None
            outputs["F_L"] = fd.F_L
            outputs["F_R"] = fd.F_R
            outputs["dynamics"] = fd
        return True

    def interaction(self, t: float, q, v):
        """(F_hm (9,), the human's poses (9,)) at (t, q, v) on the kernels, or None."""
        self.ensure()
        pl = self._cache["planar"]
        human = self.plant.human
        if pl is not None:
            h = human.at(t)
            hpose, hvel = h.poses, h.velocities
            if not (_is_vec9(hpose) and _is_vec9(hvel) and _is_vec9(q) and _is_vec9(v)):
                return None
            tree, fr, _, _, out, _ = pl
            W, si = self._cache["ev"][7:9]
            if not (hpose.flags.writeable and hvel.flags.writeable):  # one numba type: compile once
                hpose, hvel = hpose.copy(), hvel.copy()
            _kp.planar_interaction(
                q, v, hpose, hvel, tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, fr, W, si, out
            )
            F = out[0:9].copy()
            if not math.isfinite(F.dot(F) + hvel.dot(hvel) + q.dot(q) + v.dot(v)):
                return None
            return F, hpose
        model, data, Jw, _, _, _, hm_ids, W, si, *_ = self._cache["ev"]
        h = human.at(t)
        hpose, hvel = h.poses, h.velocities
        if not (_is_vec9(hpose) and _is_vec9(hvel) and _is_vec9(q) and _is_vec9(v)):
            return None
        b, l, r = hm_ids
        _fk(model, data, q)
        Hb = _placement(model, data, b).homogeneous
        Hl = _placement(model, data, l).homogeneous
        Hr = _placement(model, data, r).homogeneous
        _jacobians(model, data)
        out = np.empty(27)
        _kps.interface_wrench(Hb, Hl, Hr, Jw, v, hpose, hvel, W, si, out)
        F = out[0:9]
        if not math.isfinite(F.dot(F) + hvel.dot(hvel) + q.dot(q) + v.dot(v)):
            return None
        return F, hpose

    def constraint_residual(self, x):
        """(position, velocity) residual of the contacts at x on the kernels, or None."""
        if not (type(x) is np.ndarray and x.dtype == _F64 and x.shape == (self.plant.layout.size,)):
            return None
        self.ensure()
        c = self._cache
        model, data, _, _, c0, c1, _, _, si, _, _, d69, d44, _ = c["ev"]
        if c0 < 0:
            return 0.0, 0.0
        Ts = self._target_matrices(c1, d44)
        if Ts is None:
            return None
        T0, T1 = Ts
        q = x[0:9]
        pl = c["planar"]
        if pl is not None:
            tree, fr, _, _, _, out = pl
            ok = _kp.planar_constraint_residual(
                q, x[9:18], T0, T1, tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, fr, si, out
            )
            return (float(out[0]), float(out[1])) if ok else None
        _fk(model, data, q)
        _jacobians(model, data)
        H0 = _placement(model, data, c0).homogeneous
        H1 = _placement(model, data, c1).homogeneous if c1 >= 0 else d44
        J0 = _frame_jacobian(model, data, c0, _LWA)
        J1 = _frame_jacobian(model, data, c1, _LWA) if c1 >= 0 else d69
        out = np.empty(2)
        if not _kps.constraint_residual(H0, H1, T0, T1, J0, J1, x[9:18], si, out):
            return None
        return float(out[0]), float(out[1])
