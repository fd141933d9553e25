"""The closed-loop simulator (DESIGN.md section 8).

State layout (one flat vector, :class:`StateLayout`): ``q`` (9), ``v`` (9), ``P1`` (6),
``P2`` (6), and, when the valve dynamics are on, the spool ``x_v`` (6) and its rate (6).
``q, v`` satisfy the phase's constraints.

Each plant step is one fixed-step RK4 step (dt, default 1e-4 s) of

    q' = v,   v' = q'' from the phase's KKT forward dynamics with the cylinder torques
    tau = (P1 A1 - P2 A2) dx_L/dq - b_v h^2 q' (viscous piston friction) and the interface wrench F_hm = K (x_h - x_e) + B (x_h' - x_e'),
    P1', P2' from the chamber equations (Eq. 27),

with the valve command u held constant over the step (zero-order hold). The controller is
sampled every ``control_period`` (default dt). After each step the invariants are checked:
finite state, chamber pressures in ``[0, P_s + margin]``, constraint residual below
``max_constraint_residual``; the state is projected back onto the constraints when its
residual exceeds ``projection_tolerance`` (closure for q, the kinetic-energy-metric projection
for v). A violated invariant stops the run with a :class:`SimulationError` that carries the
log so far (and its path, when an output folder was given); a Ctrl-C does the same.

A :class:`Supervisor` (optional) may switch the phase between steps; on a switch the newly
locked contacts are fixed where they are, the plastic impact map is applied and the state is
closed onto the new constraints.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from . import constrained
from .control.controller import Controller, ControllerContext, Measurement
from .exceptions import ExoPinError, ParameterError
from .hydraulics import (
    HydraulicParameters,
    equilibrium_pressures,
    friction_torques,
    joint_torques,
    pressure_derivatives,
    valve_derivatives,
)
from .model import ExoModel
from .phases import ALL_PHASES, Phase

__all__ = [
    "ConstraintDriftError",
    "NonFiniteStateError",
    "Plant",
    "PressureOutOfRangeError",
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
]


# ----------------------------------------------------------------------------- errors
class SimulationError(ExoPinError, RuntimeError):
    """A run stopped on a violated invariant. ``log`` holds the samples so far;
    ``log_path`` is where they were saved (None without an output folder)."""

    def __init__(
        self, message: str, t: float, log: SimulationLog | None = None, log_path: Path | None = None
    ):
        self.t = t
        self.log = log
        self.log_path = log_path
        super().__init__(message)

    def with_log(self, log: SimulationLog, log_path: Path | None) -> SimulationError:
        self.log, self.log_path = log, log_path
        if log_path is not None:
            self.args = (f"{self.args[0]} (log so far: {log_path})",)
        return self


class NonFiniteStateError(SimulationError):
    """The state became NaN or infinite (divergence)."""


class PressureOutOfRangeError(SimulationError):
    """A chamber pressure left ``[0, P_s + margin]``."""


class ConstraintDriftError(SimulationError):
    """The contact constraints drifted beyond ``max_constraint_residual``."""


class SimulationInterrupted(SimulationError):
    """The run was interrupted (Ctrl-C); the log so far is kept."""


# ----------------------------------------------------------------------------- atomic files
def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename: never half-written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


# ----------------------------------------------------------------------------- state
@dataclass(frozen=True)
class StateLayout:
    """Slices of the flat state vector: q, v (nv each), P1, P2 (6 each), valve (6 + 6, optional)."""

    nq: int = 9
    nv: int = 9
    valve_dynamics: bool = False

    @property
    def size(self) -> int:
        return self.nq + self.nv + 12 + (12 if self.valve_dynamics else 0)

    @property
    def q(self) -> slice:
        return slice(0, self.nq)

    @property
    def v(self) -> slice:
        return slice(self.nq, self.nq + self.nv)

    @property
    def P1(self) -> slice:
        s = self.nq + self.nv
        return slice(s, s + 6)

    @property
    def P2(self) -> slice:
        s = self.nq + self.nv + 6
        return slice(s, s + 6)

    @property
    def x_v(self) -> slice:
        s = self.nq + self.nv + 12
        return slice(s, s + 6)

    @property
    def xdot_v(self) -> slice:
        s = self.nq + self.nv + 18
        return slice(s, s + 6)

    def pack(self, q, v, P1, P2, x_v=None, xdot_v=None) -> np.ndarray:
        """One flat state vector from its parts."""
        x = np.zeros(self.size)
        x[self.q], x[self.v], x[self.P1], x[self.P2] = q, v, P1, P2
        if self.valve_dynamics:
            x[self.x_v] = 0.0 if x_v is None else x_v
            x[self.xdot_v] = 0.0 if xdot_v is None else xdot_v
        return x


class HumanMotionLike(Protocol):
    """What the plant needs of the human: ``at(t)`` with ``poses`` (9,) and ``velocities`` (9,)."""

    def at(self, t: float) -> Any: ...


class Supervisor(Protocol):
    """Decides the phase between steps: ``phase(t, plant, x) -> Phase`` (return the current one to stay)."""

    def phase(self, t: float, plant: Plant, x: np.ndarray) -> Phase: ...


# ----------------------------------------------------------------------------- plant
class Plant:
    """The exoskeleton plant: rigid body in a phase, cylinders, interface to the human.

    Args:
        exo: the plant's rigid-body model (may differ from the controller's, e.g. a payload).
        hydraulics: the plant's cylinder parameters.
        phase: the initial walking phase.
        contact_targets: the locked contacts' poses (frame -> pinocchio.SE3); default: where
            the contacts are in the initial state (see :meth:`lock_contacts`).
        human: the human's prescribed motion (``at(t)``), or None for no interaction.
        interface: interface parameters (``exo_pin.interface.InterfaceParameters``); None for
            the default stiffness when a human is given.
        disturbance: optional ``t -> generalized force (9,)`` added to the rigid body [N, N m].
    """

    def __init__(
        self,
        exo: ExoModel,
        hydraulics: HydraulicParameters,
        phase: Phase,
        *,
        human: HumanMotionLike | None = None,
        interface: Any = None,
        contact_targets: Mapping[str, pin.SE3] | None = None,
        disturbance: Callable[[float], np.ndarray] | None = None,
    ):
        self.exo = exo
        self.hydraulics = hydraulics
        self.phase = phase
        self.human = human
        if human is not None and interface is None:
            from .interface import InterfaceParameters

            interface = InterfaceParameters()
        self.interface = interface
        self.contact_targets = dict(contact_targets) if contact_targets is not None else None
        self.disturbance = disturbance
        self.layout = StateLayout(exo.model.nq, exo.model.nv, hydraulics.valve_dynamics)
        self._zero_F = np.zeros(9)

    # -- pieces of the right-hand side -------------------------------------------------
    def interaction(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Interface wrench F_hm (9,) on the exoskeleton and the human's poses (9,) (or None)."""
        if self.human is None:
            return self._zero_F, None
        from .interface import exo_interaction_state, interaction_wrench

        h = self.human.at(t)
        e = exo_interaction_state(self.exo, q, v)
        return interaction_wrench(self.interface, h.poses, h.velocities, e.poses, e.velocities), h.poses

    def derivative(self, t: float, x: np.ndarray, u: np.ndarray, outputs: dict | None = None) -> np.ndarray:
        """State derivative at (t, x) under valve command u (6,) [V]. Fills ``outputs`` when given."""
        L, p = self.layout, self.hydraulics
        q, v = x[L.q], x[L.v]
        P1, P2 = x[L.P1], x[L.P2]
        qj, vj = q[3:], v[3:]
        x_v = x[L.x_v] if L.valve_dynamics else u
        tau = joint_torques(p, qj, P1, P2) + friction_torques(p, qj, vj)  # Eq. 30: tau = h P_L - B q'

        F_hm, x_h = self.interaction(t, q, v)
        if self.disturbance is not None:
            raise ParameterError("generalized-force disturbances are not supported yet")
        fd = constrained.forward_dynamics(self.exo, self.phase, q, v, tau, F_hm)
        rates = pressure_derivatives(p, qj, vj, P1, P2, x_v)
        dx = np.empty_like(x)
        dx[L.q] = v
        dx[L.v] = fd.qdd
        dx[L.P1] = rates.P1_dot
        dx[L.P2] = rates.P2_dot
        if L.valve_dynamics:
            vr = valve_derivatives(p, x[L.x_v], x[L.xdot_v], u)
            dx[L.x_v] = vr.xdot_v
            dx[L.xdot_v] = vr.xddot_v
        if outputs is not None:
            outputs["tau"] = tau
            outputs["F_hm"] = F_hm
            outputs["x_h"] = x_h
            outputs["F_L"] = fd.F_L
            outputs["F_R"] = fd.F_R
            outputs["dynamics"] = fd
        return dx

    def rk4_step(
        self, t: float, x: np.ndarray, u: np.ndarray, dt: float, outputs: dict | None = None
    ) -> np.ndarray:
        """One RK4 step of length dt [s] with u held (zero-order hold)."""
        k1 = self.derivative(t, x, u, outputs)
        k2 = self.derivative(t + 0.5 * dt, x + (0.5 * dt) * k1, u)
        k3 = self.derivative(t + 0.5 * dt, x + (0.5 * dt) * k2, u)
        k4 = self.derivative(t + dt, x + dt * k3, u)
        return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    # -- constraints ---------------------------------------------------------------------
    def lock_contacts(self, q: np.ndarray) -> dict[str, pin.SE3]:
        """Fix the phase's contacts where they are at q (used at the start and on a switch)."""
        self.contact_targets = constrained.contact_targets(self.exo, self.phase, q)
        return self.contact_targets

    def constraint_residual(self, x: np.ndarray) -> tuple[float, float]:
        """(position residual [m, rad], velocity residual |J_c v| [m/s, rad/s]) of the contacts."""
        L = self.layout
        q, v = x[L.q], x[L.v]
        idx = constrained._index(self.exo, self.phase)
        if idx.m == 0:
            return 0.0, 0.0
        model, data = self.exo.model, self.exo.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        r = np.empty(idx.m)
        constrained._residual(self.exo, idx, self.phase, self.contact_targets, r)
        J = constrained._stack_jacobian(self.exo, idx)
        return float(np.abs(r).max()), float(np.abs(J @ v).max())

    def project(self, x: np.ndarray) -> np.ndarray:
        """x with q closed onto the contacts and v projected (kinetic-energy metric)."""
        L = self.layout
        q, v = constrained.project_state(self.exo, self.phase, x[L.q], x[L.v], self.contact_targets)
        x = x.copy()
        x[L.q], x[L.v] = q, v
        return x

    def switch_phase(self, new_phase: Phase, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Change phase: lock the new contacts where they are, apply the plastic impact map
        and close the state. Returns (new state, impulse rows)."""
        L = self.layout
        old_targets = self.contact_targets or {}
        self.phase = new_phase
        q = x[L.q]
        pin.framesForwardKinematics(self.exo.model, self.exo.data, q)
        targets = {}
        for c in new_phase.contacts:  # keep contacts that stay locked where they were
            if c.frame in old_targets:
                targets[c.frame] = old_targets[c.frame]
            else:
                targets[c.frame] = pin.SE3(self.exo.data.oMf[self.exo.frame_id(c.frame)])
        self.contact_targets = targets
        imp = constrained.impact_map(self.exo, new_phase, q, x[L.v])
        x = x.copy()
        x[L.v] = imp.v_plus
        return self.project(x), imp.impulse


def static_initial_state(plant: Plant, q: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
    """Initial state at q (with v, default zero) whose chamber pressures hold the robot still.

    The joint torques solve ``B_r tau = G_r`` of the phase's reduced model (least-norm when
    overactuated), and the pressures come from
    :func:`exo_pin.hydraulics.equilibrium_pressures` (mean pressure (P_s + P_r) / 2).
    """
    v = np.zeros(plant.exo.model.nv) if v is None else np.asarray(v, dtype=float)
    red = constrained.reduced_model(plant.exo, plant.phase, q, v)
    tau = np.linalg.lstsq(red.B, red.G + red.C @ v[red.independent], rcond=None)[0]
    P1, P2 = equilibrium_pressures(plant.hydraulics, q[3:], tau)
    if plant.contact_targets is None:
        plant.lock_contacts(q)
    return plant.layout.pack(q, v, P1, P2)


# ----------------------------------------------------------------------------- options, log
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
    """

    duration: float
    dt: float = 1e-4
    control_period: float | None = None
    log_every: int = 1
    max_constraint_residual: float = 1e-6
    projection_tolerance: float = 1e-10
    true_velocity: bool = False
    progress: bool | None = None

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

    @property
    def steps_per_control(self) -> int:
        return 1 if self.control_period is None else round(self.control_period / self.dt)

    @property
    def n_steps(self) -> int:
        return round(self.duration / self.dt)


