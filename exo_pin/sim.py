"""The closed loop (DESIGN.md section 8): zero-order hold, events, invariants, recording.

:func:`simulate` runs a controller against a :class:`~exo_pin.plant.Plant` (its physics and
backends live in :mod:`exo_pin.plant`). Per plant step (dt, default 1e-4 s):

1. every ``control_period`` (default dt) the controller is sampled
   (``controller.step(t, measurement) -> u``) and its command is held (zero-order hold);
2. the plant advances one RK4 step (:meth:`~exo_pin.plant.Plant.advance`);
3. the :class:`InvariantChecker` checks the new state — finite, chamber pressures in
   ``[0, P_s + margin]`` (with cavitation the plant keeps them >= P_v, so only a pressure
   above P_s + margin, a divergence, trips it), constraint residual below
   ``max_constraint_residual`` — and
   projects it back onto the constraints when its residual exceeds
   ``projection_tolerance`` (closure for q, the kinetic-energy-metric projection for v);
4. a :class:`Supervisor` (optional) may switch the phase the controller is told
   (``Measurement.phase``). With the paper's phase-locked contact that is also the plant's
   phase: the newly locked contacts are fixed where they are, the plastic impact map is
   applied and the state is closed onto the new constraints. A plant with unilateral contact
   decides its contacts itself (:mod:`exo_pin.plant`); the supervisor then only chooses the
   controller's phase model, from the foot switches (:meth:`~exo_pin.plant.Plant.foot_switches`).

The :class:`Recorder` keeps one sample every ``log_every`` control periods (the state,
command and outputs at the start of the step). A violated invariant stops the run with a
:class:`SimulationError` that carries the log so far (and its path, when an output folder was
given); a Ctrl-C does the same.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from ._blas import with_limited_blas_threads
from ._kernels import precompile
from .compiled_loop import CompiledLoop
from .control.controller import Controller, ControllerContext, Measurement
from .exceptions import (
    ConstraintDriftError,
    ExoPinError,
    NonFiniteStateError,
    ParameterError,
    PressureOutOfRangeError,
    SimulationError,
    SimulationInterrupted,
    interrupt_behind,
)
from .hydraulics import HydraulicParameters
from .io import atomic_write_bytes, atomic_write_text
from .model import ExoModel
from .phases import ALL_PHASES, Phase
from .plant import Plant, StateLayout, StepOutcome, static_initial_state
from .results import SimulationLog, SimulationResult, summary_metrics, write_json

__all__ = [
    "ConstraintDriftError",
    "InvariantChecker",
    "NonFiniteStateError",
    "Plant",
    "PressureOutOfRangeError",
    "Recorder",
    "SimulationError",
    "SimulationInterrupted",
    "SimulationLog",
    "SimulationOptions",
    "SimulationResult",
    "StateLayout",
    "Supervisor",
    "atomic_write_bytes",
    "atomic_write_text",
    "simulate",
    "static_initial_state",
    "with_duration",
]


class Supervisor(Protocol):
    """Decides the phase between steps: ``phase(t, plant, x) -> Phase`` (return the current one to stay)."""

    def phase(self, t: float, plant: Plant, x: np.ndarray) -> Phase: ...


@dataclass(frozen=True)
class SimulationOptions:
    """How to run.

    Attributes:
        duration: simulated time [s], > 0.
        dt: plant step [s], > 0 (default 1e-4).
        control_period: controller sampling period [s], a multiple of dt (default dt).
        log_every: keep one sample in ``log_every`` control periods (decimation; >= 1).
        max_constraint_residual: constraint drift [m, rad] that stops the run.
        projection_tolerance: drift [m, rad] above which the state is projected back.
        true_velocity: feed the true velocity to the controller (ablation).
        progress: show a progress bar (None: when the run takes more than 2 s of wall time).
        compiled_loop: run the built-in controllers in the compiled loop where it applies
            (:mod:`exo_pin.compiled_loop`; the same results); False: the per-step path always.
        tell_initial_velocity: tell the controller the initial velocity
            (:attr:`~exo_pin.control.ControllerContext.initial_velocity`) when the run starts in
            motion, so that its observers start there; False: the controller assumes rest.
    """

    duration: float
    dt: float = 1e-4
    control_period: float | None = None
    log_every: int = 1
    max_constraint_residual: float = 1e-6
    projection_tolerance: float = 1e-10
    true_velocity: bool = False
    progress: bool | None = None
    tell_initial_velocity: bool = True
    compiled_loop: bool = True

    def __post_init__(self):
        for name in ("duration", "dt"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ParameterError(f"{name}: expected a positive number of seconds, got {value!r}")
        if self.control_period is not None:
            ratio = self.control_period / self.dt
            if self.control_period <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise ParameterError(
                    f"control_period: expected a positive multiple of dt={self.dt}, got {self.control_period!r}"
                )
        if not isinstance(self.log_every, int) or self.log_every < 1:
            raise ParameterError(f"log_every: expected an integer >= 1, got {self.log_every!r}")
        _check_run_size(self)

    @property
    def steps_per_control(self) -> int:
        return 1 if self.control_period is None else round(self.control_period / self.dt)

    @property
    def n_steps(self) -> int:
        return round(self.duration / self.dt)


def _check_run_size(options: SimulationOptions) -> None:
    """Before anything is allocated: the run fits the limits of :mod:`exo_pin.limits` (memory,
    wall time, the smallest step) and ``log_every`` leaves at least two samples in the log."""
    from . import limits

    if options.dt < limits.MIN_DT_S:
        raise ParameterError(f"dt: expected a step of at least {limits.MIN_DT_S:g} s, got {options.dt!r}")
    per_control = options.steps_per_control
    estimate = limits.estimate_run(options.duration, options.dt, options.log_every, per_control)
    problem = estimate.problem()
    if problem is not None:
        raise ParameterError(
            f"duration: a run of {options.duration:g} s at dt={options.dt:g} s is "
            f"{estimate.plant_steps:.3g} plant steps and {problem}"
        )
    control_periods = options.n_steps // per_control
    if options.log_every > max(control_periods, 1):
        raise ParameterError(
            f"log_every: expected an integer <= {max(control_periods, 1)} (the run's control periods; the "
            f"log must hold at least 2 samples), got {options.log_every!r}"
        )


def with_duration(options: SimulationOptions, duration: float) -> SimulationOptions:
    """The same options with another duration [s]."""
    return replace(options, duration=duration)


# ----------------------------------------------------------------------------- recorder
#: The standard signals of a log and their per-sample shapes.
STANDARD_SIGNALS: dict[str, tuple[int, ...]] = {
    "t": (),
    "q": (9,),
    "v": (9,),
    "P1": (6,),
    "P2": (6,),
    "u": (6,),
    "tau": (6,),
    "F_hm": (9,),
    "x_h": (9,),
    "F_L": (3,),
    "F_R": (3,),
    "constraint_residual": (),
}


class Recorder:
    """The run's log, filled one sample at a time (see :class:`~exo_pin.results.SimulationLog`).

    The arrays are allocated once, at the first sample, for ``n_samples`` rows: the standard
    signals (:data:`STANDARD_SIGNALS`, plus ``phase``, and with cavitation the chambers' void
    volumes ``void1``, ``void2`` [m^3] (6,)) and whatever the controller reports in
    ``signals()`` at that first sample.

    Args:
        n_samples: rows to allocate. layout: the plant's state layout. meta: the log's metadata.
        phase_names: the names the ``phase`` signal indexes.
    """

    def __init__(self, n_samples: int, layout: StateLayout, meta: dict, phase_names: tuple[str, ...]):
        self.n_samples = n_samples
        self.layout = layout
        self.meta = meta
        self.phase_names = phase_names
        self._phase_index = {name: k for k, name in enumerate(phase_names)}
        self.log: SimulationLog | None = None

    def _allocate(self, extra_shapes: Mapping[str, tuple[int, ...]]) -> None:
        signals = {k: np.full((self.n_samples, *s), np.nan) for k, s in STANDARD_SIGNALS.items()}
        signals["phase"] = np.zeros(self.n_samples, dtype=np.int8)
        if self.layout.cavitation:
            signals["void1"] = np.full((self.n_samples, 6), np.nan)
            signals["void2"] = np.full((self.n_samples, 6), np.nan)
        for k, shape in extra_shapes.items():
            signals[k] = np.full((self.n_samples, *shape), np.nan)
        self.log = SimulationLog(signals, self.phase_names, 0, self.meta)

    def extend(self, rows: Mapping[str, np.ndarray], phase: Phase) -> None:
        """Append several samples at once (the compiled loop's): ``rows`` maps every signal
        of :meth:`record`'s (the standard ones and the controller's, in its order) to its
        samples (r, *shape); ``phase`` is the phase of all of them."""
        if self.log is None:
            standard = set(STANDARD_SIGNALS) | {"void1", "void2"}
            self._allocate({k: val.shape[1:] for k, val in rows.items() if k not in standard})
        log = self.log
        k = log.n
        s = log.signals
        r = 0
        for name, val in rows.items():
            s[name][k : k + len(val)] = val
            r = len(val)
        s["phase"][k : k + r] = self._phase_index.get(phase.name, -1)
        log.n = k + r

    def record(
        self,
        t: float,
        x: np.ndarray,
        u: np.ndarray,
        outputs: Mapping,
        residual: float,
        phase: Phase,
        extra: Mapping,
    ) -> None:
        """Append the sample at t [s]: state x, command u (6,) [V], the plant's outputs at
        (t, x) (tau, F_hm, x_h, F_L, F_R), the constraint residual, the phase and the
        controller's signals ``extra``."""
        if self.log is None:
            self._allocate({k: np.shape(val) for k, val in extra.items()})
        log, L = self.log, self.layout
        k = log.n
        s = log.signals
        s["t"][k] = t
        s["q"][k] = x[L.q]
        s["v"][k] = x[L.v]
        s["P1"][k] = x[L.P1]
        s["P2"][k] = x[L.P2]
        s["u"][k] = u
        s["tau"][k] = outputs["tau"]
        s["F_hm"][k] = outputs["F_hm"]
        if outputs["x_h"] is not None:
            s["x_h"][k] = outputs["x_h"]
        s["F_L"][k] = 0.0 if outputs["F_L"] is None else outputs["F_L"]
        s["F_R"][k] = 0.0 if outputs["F_R"] is None else outputs["F_R"]
        s["phase"][k] = self._phase_index.get(phase.name, -1)
        s["constraint_residual"][k] = residual
        if L.cavitation:
            s["void1"][k] = x[L.void1]
            s["void2"][k] = x[L.void2]
        for name, val in extra.items():
            s[name][k] = val
        log.n = k + 1


