"""C2: the MIMO adaptive robust backstepping controller (paper Eqs. 39-45), any phase.

Written once against a phase's reduced model (:func:`exo_pin.constrained.reduced_model`),
so the same code controls single support, double support, heel strike and toe off: only
the torque allocation differs (square solve, the paper's ratio rule, or a QP).

Per sample, with ``ind`` the phase's independent coordinates:

1. Velocity observer (Eqs. 41-42, implementable form, see below): ``y, w`` estimate
   ``q_ind`` and ``q'_ind``.
2. ``z2 = q_ind - q_d``, ``q'_r = q'_d - K2 z2``, ``z3 = q'_ind - q'_r`` (Eq. 39), with the
   observer's velocity.
3. Virtual torque ``tau_d = M q''_r + C q'_r + G + B q'_r - Delta3 - J_hm^T F_hm - K3 z3``
   (Eq. 39); ``B q'_r`` is the cylinders' viscous friction seen in the reduced coordinates.
4. Allocation ``B_r h P_Ld = tau_d`` (Eq. 40; :mod:`exo_pin.control.allocation`).
5. ``z4 = P_L - P_Ld``; desired flow ``Q_Ld = (P'_Ldc + beta q_v q'_j - Delta4 - L - h B_r^T z3 -
   K4 z4) / beta`` (Eq. 43) and valve voltage ``u = Q_Ld / K_q`` (Eq. 45), the chamber
   pressure drops of K_q chosen by the sign of Q_Ld. ``L`` is the valve's null-leakage part
   of P_L' (its flow-pressure coefficient K_c,
   :attr:`~exo_pin.hydraulics.LumpedTerms.null_leakage`): C2 inverts the valve law it knows,
   with k_q, "the estimates of system parameters set to the real values" (§4.1); the
   cylinder's internal leakage C_t stays part of the lumped disturbance Delta4 (the paper's
   D31, D32). Measured: without L the valve's null leakage makes the one-step walk end in an
   allocation failure at the LTO switch (0.58 s); with the C_t term in L as well, the
   three-step walk's feet pull on the ground (down to -109 N, 20 samples); with L as it is,
   neither (+8.4 N).

Choices the paper leaves open (DESIGN.md section 7), made here:

- ``P'_Ldc`` is the backward difference of P_Ld over one sample (it contains the calculable
  part and, to first order, the rest); no directional difference.
- Observer: the paper's Eq. 42 feeds back ``e_o2``, which contains the unmeasured velocity.
  We keep its structure — the reduced model driven by the measured load pressures and
  interaction forces, corrected by the position error — as a Luenberger observer:
  ``y' = w + L1 e``, ``w' = M^-1 (B_r h P_L + J_hm^T F_hm - C w - G - B w) + L2 e``,
  ``e = q_ind - y``, with ``L1 = 2 w_o``, ``L2 = w_o^2`` (w_o = the paper's K_o1), so that with
  an exact model the error obeys ``e'' + 2 w_o e' + w_o^2 e = 0``. Forward-Euler at the
  sampling period.
- Parameter adaptation (Eq. 44) is available for the lumped disturbances Delta3 (k) and
  Delta4 (6) with projection bounds; the rates are zero by default, as in the paper.
- The robust terms are the linear ones (K3 z3, K4 z4): the paper's nonlinear robust terms
  and the ``g ||Gamma phi||^2`` gain boosts are zero with zero adaptation rates.

Gains (the paper's §4.1): left support K2 = 40, K3 = 100, K4 = 100, K_o1 = 40; double
support K2 = 320, K3 = 800, K4 = 800, K_o1 = 320.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import _validate, constrained
from .._kernels import arc as _ka
from .._kernels.arc import arc_after_allocation, arc_before_allocation
from ..exceptions import ParameterError
from ..hydraulics import load_force, lumped_terms, moment_arm, reduced_friction_matrix
from ..phases import Phase
from .adaptation import ProjectedEstimate
from .allocation import ContactAllocation
from .controller import ControllerContext, DesiredMotion, Measurement

__all__ = ["ARCGains", "AdaptiveRobustLowLevel", "VirtualTorqueTerms", "virtual_torque_terms"]


#: C2's backends (``AdaptiveRobustLowLevel(backend=...)``).
BACKENDS = ("compiled", "reference")


@dataclass(frozen=True)
class ARCGains:
    """C2 gains (scalars apply to every component).

    Attributes:
        K2: position feedback [1/s]. K3: velocity-error feedback [N m s/rad].
        K4: load-force feedback [1/s]. observer_bandwidth: w_o [rad/s] (the paper's K_o1).
        disturbance_rate: adaptation rate of Delta3 [N m/(rad s)... per unit z3]; 0 = off.
        pressure_disturbance_rate: adaptation rate of Delta4; 0 = off.
        disturbance_bound: |Delta3| bound [N m]; pressure_disturbance_bound: |Delta4| [N/s].
        allocation: "auto" (square when k = 6, the ratio rule in double support, else QP),
            "ratio" or "qp".
        contact: contact-aware allocation (:class:`~exo_pin.control.allocation.ContactAllocation`):
            every overactuated phase allocates by the QP with contact-feasibility rows (the
            predicted normal ground forces stay >= a margin; the ratio rule stays the objective
            in double support); single support (square) is unchanged. None (the default): off.
        impact_observer: on entering this phase, pass the velocity estimate through the
            phase's plastic impact map (:func:`~exo_pin.constrained.impact_map`, what the plant
            does to the true velocity when a contact locks) before seeding the observer; else
            the estimate is only projected onto the new constraints by S. Default False.
        swing_ground_known: in this phase, the ground's measured force on the points of a
            foot the phase holds in the air (``Measurement.ground_loads``, a toe that grazes
            the ground after toe off) is a known external wrench of the dynamics (observer,
            Eq. 39, allocation), as the plates' loads are
            (:class:`~exo_pin.contact.sensing.SwingGroundWrench`). Default False (the paper's
            C2: a swing foot is free).
    """

    K2: float = 40.0
    K3: float = 100.0
    K4: float = 100.0
    observer_bandwidth: float = 40.0
    disturbance_rate: float = 0.0
    pressure_disturbance_rate: float = 0.0
    disturbance_bound: float = 200.0
    pressure_disturbance_bound: float = 1e7
    allocation: str = "auto"
    contact: ContactAllocation | None = None
    impact_observer: bool = False
    swing_ground_known: bool = False

    def __post_init__(self):
        for name in (
            "K2",
            "K3",
            "K4",
            "observer_bandwidth",
            "disturbance_bound",
            "pressure_disturbance_bound",
        ):
            _validate.gains("ARCGains", name, getattr(self, name), allow_zero=False)
        for name in ("disturbance_rate", "pressure_disturbance_rate"):
            _validate.gains("ARCGains", name, getattr(self, name))
        if self.allocation not in ("auto", "square", "ratio", "qp"):
            raise ParameterError(
                f"ARCGains.allocation: expected 'auto', 'square', 'ratio' or 'qp', got {self.allocation!r}"
            )
        for name in ("impact_observer", "swing_ground_known"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"ARCGains.{name}: expected True or False, got {getattr(self, name)!r}")
        if self.contact is not None and not isinstance(self.contact, ContactAllocation):
            raise ParameterError(
                f"ARCGains.contact: expected a ContactAllocation or None, got {self.contact!r}"
            )

    @classmethod
    def paper(cls, phase_name: str) -> ARCGains:
        """The paper's C2 gains for ``"LSP"`` (single support) or ``"DSP"`` (double support)."""
        if phase_name.upper() == "DSP":
            return cls(K2=320.0, K3=800.0, K4=800.0, observer_bandwidth=320.0)
        return cls()