@dataclass
class SimulationLog:
    """Time series of a run, one row per logged sample. ``signals`` maps name -> array (n, ...).

    Standard signals: t [s], q (9), v (9), P1 (6), P2 (6) [Pa], u (6) [V], tau (6) [N m],
    F_hm (9) [N, N, N m] x 3, x_h (9) human poses, F_L (3), F_R (3) ground wrenches at the
    soles, phase (index into ``phase_names``), constraint_residual [m, rad], and whatever the
    controller reports in ``signals()``.
    """

    signals: dict[str, np.ndarray]
    phase_names: tuple[str, ...]
    n: int = 0
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name][: self.n]

    def __contains__(self, name: str) -> bool:
        return name in self.signals

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    def truncated(self) -> SimulationLog:
        """A copy holding only the rows filled so far."""
        return SimulationLog(
            {k: v[: self.n].copy() for k, v in self.signals.items()},
            self.phase_names,
            self.n,
            dict(self.meta),
        )

    def save_npz(self, path: str | Path) -> Path:
        """Save as a compressed npz (atomically); ``phase_names`` and ``meta`` (JSON) included."""
        import io

        buf = io.BytesIO()
        arrays = {k: v[: self.n] for k, v in self.signals.items()}
        arrays["phase_names"] = np.array(self.phase_names)
        arrays["meta_json"] = np.array(json.dumps(self.meta, default=_json_default))
        np.savez_compressed(buf, **arrays)
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load_npz(cls, path: str | Path) -> SimulationLog:
        """Read a log written by :meth:`save_npz`."""
        with np.load(path, allow_pickle=False) as z:
            signals = {k: z[k] for k in z.files if k not in ("phase_names", "meta_json")}
            names = tuple(str(s) for s in z["phase_names"])
            meta = json.loads(str(z["meta_json"]))
        n = len(signals["t"])
        return cls(signals, names, n, meta)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