# ----------------------------------------------------------------------------- invariants
class InvariantChecker:
    """The invariants checked after every plant step (DESIGN.md section 8).

    Args:
        plant: the plant (its hydraulics give the pressure range).
        options: the run's options (its residual limits).
    """

    def __init__(self, plant: Plant, options: SimulationOptions):
        p = plant.hydraulics
        self.plant = plant
        self.pressure_high = p.supply_pressure + p.pressure_margin
        self.max_residual = options.max_constraint_residual
        self.projection_tolerance = options.projection_tolerance

    def check(self, t: float, step: StepOutcome) -> bool:
        """Raise the matching :class:`SimulationError` when the state after the step ending at
        t [s] violates an invariant; True when it must be projected back onto the constraints."""
        if not step.finite:
            raise NonFiniteStateError(f"state became non-finite at t={t:.4f} s (divergence)", t)
        hi = self.pressure_high
        if step.P_min < 0.0 or step.P_max > hi:
            L = self.plant.layout
            P1, P2 = step.x[L.P1], step.x[L.P2]
            bad = [
                f"{name}[{j}]={val[j]:.3e} Pa"
                for name, val in (("P1", P1), ("P2", P2))
                for j in range(6)
                if val[j] < 0.0 or val[j] > hi
            ]
            raise PressureOutOfRangeError(
                f"chamber pressure out of [0, {hi:.3e}] Pa at t={t:.4f} s: {', '.join(bad)}", t
            )
        if step.position_residual > self.max_residual:
            raise ConstraintDriftError(
                f"constraint residual {step.position_residual:.3e} m/rad > {self.max_residual:.1e} "
                f"at t={t:.4f} s (phase {self.plant.phase.name})",
                t,
            )
        tol = self.projection_tolerance
        return step.position_residual > tol or step.velocity_residual > tol