class AdaptiveRobustLowLevel:
    """C2 as a low-level controller of :class:`~exo_pin.control.controller.CascadeController`.

    Args:
        gains: a fixed gain set, or a mapping phase name -> gains (``"default"`` for the rest);
            default: the paper's gains for double support in DSP and left support elsewhere.
        backend: ``"compiled"`` (default) or ``"reference"``. Compiled, a phase whose
            allocation is square or the ratio rule runs one compiled call per sample on a
            planar model (``exo_pin._kernels.arc.c2_tick``: reduced model, observer,
            allocation, adaptation, valve law); a phase allocated by a QP (proxsuite, called
            from Python) runs compiled kernels before and after it
            (:func:`~exo_pin._kernels.arc.arc_before_allocation`, ``arc_after_allocation``) —
            which form a phase takes follows from its gains' allocation mode. Reference: the
            numpy transcription of Eqs. 39-45 with
            :func:`~exo_pin.constrained.reduced_model_reference`. Tests hold them together.
    """

    name = "C2"

    def __init__(self, gains: ARCGains | Mapping[str, ARCGains] | None = None, *, backend: str = "compiled"):
        if backend not in BACKENDS:
            raise ParameterError(
                f"AdaptiveRobustLowLevel: backend: expected one of {', '.join(BACKENDS)}, got {backend!r}"
            )
        self.backend = backend
        if gains is None:
            gains = {"DSP": ARCGains.paper("DSP"), "default": ARCGains.paper("LSP")}
        self._gain_table = gains if isinstance(gains, Mapping) else {"default": gains}
        #: whether any phase counts a swing foot's ground loads (else the tick skips the lookup)
        self._swing_ground = any(g.swing_ground_known for g in self._gain_table.values())
        self._signals: dict[str, np.ndarray] = {}
        self._allocator = None
        self._fallbacks: dict[str, int] = {}
        #: the wearer's plate loads (Measurement.foot_loads) enter the dynamics as known wrenches
        self.plate_loads_known = True
        self._plate = None
        self._ground = None

    def gains_for(self, phase: Phase) -> ARCGains:
        return self._gain_table.get(phase.name, self._gain_table.get("default", ARCGains()))

    # ------------------------------------------------------------------ set-up
    def reset(self, context: ControllerContext) -> None:
        self.exo = context.exo
        self.params = context.hydraulics
        self.dt = context.dt
        self._plate = None
        self._ground = None
        m = context.measurement
        self.phase = None
        self._allocator = None
        self._fallbacks: dict[str, int] = {}
        self._P_Ld_last = None  # across phase switches (the contact-aware allocation's smoothing)
        if m.v is not None:
            self._v_hat = m.v.copy()
        elif context.initial_velocity is not None:
            self._v_hat = np.array(context.initial_velocity, dtype=float)
        else:
            self._v_hat = np.zeros(9)
        self.delta4 = ProjectedEstimate(
            np.zeros(6), -np.full(6, 1.0), np.full(6, 1.0), np.zeros(6)
        )  # re-made in _enter_phase with the phase's bounds
        self._enter_phase(context.phase, m)

    def _enter_phase(self, phase: Phase, m: Measurement) -> None:
        """(Re)initialise for a phase: observer seeded from the current estimate (bumpless)."""
        g = self.gains_for(phase)
        self.phase = phase
        self.g = g
        self.ind = np.array(phase.independent)
        k = self.ind.size
        if g.impact_observer and phase.contacts:
            self._v_hat = constrained.impact_map(self.exo, phase, m.q, self._v_hat).v_plus
        self.y = m.q[self.ind].copy()
        self.w = self._v_hat[self.ind].copy()
        self.L1, self.L2 = 2.0 * g.observer_bandwidth, g.observer_bandwidth**2
        self.delta3 = ProjectedEstimate(
            np.zeros(k),
            -np.full(k, g.disturbance_bound),
            np.full(k, g.disturbance_bound),
            np.full(k, g.disturbance_rate),
        )
        self.delta4 = ProjectedEstimate(
            np.zeros(6),
            -np.full(6, g.pressure_disturbance_bound),
            np.full(6, g.pressure_disturbance_bound),
            np.full(6, g.pressure_disturbance_rate),
        )
        self._P_Ld_prev = None
        self._count_fallbacks()
        self._allocator = _make_allocator(self.exo, phase, self.params, g.allocation, g.contact)
        compiled = self.backend == "compiled"
        self._tick = _fused_tick_spec(self.exo, phase, self.params, g, self.dt) if compiled else None
        self._desired_buffer = np.empty((3, 9))

    def _count_fallbacks(self) -> None:
        fallbacks = getattr(self._allocator, "fallbacks", 0)
        if fallbacks:
            name = self._allocator.phase.name
            self._fallbacks[name] = self._fallbacks.get(name, 0) + fallbacks
            self._allocator.fallbacks = 0

    @property
    def contact_fallbacks(self) -> dict[str, int]:
        """Samples per phase name where the contact-aware allocation
        (:attr:`ARCGains.contact`) was infeasible and the plain allocation was used."""
        self._count_fallbacks()
        return dict(self._fallbacks)

    # ------------------------------------------------------------------ per sample
    def command(self, t: float, m: Measurement, desired: DesiredMotion) -> np.ndarray:
        if m.foot_loads is not None and self.plate_loads_known:
            # the plates' force sensors: the wearer's weight is a known external wrench of the
            # dynamics (observer, Eq. 39) and of the allocation's contact rows
            if self._plate is None:
                from ..human.wearer import PlateWrench

                self._plate = PlateWrench(self.exo)
            W = self._plate(m.q, m.foot_loads, m.phase)
            m = m._replace(F_hm=np.asarray(m.F_hm, dtype=float) + W, foot_loads=None)
        if m.ground_loads is not None and self._swing_ground and self.gains_for(m.phase).swing_ground_known:
            # the soles' load cells: a swing foot that touches the ground is pushed by it
            if self._ground is None:
                from ..contact.sensing import SwingGroundWrench

                self._ground = SwingGroundWrench(self.exo)
            W = self._ground(m.q, m.ground_loads, m.phase)
            if W is not None:
                m = m._replace(F_hm=np.asarray(m.F_hm, dtype=float) + W)
        if m.phase is not self.phase:
            self._enter_phase(m.phase, m)
        if self._tick is not None:
            return self._command_fused(m, desired)
        if self.backend == "compiled":
            return self._command_around_allocation(m, desired)
        return self._command_reference(m, desired)

    def _command_fused(self, m: Measurement, desired: DesiredMotion) -> np.ndarray:
        """The whole sample in one compiled call (exo_pin._kernels.arc.c2_tick); the same
        arithmetic as :meth:`_command_around_allocation` and :meth:`_command_reference`."""
        head, k = self._tick
        out = np.empty(22 + k)
        d3, d4 = self.delta3, self.delta4
        v = m.v
        prev = self._P_Ld_prev
        q_d, v_d, a_d = desired.q, desired.v, desired.a
        if not (q_d.flags.writeable and v_d.flags.writeable and a_d.flags.writeable):
            # a read-only array is another numba type: one compiled c2_tick for every caller
            buf = self._desired_buffer
            buf[0], buf[1], buf[2] = q_d, v_d, a_d
            q_d, v_d, a_d = buf[0], buf[1], buf[2]
        status = _ka.c2_tick(
            *head, m.q, self._v_hat, m.P1, m.P2, m.F_hm, q_d, v_d, a_d, self.y, self.w,
            self._v_hat if v is None else v, v is not None, d3.theta, d3.gains, d3.lower, d3.upper,
            d4.theta, d4.gains, d4.lower, d4.upper, out[:6] if prev is None else prev, prev is not None, out,
        )  # fmt: skip
        if status != _ka.TICK_OK:
            self._raise_tick_error(m, out[21 : 21 + k], status)
        self._v_hat = out[6:15]
        self._P_Ld_prev = out[15:21]
        self._signals = out  # the dict is made when asked for (signals())
        return out[0:6]

    def kernel_state(self):
        """(C2's constant arguments of :func:`exo_pin._kernels.arc.c2_tick`, its states, whether a
        previous P_Ld exists) for the compiled loop (:mod:`exo_pin.compiled_loop`): the states
        (y, w, v_hat, Delta3 and Delta4's estimates, gains and bounds, P_Ld_prev, the tick's
        output block) are updated in place and handed back by :meth:`kernel_synced`. None where
        the fused tick does not run (the reference backend, a QP allocation, before reset)."""
        if getattr(self, "_tick", None) is None:
            return None
        head, k = self._tick
        d3, d4 = self.delta3, self.delta4
        prev = self._P_Ld_prev
        states = (
            self.y, self.w, np.array(self._v_hat, dtype=float), d3.theta, d3.gains, d3.lower, d3.upper,
            d4.theta, d4.gains, d4.lower, d4.upper, np.zeros(6) if prev is None else prev.copy(),
            np.zeros(22 + k),
        )  # fmt: skip
        return head, states, prev is not None

    def kernel_synced(self, states, have_prev: bool) -> None:
        """Take back the states of :meth:`kernel_state` after the compiled loop ran."""
        self._v_hat = states[2].copy()  # the tick's estimate (the old one after a failed tick)
        out = states[12].copy()
        self._P_Ld_prev = states[11].copy() if have_prev else None
        self._signals = out

    def tick_failed(self, m: Measurement, status: int) -> None:
        """Raise the error of a fused tick that stopped with ``status`` at measurement m (the
        compiled loop's tick, after :meth:`kernel_synced`)."""
        k = self._tick[1]
        self._raise_tick_error(m, self._signals[21 : 21 + k], status)

    def _raise_tick_error(self, m: Measurement, tau_d: np.ndarray, status: int) -> None:
        """Raise what the reference path raises where the fused tick stopped."""
        red = constrained.reduced_model(
            self.exo, self.phase, m.q, self._v_hat
        )  # raises when J_dep is singular
        h = moment_arm(self.params, m.q[3:])
        self._allocator(
            red, h, tau_d, m.q, v=self._v_hat, F_hm=m.F_hm
        )  # raises the allocation's SingularConstraintError
        raise AssertionError(f"C2 fused tick: status {status} without a matching error")

    def _command_around_allocation(self, m: Measurement, desired: DesiredMotion) -> np.ndarray:
        """Compiled kernels around the allocation; same arithmetic as _command_reference."""
        p, g, dt, ind = self.params, self.g, self.dt, self.ind
        q = m.q
        red = constrained.reduced_model(self.exo, self.phase, q, self._v_hat)
        use_true = m.v is not None
        v_true = m.v[ind] if use_true else self.w
        tau_d, z3, _v_ind, v_full, h, P_L, V1, V2 = arc_before_allocation(
            red.M, red.C, red.G, red.B, red.J_hm, red.S, q[ind], q[3:], m.P1, m.P2, m.F_hm,
            desired.q[ind], desired.v[ind], desired.a[ind], self.y, self.w, v_true, use_true,
            self.delta3.value, g.K2, g.K3, self.L1, self.L2, dt, p.packed,
        )  # fmt: skip
        self.delta3.update(z3, dt)
        self._v_hat = v_full
        P_Ld = self._allocator(
            red, h, tau_d, q, v=v_full, F_hm=m.F_hm, foot_loads=m.foot_loads, P_prev=self._P_Ld_last
        )
        self._P_Ld_last = P_Ld
        have_prev = self._P_Ld_prev is not None
        prev = self._P_Ld_prev if have_prev else P_Ld
        delta4 = self.delta4.value.copy()
        self.delta4.update(P_L - P_Ld, dt)
        u = arc_after_allocation(
            P_Ld, prev, have_prev, P_L, z3, red.B, h, V1, V2, v_full, m.P1, m.P2, delta4, g.K4, dt, p.packed,
        )  # fmt: skip
        self._P_Ld_prev = P_Ld
        self._signals = {
            "velocity_estimate": v_full,
            "P_L_desired": P_Ld,
            "tau_virtual_norm": np.array(math.sqrt(float(tau_d.dot(tau_d)))),
        }
        return u

    def _command_reference(self, m: Measurement, desired: DesiredMotion) -> np.ndarray:
        """Plain numpy transcription of Eqs. 39-45 (the reference for the compiled path)."""
        p, g, dt, ind = self.params, self.g, self.dt, self.ind
        q = m.q
        qj = q[3:]
        red = constrained.reduced_model_reference(self.exo, self.phase, q, self._v_hat)
        lumped = lumped_terms(p, qj, m.P1, m.P2, np.ones(6))  # h and q_v (Eq. 35; K_q: below)
        h = lumped.h
        P_L = load_force(p, m.P1, m.P2)
        friction = reduced_friction_matrix(p, h, red.S)  # B in reduced coordinates
        JF = red.J_hm.T @ m.F_hm
        # -- observer (Eqs. 41-42, implementable form)
        e = q[ind] - self.y
        drive = red.B @ (h * P_L) + JF - red.C @ self.w - red.G - friction @ self.w
        accel = np.linalg.solve(red.M, drive)
        self.y += dt * (self.w + self.L1 * e)
        self.w += dt * (accel + self.L2 * e)
        v_ind = self.w if m.v is None else m.v[ind]
        self._v_hat = red.S @ v_ind
        # -- Eq. 39: virtual torque
        t = virtual_torque_terms(red, friction, JF, g, q[ind], v_ind, desired, ind)
        z3 = t.z3
        tau_d = (
            t.inertia + t.coriolis + t.gravity + t.friction - self.delta3.value - t.interaction - t.feedback
        )
        self.delta3.update(z3, dt)
        # -- Eq. 40: allocation
        P_Ld = self._allocator(
            red, h, tau_d, q, v=self._v_hat, F_hm=m.F_hm, foot_loads=m.foot_loads, P_prev=self._P_Ld_last
        )
        self._P_Ld_last = P_Ld
        z4 = P_L - P_Ld
        Pdot_Ld = np.zeros(6) if self._P_Ld_prev is None else (P_Ld - self._P_Ld_prev) / dt
        self._P_Ld_prev = P_Ld
        delta4 = self.delta4.value.copy()
        self.delta4.update(z4, dt)
        # -- Eq. 43: desired flow; Eq. 45: valve voltage
        beta = p.bulk_modulus
        vj = self._v_hat[3:]
        Q_Ld = (
            Pdot_Ld + beta * lumped.q_v * vj - delta4 - lumped.null_leakage - h * (red.B.T @ z3) - g.K4 * z4
        ) / beta
        K_q = lumped_terms(p, qj, m.P1, m.P2, Q_Ld).K_q  # Eq. 35, pressure drops by the sign of Q_Ld
        u = np.clip(Q_Ld / np.maximum(K_q, 1e-12), -p.voltage_limit, p.voltage_limit)  # Eq. 45
        self._signals = {
            "velocity_estimate": self._v_hat,
            "P_L_desired": P_Ld,
            "tau_virtual_norm": np.array(np.linalg.norm(tau_d)),
        }
        return u

    def signals(self) -> Mapping[str, np.ndarray]:
        sig = self._signals
        if type(sig) is np.ndarray:  # the fused tick's output block
            k = sig.shape[0] - 22
            return {
                "velocity_estimate": sig[6:15],
                "P_L_desired": sig[15:21],
                "tau_virtual_norm": sig[21 + k],
            }
        return sig