@dataclass(frozen=True)
class SimulationResult:
    """A finished run: its log, summary metrics, wall time [s], the final state and where files went."""

    log: SimulationLog
    metrics: dict
    wall_time_s: float
    final_state: np.ndarray
    out_dir: Path | None = None


# ----------------------------------------------------------------------------- the loop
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
        x0: initial state (see :func:`static_initial_state`), constraint-consistent.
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
    n_samples = n_steps // n_ctrl
    n_log = n_samples // options.log_every + 1
    p = plant.hydraulics
    p_hi = p.supply_pressure + p.pressure_margin
    phase_names = tuple(ph.name for ph in ALL_PHASES)
    phase_index = {name: k for k, name in enumerate(phase_names)}

    def measure(t: float, x: np.ndarray, F_hm: np.ndarray) -> Measurement:
        return Measurement(
            t,
            x[L.q].copy(),
            x[L.P1].copy(),
            x[L.P2].copy(),
            np.array(F_hm, dtype=float),
            plant.phase.foot_switches or (False, False, False, False),
            plant.phase,
            x[L.v].copy() if options.true_velocity else None,
        )

    F0, _ = plant.interaction(0.0, x[L.q], x[L.v])
    m0 = measure(0.0, x, F0)
    context = ControllerContext(
        controller_exo or plant.exo,
        controller_hydraulics or plant.hydraulics,
        plant.phase,
        dt * n_ctrl,
        m0,
        dict(plant.contact_targets),
    )
    controller.reset(context)

    log: SimulationLog | None = None
    outputs: dict = {}
    meta = {
        "dt_s": dt,
        "duration_s": options.duration,
        "control_period_s": dt * n_ctrl,
        "log_every": options.log_every,
        "controller": getattr(controller, "name", type(controller).__name__),
        "initial_phase": plant.phase.name,
    }

    def new_log(sample_signals: Mapping[str, np.ndarray]) -> SimulationLog:
        shapes = {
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
        signals = {k: np.full((n_log, *s), np.nan) for k, s in shapes.items()}
        signals["phase"] = np.zeros(n_log, dtype=np.int8)
        for k, val in sample_signals.items():
            signals[k] = np.full((n_log, *np.shape(val)), np.nan)
        return SimulationLog(signals, phase_names, 0, meta)

    def record(t, x, u, residual):
        nonlocal log
        extra = controller.signals() if hasattr(controller, "signals") else {}
        if log is None:
            log = new_log(extra)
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
        s["phase"][k] = phase_index.get(plant.phase.name, -1)
        s["constraint_residual"][k] = residual
        for name, val in extra.items():
            s[name][k] = val
        log.n = k + 1

    def fail(err: SimulationError) -> SimulationError:
        saved = None
        if log is not None:
            log.meta["failed"] = str(err)
            log.meta["failed_at_s"] = err.t
            if out_dir is not None:
                saved = log.save_npz(out_dir / "log.npz")
                metrics = _basic_metrics(log, time.perf_counter() - wall0)
                metrics["error"] = str(err)
                atomic_write_text(
                    out_dir / "metrics.json", json.dumps(metrics, indent=2, default=_json_default)
                )
        return err.with_log(log.truncated() if log is not None else None, saved)

    bar = _progress_bar(n_steps, options.progress)
    wall0 = time.perf_counter()
    u = np.zeros(6)
    residual = 0.0
    t = 0.0
    sample = 0
    try:
        for step in range(n_steps):
            t = step * dt
            if step % n_ctrl == 0:
                F_now, _ = plant.interaction(t, x[L.q], x[L.v])
                u = np.array(controller.step(t, measure(t, x, F_now)), dtype=float)
                if u.shape != (6,) or not np.isfinite(u).all():
                    raise NonFiniteStateError(
                        f"controller returned a non-finite or mis-shaped command {u} at t={t:.4f} s", t
                    )
                want = sample % options.log_every == 0
                sample += 1
            else:
                want = False
            x_next = plant.rk4_step(t, x, u, dt, outputs if want else None)
            if want:  # the sample at t: state, command and outputs at the start of the step
                record(t, x, u, residual)
            x = x_next
            # -- invariants
            if not np.isfinite(x).all():
                raise NonFiniteStateError(f"state became non-finite at t={t + dt:.4f} s (divergence)", t + dt)
            P1, P2 = x[L.P1], x[L.P2]
            if P1.min() < 0.0 or P2.min() < 0.0 or P1.max() > p_hi or P2.max() > p_hi:
                bad = [
                    f"{name}[{j}]={val[j]:.3e} Pa"
                    for name, val in (("P1", P1), ("P2", P2))
                    for j in range(6)
                    if val[j] < 0.0 or val[j] > p_hi
                ]
                raise PressureOutOfRangeError(
                    f"chamber pressure out of [0, {p_hi:.3e}] Pa at t={t + dt:.4f} s: {', '.join(bad)}",
                    t + dt,
                )
            pos_res, vel_res = plant.constraint_residual(x)
            residual = pos_res
            if pos_res > options.max_constraint_residual:
                raise ConstraintDriftError(
                    f"constraint residual {pos_res:.3e} m/rad > {options.max_constraint_residual:.1e} "
                    f"at t={t + dt:.4f} s (phase {plant.phase.name})",
                    t + dt,
                )
            if pos_res > options.projection_tolerance or vel_res > options.projection_tolerance:
                x = plant.project(x)
            if supervisor is not None:
                new_phase = supervisor.phase(t + dt, plant, x)
                if new_phase is not plant.phase:
                    x, _ = plant.switch_phase(new_phase, x)
            if bar is not None:
                bar.update(1)
    except SimulationError as err:
        raise fail(err) from None
    except KeyboardInterrupt:
        raise fail(SimulationInterrupted(f"interrupted at t={t:.4f} s", t)) from None
    except ExoPinError as err:  # closure failure, singular constraint, ...
        raise fail(SimulationError(f"{type(err).__name__} at t={t:.4f} s: {err}", t)) from err
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0
    if log is None:
        raise ParameterError("options.duration is shorter than one control period: nothing was simulated")
    metrics = _basic_metrics(log, wall)
    if extra_metrics is not None:
        metrics.update(extra_metrics(log))
    if out_dir is not None:
        log.save_npz(out_dir / "log.npz")
        atomic_write_text(out_dir / "metrics.json", json.dumps(metrics, indent=2, default=_json_default))
    return SimulationResult(log.truncated(), metrics, wall, x, out_dir)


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


def _basic_metrics(log: SimulationLog, wall: float) -> dict:
    t = log["t"]
    F = log["F_hm"]
    duration = float(t[-1] - t[0]) if log.n > 1 else 0.0
    return {
        "samples": int(log.n),
        "simulated_s": duration,
        "wall_time_s": wall,
        "real_time_factor": duration / wall if wall > 0 else math.inf,
        "force_rms": np.sqrt(np.nanmean(F**2, axis=0)).tolist() if log.n else [],
        "force_max": np.nanmax(np.abs(F), axis=0).tolist() if log.n else [],
        "constraint_residual_max": float(np.nanmax(log["constraint_residual"])) if log.n else 0.0,
        "pressure_min_Pa": float(min(np.nanmin(log["P1"]), np.nanmin(log["P2"]))) if log.n else 0.0,
        "pressure_max_Pa": float(max(np.nanmax(log["P1"]), np.nanmax(log["P2"]))) if log.n else 0.0,
        "phases": sorted({log.phase_names[i] for i in log["phase"] if i >= 0}),
    }


def with_duration(options: SimulationOptions, duration: float) -> SimulationOptions:
    """The same options with another duration [s]."""
    return replace(options, duration=duration)
