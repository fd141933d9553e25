"""The exoskeleton plant: rigid body in a phase, hydraulic cylinders, interface to the human.

State layout (one flat vector, :class:`StateLayout`): ``q`` (9), ``v`` (9), ``P1`` (6),
``P2`` (6), and, when the valve dynamics are on, the spool ``x_v`` (6) and its rate (6), and
when the chambers cavitate (``HydraulicParameters.cavitation``, on in the packaged file) the
void volumes of the cap and rod chambers ``void1``, ``void2`` (6 each). ``q, v`` satisfy the
phase's constraints.

Each plant step is one fixed-step RK4 step (dt, default 1e-4 s) of

    q' = v,   v' = q'' from the phase's KKT forward dynamics with the cylinder torques
    tau = (P1 A1 - P2 A2) dx_L/dq - b_v h^2 q' (Eq. 30, viscous piston friction) and the
    interface wrench F_hm = K (x_h - x_e) + B (x_h' - x_e') (Eq. 28),
    P1', P2' from the chamber equations (Eq. 27; with cavitation, a chamber with an open void
    holds at P_v and its void takes the flow: :func:`~exo_pin.hydraulics.chamber_derivatives`),

with the valve command u held constant over the step (zero-order hold). With cavitation each
step ends with :func:`~exo_pin.hydraulics.cavitation_split` (pressures >= P_v, voids >= 0,
the oil content kept), on both backends.

One backend seam, chosen at construction (``Plant(backend=...)``):

- ``"compiled"`` (the default): the kernels of :mod:`exo_pin._kernels` — on the exoskeleton a
  whole RK4 step in one compiled call on the planar rigid-body kernel, and the simulator's
  step (RK4, invariants, constraint residual, the next interface wrench) in one; see
  :mod:`exo_pin._kernels.plant_backend` for what it takes and refuses (a refused set-up is a
  ParameterError at construction or at the phase switch, never a silent change of path);
- ``"reference"``: the plain composition of the public functions
  (:func:`~exo_pin.hydraulics.joint_torques`, :func:`~exo_pin.interface.interaction_wrench`,
  :func:`~exo_pin.constrained.forward_dynamics`, ...).

Ground contact, chosen at construction (``Plant(contact=...)``):

- ``None`` (the paper's model, the default): the phase's contacts are locked; a supervisor
  switches the phase (:meth:`Plant.switch_phase`);
- a :class:`~exo_pin.contact.UnilateralContact`: the plant decides its contact state every
  step — heel and toe points open, sticking or sliding (DESIGN.md section 10). Transitions are
  located at step boundaries: at the start of a step, the first RK4 stage's contact forces are
  checked (a pulling point, a sticking foot outside its friction cone); when they fail, the
  consistent state is searched (:meth:`~exo_pin.contact.UnilateralContact.resolve`) and the
  step is redone in it (a release or a slide starts up to one step late, ~1e-4 s). At the end
  of a step, an open point below the ground closes (touchdown: the new contacts are locked on
  the ground, the plastic impact map is applied and the state is closed onto them, which
  removes the penetration, at most the point's speed times dt: 0.1 mm at 1 m/s;
  :attr:`Plant.penetration_max` records it) and a sliding foot whose slip velocity reversed
  sticks. A step without an event costs the contact check only (no extra evaluation); an
  event costs one KKT solve per state tried and a redone step.

Both agree to round-off (tests hold them to 1e-9, also over short closed-loop runs). Where a
kernel cannot finish an evaluation (a non-finite value, a singular KKT system, a time outside
the human's grid, a malformed argument), the compiled plant evaluates the same call on the
reference path, which raises the documented error (the ``reference_*`` methods are that path,
on either backend).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from . import constrained
from ._kernels.plant_backend import CompiledPlant, StepOutcome
from .contact import ContactState, UnilateralContact
from .exceptions import ParameterError
from .hydraulics import (
    HydraulicParameters,
    cavitation_split,
    chamber_derivatives,
    equilibrium_pressures,
    friction_torques,
    joint_torques,
    pressure_derivatives,
    valve_derivatives,
)
from .interface import InterfaceParameters, exo_interaction_state, interaction_wrench
from .model import ExoModel
from .phases import Phase

__all__ = [
    "BACKENDS",
    "HumanMotionLike",
    "Plant",
    "StateLayout",
    "StepOutcome",
    "static_initial_state",
]

#: The plant's backends (``Plant(backend=...)``).
BACKENDS = ("compiled", "reference")


@dataclass(frozen=True)
class StateLayout:
    """Slices of the flat state vector: q, v (nv each), P1, P2 (6 each), valve (6 + 6,
    optional), the chambers' void volumes [m^3] (6 + 6, with cavitation)."""

    nq: int = 9
    nv: int = 9
    valve_dynamics: bool = False
    cavitation: bool = False

    @property
    def size(self) -> int:
        return self.nq + self.nv + 12 + (12 if self.valve_dynamics else 0) + (12 if self.cavitation else 0)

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

    @property
    def void1(self) -> slice:
        """The cap chambers' void volumes [m^3] (with cavitation)."""
        s = self.nq + self.nv + 12 + (12 if self.valve_dynamics else 0)
        return slice(s, s + 6)

    @property
    def void2(self) -> slice:
        """The rod chambers' void volumes [m^3] (with cavitation)."""
        s = self.nq + self.nv + 18 + (12 if self.valve_dynamics else 0)
        return slice(s, s + 6)

    def pack(self, q, v, P1, P2, x_v=None, xdot_v=None, void1=None, void2=None) -> np.ndarray:
        """One state vector from its parts (valve and void parts default to zero)."""
        parts = [q, v, P1, P2]
        if self.valve_dynamics:
            parts += [np.zeros(6) if x_v is None else x_v, np.zeros(6) if xdot_v is None else xdot_v]
        if self.cavitation:
            parts += [np.zeros(6) if void1 is None else void1, np.zeros(6) if void2 is None else void2]
        return np.concatenate([np.asarray(p, dtype=float) for p in parts])