# ----------------------------------------------------------------------------- the loop
@with_limited_blas_threads  # small matrices: one BLAS thread inside the loop (exo_pin/_blas.py)
def simulate(
    plant: Plant,
    controller: Controller,
    x0: np.ndarray,
    options: SimulationOptions,
    *,
    controller_exo: ExoModel | None = None,
    controller_hydraulics: HydraulicParameters | None = None,
    supervisor: Supervisor | None = None,
    out_dir: str | Path | None = None,
    extra_metrics: Callable[[SimulationLog], dict] | None = None,
) -> SimulationResult:
    """Run the closed loop from state x0 for ``options.duration``.

    Args:
        plant: the plant (its phase and contact targets are the initial ones).
        controller: any object implementing :class:`~exo_pin.control.Controller`.
        x0: initial state (see :func:`~exo_pin.plant.static_initial_state`), constraint-consistent.
        controller_exo / controller_hydraulics: the controller's nominal models (default:
            the plant's; give the nominal ones when the plant carries a payload, Set 3).
        supervisor: switches phases between steps (None: the phase stays).
        out_dir: where to write ``log.npz`` and ``metrics.json`` (also on a failure).
        extra_metrics: ``log -> dict`` merged into the metrics.
    Raises:
        SimulationError (or a subclass) on a violated invariant or Ctrl-C, with the log so far.
    """
    L = plant.layout
    x = np.array(x0, dtype=float)
    if x.shape != (L.size,):
        raise ParameterError(f"x0: expected shape ({L.size},), got {x.shape}")
    if plant.contact_targets is None:
        plant.lock_contacts(x[L.q])
    out_dir = Path(out_dir) if out_dir is not None else None
    dt = options.dt
    n_ctrl = options.steps_per_control
    n_steps = options.n_steps
    n_log = n_steps // n_ctrl // options.log_every + 1
    sq, sv, sP1, sP2 = L.q, L.v, L.P1, L.P2
    control_phase = plant.phase  # the phase the controller is told (the supervisor's)

    def measure(t: float, x: np.ndarray, F_hm: np.ndarray) -> Measurement:
        xc = x.copy()  # one copy; the measurement's arrays are views of it
        return Measurement(
            t,
            xc[sq],
            xc[sP1],
            xc[sP2],
            np.array(F_hm, dtype=float),
            plant.foot_switches(),
            control_phase,
            xc[sv] if options.true_velocity else None,
            plant.foot_loads.at(t) if plant.foot_loads is not None else None,
            getattr(plant, "ground_loads", None),
        )

    F0, _ = plant.interaction(0.0, x[sq], x[sv])
    context = ControllerContext(
        controller_exo or plant.exo,
        controller_hydraulics or plant.hydraulics,
        plant.phase,
        dt * n_ctrl,
        measure(0.0, x, F0),
        dict(plant.contact_targets),
        x[sv].copy() if options.tell_initial_velocity and np.any(x[sv]) else None,
    )
    controller.reset(context)
    meta = {
        "dt_s": dt,
        "duration_s": options.duration,
        "control_period_s": dt * n_ctrl,
        "log_every": options.log_every,
        "controller": getattr(controller, "name", type(controller).__name__),
        "initial_phase": plant.phase.name,
    }
    recorder = Recorder(n_log, L, meta, tuple(ph.name for ph in ALL_PHASES))
    checker = InvariantChecker(plant, options)
    has_signals = hasattr(controller, "signals")
    plant_signals = plant.decides_contacts
    outputs: dict = {}

    def fail(err: SimulationError) -> SimulationError:
        log, saved = recorder.log, None
        if log is not None:
            log.meta["failed"] = str(err)
            log.meta["failed_at_s"] = err.t
            if out_dir is not None:
                saved = log.save_npz(out_dir / "log.npz")
                metrics = summary_metrics(log, time.perf_counter() - wall0)
                metrics["error"] = str(err)
                metrics["status"] = "interrupted" if isinstance(err, SimulationInterrupted) else "failed"
                write_json(out_dir / "metrics.json", metrics)
        return err.with_log(log.truncated() if log is not None else None, saved)

    fast = CompiledLoop.prepare(plant, controller, supervisor, options)
    bar = None  # made once the kernels are compiled, so that its rate leaves the compile out
    if fast is not None:
        with _compile_notice(options.progress):
            precompile.finish()  # the helper's share (if precompile.start() ran), then this one
            fast.compile()
        bar = _progress_bar(n_steps, options.progress)
    wall0 = time.perf_counter()
    u = np.zeros(6)
    residual = 0.0
    t = 0.0
    sample = 0
    F_next = None  # the interface wrench at (t, x) when the plant's step computed it
    step = 0
    notice = _compile_notice(options.progress)
    if fast is None:
        notice.start()  # says so when the first step takes long (compiling)
    try:
        while step < n_steps:
            t = step * dt
            if fast is not None:  # many steps per compiled call, back here for events
                stop = fast.run(step, x, u, F_next, residual, sample, recorder, control_phase, bar)
                step, x, u, F_next, residual, sample = (
                    stop.step,
                    stop.x,
                    stop.u,
                    stop.F_next,
                    stop.residual,
                    stop.sample,
                )
                t = step * dt
                if stop.event == "end":
                    break
                if stop.event == "project":
                    x = plant.project(x)
                    F_next = None
                    continue
                if stop.event == "fault":
                    checker.check(t + dt, stop.outcome)  # raises
                    raise AssertionError(f"compiled loop: a fault at t={t:.4f} s that the checker passes")
                want = stop.want  # "plant": the tick is done, the step is the per-step path's
            elif step % n_ctrl == 0:
                F_now = F_next if F_next is not None else plant.interaction(t, x[sq], x[sv])[0]
                u = np.array(controller.step(t, measure(t, x, F_now)), dtype=float)
                if u.shape != (6,) or not math.isfinite(u.sum()):
                    raise NonFiniteStateError(
                        f"controller returned a non-finite or mis-shaped command {u} at t={t:.4f} s", t
                    )
                want = sample % options.log_every == 0
                sample += 1
            else:
                want = False
            sampled = plant.signals() if want and plant_signals else None  # at t, before the step
            outcome = plant.advance(t, (step + 1) * dt, x, u, dt, outputs if want else None)
            if want:  # the sample at t: state, command and outputs at the start of the step
                extra = controller.signals() if has_signals else {}
                if sampled:
                    extra = {**sampled, **extra}
                recorder.record(t, x, u, outputs, residual, control_phase, extra)
            x, F_next = outcome.x, outcome.F_next
            residual = outcome.position_residual
            if checker.check(t + dt, outcome):
                x = plant.project(x)
                F_next = None
            if supervisor is not None:
                new_phase = supervisor.phase(t + dt, plant, x)
                if new_phase is not control_phase:
                    if not plant.decides_contacts:
                        x, _ = plant.switch_phase(new_phase, x)
                        F_next = None
                    control_phase = new_phase
            if bar is not None:
                bar.update(1)
            elif step == 0 and fast is None:  # the first step compiled what the run needs
                notice.cancel()
                bar = _progress_bar(n_steps, options.progress)
                if bar is not None:
                    bar.update(1)
            step += 1
    except SimulationError as err:
        raise fail(err) from None
    except KeyboardInterrupt as stop:  # Ctrl-C, or SIGTERM under exo-pin (TerminationSignal)
        raise fail(_interrupted(stop, fast.time if fast is not None else t)) from None
    except SystemError as err:  # a signal inside a compiled call: numba's "exception set"
        stop = interrupt_behind(err)
        if stop is None:
            raise
        raise fail(_interrupted(stop, fast.time if fast is not None else t)) from None
    except ExoPinError as err:  # closure failure, singular constraint, ...
        raise fail(SimulationError(f"{type(err).__name__} at t={t:.4f} s: {err}", t)) from err
    finally:
        notice.cancel()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0
    log = recorder.log
    if log is None:
        raise ParameterError("options.duration is shorter than one control period: nothing was simulated")
    metrics = summary_metrics(log, wall)
    if extra_metrics is not None:
        metrics.update(extra_metrics(log))
    if out_dir is not None:
        log.save_npz(out_dir / "log.npz")
        write_json(out_dir / "metrics.json", {**metrics, "status": "complete"})
    return SimulationResult(log.truncated(), metrics, wall, x, out_dir)