class VirtualTorqueTerms(NamedTuple):
    """Eq. 39's terms on a phase's k independent coordinates (each (k,)):
    ``tau_d = inertia + coriolis + gravity + friction - Delta3 - interaction - feedback``.

    Attributes:
        inertia: M q''_r [N m]. coriolis: C q'_r [N m]. gravity: G [N m]. friction: B q'_r, the
            cylinders' viscous friction [N m]. interaction: J_hm^T F_hm [N m]. feedback: K3 z3 [N m].
        a_reference: q''_r [rad/s^2]. v_reference: q'_r [rad/s]. z3: q'_ind - q'_r [rad/s].
    """

    inertia: np.ndarray
    coriolis: np.ndarray
    gravity: np.ndarray
    friction: np.ndarray
    interaction: np.ndarray
    feedback: np.ndarray
    a_reference: np.ndarray
    v_reference: np.ndarray
    z3: np.ndarray


def virtual_torque_terms(red, friction, JF, g: ARCGains, q_ind, v_ind, desired: DesiredMotion, ind):
    """:class:`VirtualTorqueTerms` of Eq. 39 for the reduced model ``red``, the reduced friction
    matrix ``friction`` (k, k), ``JF`` = J_hm^T F_hm (k,), the gains, the independent
    coordinates' position q_ind and (observed) velocity v_ind (k,), and the desired motion (its
    rows ``ind``): C2's reference arithmetic (``scripts/walk_trace.py`` records it too)."""
    q_d, v_d, a_d = desired.q[ind], desired.v[ind], desired.a[ind]
    z2 = q_ind - q_d
    v_r = v_d - g.K2 * z2
    a_r = a_d - g.K2 * (v_ind - v_d)
    z3 = v_ind - v_r
    return VirtualTorqueTerms(red.M @ a_r, red.C @ v_r, red.G, friction @ v_r, JF, g.K3 * z3, a_r, v_r, z3)