class HumanMotionLike(Protocol):
    """The human's prescribed motion: ``at(t)`` -> an object with ``poses`` and ``velocities`` (9,)."""

    def at(self, t: float) -> Any: ...


class Plant:
    """The exoskeleton plant: rigid body in a phase, cylinders, interface to the human.

    Args:
        exo: the plant's rigid-body model (may differ from the controller's, e.g. a payload).
        hydraulics: the plant's cylinder parameters.
        phase: the initial walking phase.
        human: the human's prescribed motion (``at(t)``), or None for no interaction.
        interface: interface parameters (:class:`~exo_pin.interface.InterfaceParameters`);
            None for the default stiffness when a human is given.
        contact_targets: the locked contacts' poses (frame -> pinocchio.SE3); default: where
            the contacts are in the initial state (see :meth:`lock_contacts`).
        disturbance: reserved for a generalized-force disturbance ``t -> (9,)``; not supported
            yet (a ParameterError).
        backend: ``"compiled"`` (default) or ``"reference"``; see the module docstring.
        contact: None (the paper's phase-locked contact, default) or a
            :class:`~exo_pin.contact.UnilateralContact` on ``exo``; with it the initial
            contact state is ``phase``'s foot-switch pattern, all points sticking.
        foot_loads: the wearer's weight on the foot plates, an object with ``at(t) ->``
            :class:`~exo_pin.human.wearer.FootPlateLoads` (e.g.
            :class:`~exo_pin.human.wearer.WearerLoad`); None for none. Needs a human. The loads
            act on the feet at the wearer's centre of pressure (DESIGN.md section 10); they are
            not part of the measured interaction wrench F_hm.

    Attributes:
        contact_state: the unilateral contact state (None for the phase-locked contact).
        contact_events: (t [s], the new state's label) of every contact change.
        penetration_max: the deepest an open point went below the ground before it closed [m].
        ground_loads: the ground's force on each contact point at the start of the last step
            (:class:`~exo_pin.contact.PointLoads`: what load cells under the soles read), or
            None (the phase-locked contact, or before the first step).

    Raises:
        ParameterError: an unknown backend, a disturbance, or a set-up the compiled backend
            cannot take (the message says what to use instead).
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
        backend: str = "compiled",
        contact: UnilateralContact | None = None,
        foot_loads=None,
    ):
        if backend not in BACKENDS:
            raise ParameterError(f"Plant: backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
        if disturbance is not None:
            raise ParameterError("Plant: generalized-force disturbances are not supported yet")
        self.exo = exo
        self.hydraulics = hydraulics
        self.phase = phase
        self.human = human
        if human is not None and interface is None:
            interface = InterfaceParameters()
        self.interface = interface
        self.contact_targets = dict(contact_targets) if contact_targets is not None else None
        self.disturbance = None
        self.layout = StateLayout(
            exo.model.nq, exo.model.nv, hydraulics.valve_dynamics, hydraulics.cavitation
        )
        self.backend = backend
        self.foot_loads = foot_loads
        self._plate = None
        if foot_loads is not None:
            if human is None:
                raise ParameterError("Plant: foot_loads need a human (the wearer's motion)")
            from .human.wearer import PlateWrench

            self._plate = PlateWrench(exo)
        self._zero_F = np.zeros(9)
        self.contact = contact
        self.contact_state: ContactState | None = None
        self.contact_events: list[tuple[float, str]] = []
        self.penetration_max = 0.0
        self.ground_loads = None
        if contact is not None:
            if not isinstance(contact, UnilateralContact):
                raise ParameterError(
                    f"Plant: contact: expected None or a UnilateralContact, got {type(contact).__name__}"
                )
            if contact.robot is not exo:
                raise ParameterError(
                    "Plant: contact: the UnilateralContact must be built on the plant's model"
                )
            self.contact_state = contact.state_of(phase)
            self.phase = contact.phase_of(self.contact_state)
        self._outputs: dict = {}
        self._compiled = CompiledPlant(self) if backend == "compiled" else None

    @property
    def compiled(self) -> CompiledPlant | None:
        """The compiled backend (None with ``backend="reference"``)."""
        return self._compiled

    @property
    def decides_contacts(self) -> bool:
        """Whether the plant decides its contacts (unilateral) rather than a supervisor."""
        return self.contact is not None

    def foot_switches(self) -> tuple[bool, bool, bool, bool]:
        """(left heel, left toe, right heel, right toe) in contact, as the exoskeleton's foot
        switches read them: the contact state's points (unilateral), or the phase's pattern."""
        if self.contact_state is not None:
            return self.contact_state.foot_switches  # type: ignore[return-value]
        return self.phase.foot_switches or (False, False, False, False)

    def signals(self) -> dict[str, np.ndarray]:
        """The plant's own signals for the log: ``contact_state`` (4,) per point OPEN 0,
        STICK 1, SLIDE 2 (:mod:`exo_pin.contact`) with the unilateral contact; else none."""
        if self.contact_state is None:
            return {}
        return {"contact_state": np.array(self.contact_state.point_modes, dtype=float)}

    # -- pieces of the right-hand side -------------------------------------------------
    def interaction(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Interface wrench F_hm (9,) [N, N m] on the exoskeleton and the human's poses (9,)
        (or None without a human) at t [s], q (9,), v (9,)."""
        if self.human is None:
            return self._zero_F, None
        if self._compiled is not None:
            out = self._compiled.interaction(t, q, v)
            if out is not None:
                return out
        return self.reference_interaction(t, q, v)

    def reference_interaction(self, t: float, q: np.ndarray, v: np.ndarray):
        """:meth:`interaction` on the reference path."""
        if self.human is None:
            return self._zero_F, None
        h = self.human.at(t)
        e = exo_interaction_state(self.exo, q, v)
        return interaction_wrench(self.interface, h.poses, h.velocities, e.poses, e.velocities), h.poses

    def derivative(self, t: float, x: np.ndarray, u: np.ndarray, outputs: dict | None = None) -> np.ndarray:
        """State derivative at (t [s], x) under valve command u (6,) [V]. Fills ``outputs``
        (tau, F_hm, x_h, F_L, F_R, dynamics) when given."""
        if self._compiled is not None:
            dx = self._compiled.derivative(t, x, u, outputs)
            if dx is not None:
                return dx
        return self.reference_derivative(t, x, u, outputs)

    def reference_derivative(
        self, t: float, x: np.ndarray, u: np.ndarray, outputs: dict | None = None
    ) -> np.ndarray:
        """:meth:`derivative` on the reference path: the plain composition of the public functions."""
        L, p = self.layout, self.hydraulics
        q, v = x[L.q], x[L.v]
        P1, P2 = x[L.P1], x[L.P2]
        qj, vj = q[3:], v[3:]
        x_v = x[L.x_v] if L.valve_dynamics else u
        tau = joint_torques(p, qj, P1, P2) + friction_torques(p, qj, vj)  # Eq. 30: tau = h P_L - B q'
        F_hm, x_h = self.reference_interaction(t, q, v) if self.human is not None else (self._zero_F, None)
        fd = constrained.forward_dynamics(self.exo, self.phase, q, v, tau, self.dynamic_wrench(t, q, v, F_hm))
        dx = np.empty_like(x)
        if L.cavitation:
            rates = chamber_derivatives(p, qj, vj, P1, P2, x_v, x[L.void1], x[L.void2])
            dx[L.void1] = rates.void1_dot
            dx[L.void2] = rates.void2_dot
        else:
            rates = pressure_derivatives(p, qj, vj, P1, P2, x_v)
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

    def dynamic_wrench(self, t: float, q: np.ndarray, v: np.ndarray, F_hm: np.ndarray) -> np.ndarray:
        """The wrenches at back and cuffs [N, N m] (9,) that act on the rigid body at (t, q):
        the interface's F_hm plus, with foot loads, the wearer's weight on the plates expressed
        at the cuffs (:class:`exo_pin.human.wearer.PlateWrench`)."""
        if self.foot_loads is None:
            return F_hm
        return F_hm + self._plate(q, self.foot_loads.at(t))

    def rk4_step(
        self, t: float, x: np.ndarray, u: np.ndarray, dt: float, outputs: dict | None = None
    ) -> np.ndarray:
        """One RK4 step of length dt [s] from (t, x) with u held (zero-order hold); ``outputs``
        (as :meth:`derivative`) are those of the first stage."""
        if self._compiled is not None:
            out = self._compiled.rk4_step(t, x, u, dt, outputs)
            if out is not None:
                return out
        return self.reference_rk4_step(t, x, u, dt, outputs)

    def reference_rk4_step(
        self, t: float, x: np.ndarray, u: np.ndarray, dt: float, outputs: dict | None = None
    ) -> np.ndarray:
        """:meth:`rk4_step` on the reference path (with cavitation, the result's chambers made
        consistent by :func:`~exo_pin.hydraulics.cavitation_split`)."""
        d = self.reference_derivative
        k1 = d(t, x, u, outputs)
        k2 = d(t + 0.5 * dt, x + (0.5 * dt) * k1, u)
        k3 = d(t + 0.5 * dt, x + (0.5 * dt) * k2, u)
        k4 = d(t + dt, x + dt * k3, u)
        x_next = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        L = self.layout
        if L.cavitation:
            c = cavitation_split(
                self.hydraulics, x_next[L.q][3:], x_next[L.P1], x_next[L.P2], x_next[L.void1], x_next[L.void2]
            )
            x_next[L.P1], x_next[L.P2], x_next[L.void1], x_next[L.void2] = c
        return x_next

    def advance(
        self, t: float, t_next: float, x: np.ndarray, u: np.ndarray, dt: float, outputs: dict | None = None
    ) -> StepOutcome:
        """The simulator's plant step (what :func:`exo_pin.sim.simulate` calls): one RK4 step
        of dt [s] from (t, x) under u, then at the new state what the loop checks — finiteness,
        the pressure range, the constraint residuals — and the interface wrench at t_next (the
        next control sample's time) when the backend gets it for free. With the unilateral
        contact it also decides the contact state (see the module docstring).

        A subclass that changes the dynamics overrides this (or :meth:`rk4_step`, with
        ``backend="reference"``, whose advance is built on it).
        """
        if self.contact is not None:
            return self._advance_unilateral(t, t_next, x, u, dt, outputs)
        return self._step(t, t_next, x, u, dt, outputs)

    def _step(self, t, t_next, x, u, dt, outputs) -> StepOutcome:
        """:meth:`advance` in the current contacts."""
        if self._compiled is not None:
            out = self._compiled.advance(t, t_next, x, u, dt, outputs)
            if out is not None:
                return out
        return self.outcome(self.rk4_step(t, x, u, dt, outputs))

    def outcome(self, x_next: np.ndarray) -> StepOutcome:
        """The StepOutcome of a state x_next (n,) reached without the simulator step's kernel
        (no next wrench): finiteness, pressure range, constraint residuals."""
        L = self.layout
        P1, P2 = x_next[L.P1], x_next[L.P2]
        pos, vel = self.constraint_residual(x_next)
        return StepOutcome(
            x_next,
            None,
            bool(np.isfinite(x_next).all()),
            float(min(P1.min(), P2.min())),
            float(max(P1.max(), P2.max())),
            pos,
            vel,
        )

    def _stage_outputs(self, outputs: dict | None):
        """(lambda, tau, F_hm) at the start of the last step: the kernel's, or ``outputs``'."""
        if self._compiled is not None:
            got = self._compiled.stage_outputs()
            if got is not None and outputs is None:
                return got
        fd = outputs["dynamics"]
        return fd.contact_forces, outputs["tau"], outputs["F_hm"]

    def _advance_unilateral(self, t, t_next, x, u, dt, outputs) -> StepOutcome:
        contact, L = self.contact, self.layout
        q, v = x[L.q], x[L.v]
        for _ in range(8):  # each pass either keeps the state or moves to a consistent one
            outs = outputs
            if outs is None and (self._compiled is None or self._compiled.stage_outputs() is None):
                outs = self._outputs
            step = self._step(t, t_next, x, u, dt, outs)
            lam, tau, F_hm = self._stage_outputs(outs)
            state = self.contact_state
            self.ground_loads = contact.loads_from_multipliers(state, np.asarray(lam))
            if contact.admissible(state, self.ground_loads):
                break
            found = contact.resolve(state, q, v, np.array(tau), self.dynamic_wrench(t, q, v, np.array(F_hm)))
            if not found.changed:
                break
            self._enter_contact_state(t, found.state, x, impact=False)
        x_next = step.x
        if not step.finite:
            return step
        state = self.contact_state
        new = contact.touchdowns(state, contact.point_positions(x_next[L.q]))
        if any(f.slip for f in new.feet):
            new = contact.slip_stops(new, contact.point_velocities(x_next[L.q], x_next[L.v]))
        if new == state:
            return step
        heights = contact.point_positions(x_next[L.q])[:, 1]
        closed = [
            j
            for j, (a, b) in enumerate(zip(state.foot_switches, new.foot_switches, strict=True))
            if b and not a
        ]
        if closed:
            self.penetration_max = max(self.penetration_max, float(-min(heights[closed].min(), 0.0)))
        return self.outcome(self._enter_contact_state(t + dt, new, x_next, impact=True))

    def _enter_contact_state(
        self, t: float, state: ContactState, x: np.ndarray, *, impact: bool
    ) -> np.ndarray:
        """Move to a contact state at x: its contacts locked (:meth:`UnilateralContact.targets`),
        with ``impact`` the plastic impact map and closure; returns the state vector."""
        L = self.layout
        contact = self.contact
        old_phase, old_targets = self.phase, self.contact_targets or {}
        self.contact_targets = contact.targets(state, old_phase, old_targets, x[L.q])
        self.phase = contact.phase_of(state)
        self.contact_state = state
        if self._compiled is not None:
            self._compiled.ensure()
        self.contact_events.append((float(t), self.phase.name))
        if not impact:
            return x
        imp = constrained.impact_map(self.exo, self.phase, x[L.q], x[L.v])
        x = x.copy()
        x[L.v] = imp.v_plus
        return self.project(x)

    # -- constraints ---------------------------------------------------------------------
    def lock_contacts(self, q: np.ndarray) -> dict[str, pin.SE3]:
        """Fix the phase's contacts where they are at q (used at the start and on a switch)."""
        self.contact_targets = constrained.contact_targets(self.exo, self.phase, q)
        return self.contact_targets

    def constraint_residual(self, x: np.ndarray) -> tuple[float, float]:
        """(position residual [m, rad], velocity residual |J_c v| [m/s, rad/s]) of the contacts."""
        if self._compiled is not None:
            out = self._compiled.constraint_residual(x)
            if out is not None:
                return out
        return self.reference_constraint_residual(x)

    def reference_constraint_residual(self, x: np.ndarray) -> tuple[float, float]:
        """:meth:`constraint_residual` on the reference path."""
        L = self.layout
        q, v = x[L.q], x[L.v]
        pd = constrained.phase_data(self.exo, self.phase)
        if pd.m == 0:
            return 0.0, 0.0
        model, data = self.exo.model, self.exo.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        r = np.empty(pd.m)
        pd.constraint_residual(self.exo, self.contact_targets, r)
        J = pd.constraint_jacobian(self.exo)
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
        and close the state. Returns (new state, impulse rows).

        Raises:
            ParameterError: the compiled backend cannot take the new phase (the plant keeps
                its old phase).
        """
        if self.contact is not None:
            raise ParameterError(
                "Plant.switch_phase: a plant with unilateral contact decides its own contacts"
            )
        L = self.layout
        old_phase, old_targets = self.phase, self.contact_targets or {}
        self.phase = new_phase
        if self._compiled is not None:
            try:
                self._compiled.ensure()
            except ParameterError:
                self.phase = old_phase
                raise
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


def static_initial_state(
    plant: Plant, q: np.ndarray, v: np.ndarray | None = None, acceleration: np.ndarray | None = None
) -> np.ndarray:
    """Initial state at q (with v, default zero) whose chamber pressures hold the robot still
    — or, given ``acceleration``, give it that acceleration.

    The joint torques solve ``B_r tau = M_r a_ind + C_r v_ind + G_r`` of the phase's reduced
    model (least-norm when overactuated; a = 0 by default), and the pressures come from
    :func:`exo_pin.hydraulics.equilibrium_pressures` (mean pressure (P_s + P_r) / 2). A run
    that starts in motion (e.g. mid-stride) starts without a torque step when given the
    motion's acceleration q'' [m/s^2, rad/s^2], shape (nv,).
    """
    v = np.zeros(plant.exo.model.nv) if v is None else np.asarray(v, dtype=float)
    red = constrained.reduced_model(plant.exo, plant.phase, q, v)
    rhs = red.G + red.C @ v[red.independent]
    if acceleration is not None:
        rhs = rhs + red.M @ np.asarray(acceleration, dtype=float)[red.independent]
    tau = np.linalg.lstsq(red.B, rhs, rcond=None)[0]
    P1, P2 = equilibrium_pressures(plant.hydraulics, q[3:], tau)
    if plant.contact_targets is None:
        plant.lock_contacts(q)
    return plant.layout.pack(q, v, P1, P2)