def _interrupted(stop: KeyboardInterrupt, t: float) -> SimulationInterrupted:
    """The error of a run stopped at t [s] by Ctrl-C (SIGINT) or by a TerminationSignal."""
    import signal

    signum = int(getattr(stop, "signum", signal.SIGINT))
    return SimulationInterrupted(
        f"interrupted by {signal.Signals(signum).name} at t={t:.4f} s", t, signum=signum
    )


class _compile_notice:
    """Prints ``compiling kernels (first run only)…`` on stderr when what it guards (as a
    context manager, or from :meth:`start` until :meth:`cancel`) takes over half a second:
    numba compiling the kernels on a first run (a cached kernel loads in less). Silent with
    ``progress=False``."""

    def __init__(self, progress: bool | None):
        import threading

        self._timer = None if progress is False else threading.Timer(0.5, self._say)
        if self._timer is not None:
            self._timer.daemon = True

    @staticmethod
    def _say() -> None:
        import sys

        print("compiling kernels (first run only)…", file=sys.stderr, flush=True)

    def start(self) -> None:
        if self._timer is not None:
            self._timer.start()

    def cancel(self) -> None:
        if self._timer is not None:
            self._timer.cancel()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.cancel()


def _progress_bar(total: int, progress: bool | None):
    if progress is False:
        return None
    from tqdm import tqdm

    return tqdm(
        total=total,
        unit="step",
        unit_scale=True,
        delay=0.0 if progress else 2.0,
        leave=False,
        desc="simulating",
    )