def _allocation_mode(phase: Phase, mode: str, contact: ContactAllocation | None) -> tuple[str, bool]:
    """(the allocation a phase gets, whether both soles are locked): "contact" for the
    contact-aware QP (``contact`` given and the phase overactuated), else ``mode`` with
    "auto" resolved (square when k = 6, the ratio rule in double support, else the QP)."""
    k = len(phase.independent)
    double_flat = {"l_sole", "r_sole"} <= {c.frame for c in phase.contacts}
    if contact is not None and (k < 6 or contact.relax):
        return "contact", double_flat
    if mode == "auto":
        mode = "square" if k == 6 else ("ratio" if double_flat else "qp")
    return mode, double_flat


def _fused_tick_spec(exo, phase: Phase, params, g: ARCGains, dt: float):
    """(the constant leading arguments of :func:`exo_pin._kernels.arc.c2_tick`, k) for this
    phase, or None where the fused tick does not apply (a non-planar model, a QP allocation)."""
    from . import allocation

    tree = exo.planar_tree
    if tree is None:
        return None
    k = len(phase.independent)
    mode, double_flat = _allocation_mode(phase, g.allocation, g.contact)
    if mode == "contact":
        return None  # contact-aware allocation: the QP, around the compiled kernels
    if mode == "square" and k == 6:
        code, geo = _ka.MODE_SQUARE, [0] * 5
    elif mode == "ratio" and double_flat and k == 3:
        code = _ka.MODE_RATIO
        names = ("back", exo.sole_frames["left"], exo.sole_frames["right"])
        geo = [exo.frame_id(n) for n in (*names, allocation.LEFT_ANKLE_FRAME, allocation.RIGHT_ANKLE_FRAME)]
    else:
        return None
    idx = constrained.phase_data(exo, phase)
    if len(idx.hm_ids) != 3:
        return None
    pi = np.array(
        [code, len(idx.contact_ids), len(idx.hm_ids), idx.m, k, *geo, *idx.contact_ids, *idx.hm_ids,
         *idx.flat_rows, *idx.dep, *idx.ind],
        dtype=np.int64,
    )  # fmt: skip
    pf = np.zeros(9)
    pf[[_ka.F_K2, _ka.F_K3, _ka.F_K4]] = g.K2, g.K3, g.K4
    pf[[_ka.F_L1, _ka.F_L2]] = 2.0 * g.observer_bandwidth, g.observer_bandwidth**2
    pf[_ka.F_DT] = dt
    pf[_ka.F_COND_DEP] = 1.0 / constrained.SINGULAR_TOLERANCE**2
    pf[_ka.F_COND_ALLOC] = allocation.SINGULAR_CONDITION
    pf[_ka.F_EVEN] = allocation.EVEN_SPLIT_DISTANCE
    nv = exo.model.nv
    head = (
        *(tree.JT, tree.JI, tree.FT, tree.FP, tree.KS),
        pi,
        pf,
        np.ascontiguousarray(exo.B_a),
        params.packed,
        np.zeros((len(idx.contact_ids), 6, nv)),
        np.zeros((len(idx.contact_ids), 6, nv)),
        np.zeros((len(idx.hm_ids), 6, nv)),
    )
    return head, k


