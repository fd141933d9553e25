"""The compiled closed loop: many steps of :func:`exo_pin.sim.simulate` per compiled call.

:func:`exo_pin._kernels.loop.run_steps` runs the controller tick, the zero-order hold, the
plant step, the invariant checks and the decimated log for a run of steps, and returns to
Python only where Python is needed: a state to project onto the constraints, a violated
invariant or a failed tick (Python raises the error the per-step path raises), a plant step
the kernel cannot finish (Python redoes it on the per-step path), a progress update, the end.
The results are the per-step path's (tests/test_compiled_loop.py holds them to 1e-9).

A run takes the compiled loop (:meth:`CompiledLoop.prepare`) when all of these hold, and the
per-step path otherwise:

- the plant is on the compiled backend's planar kernel with the phase-locked contacts (not the
  unilateral contact of the walk), a human on a time grid or none, no wearer's foot loads;
- the controller is a :class:`~exo_pin.control.CascadeController` whose high level is FARC
  (:class:`~exo_pin.control.ForceIntentInference`, compiled, with its
  :class:`~exo_pin.control.differentiator.StateVariableFilter`) or the human's trajectory
  (:meth:`~exo_pin.control.TrajectoryReference.from_human` with a reference: Set 1), and whose
  low level is C2
  (:class:`~exo_pin.control.AdaptiveRobustLowLevel` with its fused tick: a square or ratio
  allocation) or C1 (:class:`~exo_pin.control.PIDLowLevel`);
- there is no supervisor (the phase stays).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._kernels import loop as _kl
from ._kernels import plant as _kp
from .control.arc import AdaptiveRobustLowLevel
from .control.controller import CascadeController, Measurement, TrajectoryReference
from .control.intent import ForceIntentInference
from .control.pid import PIDLowLevel
from .exceptions import NonFiniteStateError

__all__ = ["CHUNK_STEPS", "CompiledLoop", "LoopStop"]

#: Steps per compiled call at most (a progress update and a chance for Ctrl-C in between).
CHUNK_STEPS = 2000

#: Log signal -> (first column in a log row of the kernel, per-sample size; 0: a scalar).
STANDARD_COLUMNS = {
    "t": (_kl.LOG_T, 0),
    "q": (_kl.LOG_Q, 9),
    "v": (_kl.LOG_V, 9),
    "P1": (_kl.LOG_P1, 6),
    "P2": (_kl.LOG_P2, 6),
    "u": (_kl.LOG_U, 6),
    "tau": (_kl.LOG_TAU, 6),
    "F_hm": (_kl.LOG_F, 9),
    "x_h": (_kl.LOG_XH, 9),
    "F_L": (_kl.LOG_FL, 3),
    "F_R": (_kl.LOG_FR, 3),
    "constraint_residual": (_kl.LOG_RES, 0),
}
CAVITATION_COLUMNS = {"void1": (_kl.LOG_VOID1, 6), "void2": (_kl.LOG_VOID2, 6)}
SIGNAL_COLUMNS = {
    "q_desired": (_kl.LOG_QD, 9),
    "v_desired": (_kl.LOG_VD, 9),
    "x_m": (_kl.LOG_XM, 9),
    "delta1n": (_kl.LOG_DELTA, 9),
    "force_integral": (_kl.LOG_X1, 9),
    "velocity_estimate": (_kl.LOG_VHAT, 9),
    "P_L_desired": (_kl.LOG_PLD, 6),
    "tau_virtual_norm": (_kl.LOG_TAUN, 0),
    "tracking_error": (_kl.LOG_Z2, 6),
}


class LoopStop(NamedTuple):
    """Where a :meth:`CompiledLoop.run` stopped.

    Attributes:
        event: ``"end"``, ``"project"`` (x is the state after ``step - 1`` to project),
            ``"plant"`` (the tick of ``step`` done with command u; its plant step is Python's,
            ``want``: whether it is logged), or ``"fault"`` (``outcome`` violates an invariant
            after ``step``; raise it with the InvariantChecker).
        step: the step to continue from (see event).
        x: the state (n,) at ``step``. u: the held command (6,) [V].
        F_next: the interface wrench (9,) at ``step``, or None when unknown.
        residual: the last step's position residual. sample: control samples so far.
        want: see event. outcome: see event (a StepOutcome, else None).
    """

    event: str
    step: int
    x: np.ndarray
    u: np.ndarray
    F_next: np.ndarray | None
    residual: float
    sample: int
    want: bool
    outcome: object


class CompiledLoop:
    """The compiled loop of one run (built by :meth:`prepare`, driven by simulate)."""

    def __init__(self, plant, controller, options, plant_args, feet, high_code, low_code, signal_names):
        self.plant = plant
        self.controller = controller
        self.options = options
        (consts, Hh, HP, HV, inv_spacing, T0, T1) = plant_args
        self.pc, self.Hh, self.HP, self.HV, self.T0, self.T1 = consts, Hh, HP, HV, T0, T1
        L = plant.layout
        self.out = np.empty(L.size)
        self.x = np.empty(L.size)
        self.F = np.zeros(9)
        self.u = np.zeros(6)
        fi = np.full((len(feet), 8), -1, dtype=np.int64)
        ff = np.zeros(len(feet))
        for k, (foot, start, stop, slots, shift, friction) in enumerate(feet):
            fi[k, :3] = (0 if foot == "left" else 1, start, stop - start)
            fi[k, 3 : 3 + len(slots)] = slots
            if shift is not None:
                fi[k, 6:8] = shift
            ff[k] = friction
        self.feet_i, self.feet_f = fi, ff
        self.extras = None if _without_extras(consts[6], consts[7], L.nv) else consts[7]
        self.ic = np.zeros(_kl.IC_SIZE, dtype=np.int64)
        self.fc = np.zeros(_kl.FC_SIZE)
        self.ic[_kl.IC_NCTRL] = options.steps_per_control
        self.ic[_kl.IC_LOG_EVERY] = options.log_every
        self.ic[_kl.IC_HIGH] = high_code
        self.ic[_kl.IC_LOW] = low_code
        self.ic[_kl.IC_TRUE_V] = int(options.true_velocity)
        self.ic[_kl.IC_CAVITATION] = int(L.cavitation)
        p = plant.hydraulics
        self.fc[_kl.FC_DT] = options.dt
        self.fc[_kl.FC_P_HIGH] = p.supply_pressure + p.pressure_margin
        self.fc[_kl.FC_MAX_RESIDUAL] = options.max_constraint_residual
        self.fc[_kl.FC_PROJECTION] = options.projection_tolerance
        self.fc[_kl.FC_INV_SPACING] = inv_spacing
        rows = min(options.n_steps, CHUNK_STEPS) // options.steps_per_control + 2
        self.LB = np.full((rows, _kl.LOG_SIZE), np.nan)
        columns = dict(STANDARD_COLUMNS)
        if L.cavitation:
            columns.update(CAVITATION_COLUMNS)
        columns.update((name, SIGNAL_COLUMNS[name]) for name in signal_names)
        self.columns = columns
        tree = plant.exo.planar_tree
        hp = plant.hydraulics.packed
        f9 = [np.zeros(9) for _ in range(5)]  # x1, theta, gains, lower, upper
        i1 = np.zeros(1, dtype=np.int64)
        self._dummy_farc = (
            *(tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, i1, *f9, np.zeros(1), np.zeros(9), np.zeros(9)),
            *(i1.copy(), i1.copy(), i1.copy(), np.zeros((1, 2)), np.zeros(9), np.zeros(9), np.zeros(2)),
        )
        self._dummy_flt = (np.zeros((4, 6)), np.zeros((6, 9)), np.zeros((4, 9)))
        self._dummy_c2h = (
            *(tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, i1, np.zeros(9)),
            *(np.ascontiguousarray(plant.exo.B_a), hp, np.zeros((1, 6, 9)), np.zeros((1, 6, 9))),
            np.zeros((3, 6, 9)),
        )
        self._dummy_c2s = (*(np.zeros(6) for _ in range(12)), np.zeros(23))
        self._dummy_c1 = (np.zeros((4, 6)), hp, *(np.zeros(6) for _ in range(7)))
        # Stand-ins for the levels a cascade does not have, typed as the real ones: one compiled
        # run_steps for every cascade.
        self._dummy_grid = (np.zeros((1, 9)), np.zeros((1, 9)), np.zeros((1, 9)), np.ones(2))
        self._desired = np.zeros((4, 9))  # the desired motion's buffer of a trajectory reference

    @classmethod
    def prepare(cls, plant, controller, supervisor, options) -> CompiledLoop | None:
        """The compiled loop for this run, or None where it runs on the per-step path (see the
        module docstring)."""
        compiled = plant.compiled
        if not options.compiled_loop or supervisor is not None or compiled is None or plant.decides_contacts:
            return None
        if type(controller) is not CascadeController:
            return None
        high, low = controller.high, controller.low
        if type(high) is ForceIntentInference:
            high_code, names = _kl.HIGH_FARC, ["q_desired", "v_desired", "x_m", "delta1n", "force_integral"]
            if high.kernel_state() is None:
                return None
        elif type(high) is TrajectoryReference:
            high_code, names = _kl.HIGH_GRID, ["q_desired", "v_desired"]
            if high.desired_rows(np.zeros(1)) is None:
                return None
        else:
            return None
        if type(low) is AdaptiveRobustLowLevel:
            low_code = _kl.LOW_C2
            low_names = ["velocity_estimate", "P_L_desired", "tau_virtual_norm"]
        elif type(low) is PIDLowLevel:
            low_code = _kl.LOW_C1
            low_names = ["tracking_error"]
        else:
            return None
        if low.kernel_state() is None:
            return None
        args = compiled.loop_arguments()
        if args is None:
            return None
        return cls(plant, controller, options, args[0], args[1], high_code, low_code, [*names, *low_names])

    # ------------------------------------------------------------------ controller state
    def _controller_arrays(self):
        high, low = self.controller.high, self.controller.low
        if self.ic[_kl.IC_HIGH] == _kl.HIGH_FARC:
            farc, flt = high.kernel_state()
        else:
            farc, flt = self._dummy_farc, (self._dummy_flt[0], self._dummy_flt[1], self._desired)
        if self.ic[_kl.IC_LOW] == _kl.LOW_C2:
            c2h, c2s, have_prev = low.kernel_state()
            c1 = self._dummy_c1
        else:
            c2h, c2s, have_prev = self._dummy_c2h, self._dummy_c2s, False
            c1 = low.kernel_state()
        self.ic[_kl.IC_HAVE_PREV] = int(have_prev)
        return farc, flt, c2h, c2s, c1, self._dummy_grid

    def _synced(self, arrays, ticked: bool) -> None:
        """Hand the controllers' states back after a compiled call (``ticked``: a tick ran;
        else the controllers are untouched)."""
        if not ticked:
            return
        _, flt, _, c2s, c1, _ = arrays
        ctrl = self.controller
        if self.ic[_kl.IC_HIGH] == _kl.HIGH_FARC:
            ctrl.high.kernel_synced()
        ctrl.desired_synced(flt[2], jerk=self.ic[_kl.IC_HIGH] == _kl.HIGH_FARC)
        if self.ic[_kl.IC_LOW] == _kl.LOW_C2:
            ctrl.low.kernel_synced(c2s, bool(self.ic[_kl.IC_HAVE_PREV]))
        else:
            ctrl.low.kernel_synced(c1, self.u)

    # ------------------------------------------------------------------ the run
    def compile(self) -> None:
        """Compile (or load from numba's cache) the kernel for this run's types: a call
        that runs no step."""
        ic = self.ic.copy()
        ic[_kl.IC_STEP] = ic[_kl.IC_END] = 0
        ic[_kl.IC_HAVE_F] = 1
        x = np.array(self.x)
        _kl.run_steps(
            ic, self.fc.copy(), x, self.F.copy(), self.u.copy(), self.pc, self.Hh, self.HP, self.HV,
            self.T0, self.T1, self.out, self.feet_i, self.feet_f, *self._controller_arrays(), self.LB, self.extras,
        )  # fmt: skip

    def arguments(self, x: np.ndarray, F: np.ndarray) -> tuple:
        """The arguments of :func:`exo_pin._kernels.loop.run_steps` from state x (n,) with the
        interface wrench F (9,) there, in its order (copies of x and F; the controllers'
        states are theirs, as in :meth:`run`): for the benchmarks' own kernels."""
        self.x[:] = x
        self.F[:] = F
        self.ic[_kl.IC_HAVE_F] = 1
        return (
            self.ic, self.fc, self.x, self.F, self.u, self.pc, self.Hh, self.HP, self.HV, self.T0, self.T1,
            self.out, self.feet_i, self.feet_f, *self._controller_arrays(), self.LB, self.extras,
        )  # fmt: skip

    @property
    def time(self) -> float:
        """The time of the step the loop is at [s]."""
        return float(self.ic[_kl.IC_STEP]) * self.options.dt

    def run(self, step, x, u, F_next, residual, sample, recorder, phase, bar) -> LoopStop:
        """Run from ``step`` (state x, held command u, the wrench F_next at step or None, the
        last residual, the control samples so far) until the end of the run or an event;
        appends the log rows to ``recorder`` (phase: the phase they record) and advances the
        progress ``bar`` (or None)."""
        from ._kernels.plant_backend import StepOutcome

        ic, fc = self.ic, self.fc
        n_steps = self.options.n_steps
        self.x[:] = x
        self.u[:] = u
        ic[_kl.IC_HAVE_F] = 0 if F_next is None else 1
        if F_next is not None:
            self.F[:] = F_next
        fc[_kl.FC_RESIDUAL] = residual
        ic[_kl.IC_SAMPLE] = sample
        ic[_kl.IC_STEP] = step
        ic[_kl.IC_DETAIL] = 0
        arrays = self._controller_arrays()
        dt = self.options.dt
        L = self.plant.layout
        while True:
            start = int(ic[_kl.IC_STEP])
            ic[_kl.IC_END] = min(n_steps, start + CHUNK_STEPS)
            if ic[_kl.IC_HIGH] == _kl.HIGH_GRID:
                arrays = (*arrays[:5], self._desired_rows(start, int(ic[_kl.IC_END])))
            event = _kl.run_steps(
                ic, fc, self.x, self.F, self.u, self.pc, self.Hh, self.HP, self.HV, self.T0, self.T1,
                self.out, self.feet_i, self.feet_f, *arrays, self.LB, self.extras,
            )  # fmt: skip
            rows = int(ic[_kl.IC_ROWS])
            if rows:
                recorder.extend({name: self._column(c, rows) for name, c in self.columns.items()}, phase)
            here = int(ic[_kl.IC_STEP])
            if bar is not None:
                bar.update(here - start)
            if event == _kl.EV_WRENCH:
                t = here * dt
                self.F[:] = self.plant.interaction(t, self.x[L.q], self.x[L.v])[0]
                ic[_kl.IC_HAVE_F] = 1
                continue
            if event == _kl.EV_END and here < n_steps:
                continue
            break
        self._synced(arrays, int(ic[_kl.IC_SAMPLE]) > sample or int(ic[_kl.IC_DETAIL]) != 0)
        F = self.F.copy() if ic[_kl.IC_HAVE_F] else None
        stop = dict(
            step=here,
            x=self.x.copy(),
            u=self.u.copy(),
            F_next=F,
            residual=float(fc[_kl.FC_RESIDUAL]),
            sample=int(ic[_kl.IC_SAMPLE]),
            want=bool(ic[_kl.IC_WANT]),
            outcome=None,
        )
        if event == _kl.EV_END:
            return LoopStop("end", **stop)
        if event == _kl.EV_PROJECT:
            return LoopStop("project", **stop)
        if event == _kl.EV_PLANT:
            return LoopStop("plant", **stop)
        if event == _kl.EV_FAULT:
            info = self.pc[11]
            outcome = StepOutcome(
                self.out.copy(), None, info[0] == 1.0, float(info[1]), float(info[2]), float(info[3]),
                float(info[4]),
            )  # fmt: skip
            return LoopStop("fault", **{**stop, "outcome": outcome})
        raise self._tick_error(here * dt, F, phase)

    def _desired_rows(self, start: int, end: int):
        """The trajectory reference's rows for the control samples of steps [start, end)."""
        n_ctrl, dt = self.options.steps_per_control, self.options.dt
        k0, k1 = -(-start // n_ctrl), -(-end // n_ctrl)
        times = np.arange(k0, k1) * n_ctrl * dt
        rows = self.controller.high.desired_rows(times)
        if rows is None:
            raise AssertionError("compiled loop: the trajectory reference has no rows for these times")
        return (*rows, np.array([1.0 / (n_ctrl * dt), float(k0)]))

    def _column(self, column, rows):
        first, size = column
        block = self.LB[:rows]
        return block[:, first] if size == 0 else block[:, first : first + size]

    def _tick_error(self, t: float, F, phase) -> Exception:
        """The error of the failed tick at t (what the per-step path raises)."""
        detail = int(self.ic[_kl.IC_DETAIL])
        if detail == _kl.TICK_FARC_SINGULAR:
            return self.controller.high.singular()
        if detail == _kl.TICK_NON_FINITE:
            return NonFiniteStateError(
                f"controller returned a non-finite or mis-shaped command {self.u} at t={t:.4f} s", t
            )
        L = self.plant.layout
        x = self.x.copy()
        m = Measurement(
            t, x[L.q], x[L.P1], x[L.P2], F, self.plant.foot_switches(), phase,
            x[L.v] if self.options.true_velocity else None,
        )  # fmt: skip
        try:
            self.controller.low.tick_failed(m, detail - 10)
        except Exception as err:  # the error the per-step path raises
            return err
        return AssertionError(f"compiled loop: tick status {detail} without a matching error")


def _without_extras(W, si, nv: int) -> bool:
    """Whether the plant packed in W, si (:func:`exo_pin._kernels.plant.pack`) has the packaged
    features: cavitation, and none of valve dynamics, sliding contacts (a constraint row with
    friction) and the wearer's loads; run_steps then takes ``extras=None``, compiled for them."""
    friction = W[_kp.W_B + nv * 6 + 18 : _kp.W_B + nv * 6 + 18 + int(si[_kp.I_M])]
    wearer = _kp.W_B + nv * 6 + 18 + _kp.MAX_ROWS  # the wearer block's flag (plant.wearer_block)
    plain = si[_kp.I_VALVE] == 0 and si[_kp.I_CAVITATION] != 0
    return bool(plain and not np.any(friction != 0.0) and W[wearer] == 0.0)