def _make_allocator(exo, phase: Phase, params, mode: str, contact: ContactAllocation | None = None):
    """A function (reduced model, h, tau_d, q, *, v, F_hm) -> P_Ld (6,) for the phase (v, F_hm:
    the velocity estimate (9,) and the measured interaction wrench (9,), used by the
    contact-aware allocation only)."""
    from . import allocation

    k = len(phase.independent)
    mode, double_flat = _allocation_mode(phase, mode, contact)
    if mode == "contact":
        return allocation.ContactAwareAllocator(exo, phase, params, contact)
    if mode == "square":
        return lambda red, h, tau_d, q, **_: allocation.allocate_square(red.B, h, tau_d)
    if mode == "ratio":
        return lambda red, h, tau_d, q, **_: allocation.allocate_ratio(
            red.B, h, tau_d, allocation.double_support_ratio_rows(exo, q)
        )
    if mode == "qp":
        qp = allocation.QPAllocator(params, k)
        if double_flat:
            return lambda red, h, tau_d, q, **_: (
                qp.solve(red.B, h, tau_d, ratio_rows=allocation.double_support_ratio_rows(exo, q)).P_Ld
            )
        return lambda red, h, tau_d, q, **_: qp.solve(red.B, h, tau_d).P_Ld
    raise ParameterError(f"allocation: expected 'auto', 'square', 'ratio' or 'qp', got {mode!r}")
