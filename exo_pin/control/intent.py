"""FARC: high-level human motion intent inference (paper Eqs. 36-38).

For the phase's controlled interaction components (n of them, n = DoF):

    x1 = ∫ F_hm dt,   z1 = x1 - x1d (x1d = 0),
    x_m = -K_f x1d' + Delta1n + K1 z1 + x_msn,           (Eq. 36, with x1d' = 0)
    Delta1n' = Proj(Gamma1 z1)                            (Eq. 36, theta_F = [K_theta, Delta1n])

then ``q_m = invkine(x_m)`` (Eq. 37) and a linear differentiator gives the desired motion and
its first three derivatives.

Meaning: with the interface ``F_hm = K (x_h - x_e)`` (Eq. 28), ``Delta1n`` is the constant part
of the human's pose, so x_m is the inferred human pose the exoskeleton should follow.

Choices the paper leaves open (DESIGN.md section 7), made here:

- Units of K1 and Gamma1: the paper's error dynamics ``K_f z1' = -K1 z1 + ...`` (Eq. 38)
  converge at ``K1 / K_f`` (Eq. 49), and it does not state its interface stiffness. We read its
  K1 values as that rate [rad/s] and apply ``K1 K_f`` (K_f = 1/K, the nominal interface
  compliance per component), and likewise ``Gamma1 K_f``: the paper's numbers then mean the
  same loop shape for any stiffness.
- x_msn = k_s z1 (smooth robust term, a linear gain on top of K1; default 0).
- Only Delta1n adapts (the paper: "only Delta1n is selected to be adapted"); K_f is nominal.
- invkine: one Newton step per sample (warm-started; more while the residual exceeds 1e-4,
  after which one step leaves < 1e-8 by quadratic convergence; a step beyond
  :data:`exo_pin._kernels.intent.MAX_STEP` in any coordinate, which only a near-singular
  Jacobian gives, or a system LAPACK finds exactly singular (a knee at straight), is replaced by
  a damped least-squares step of at most that size, so a target beyond a straight leg's reach
  does not send q_m through the singularity) on
  the square system [locked contact rows; controlled components] = [held poses; x_m] in all
  nine coordinates, so the dependent coordinates close at the same time — no closed form
  is needed, and the same code serves every phase.
- Differentiator: :class:`~exo_pin.control.differentiator.StateVariableFilter` (4th order)
  on all nine coordinates of q_m.
- Phase switches (bumpless): the integral and estimate of a component that stays controlled
  are kept; a component that becomes controlled starts at x1 = 0 with Delta1n = its current
  pose, so x_m is continuous.

Default gains are the paper's (§4.1) for FARC with C2; :meth:`FARCGains.paper` gives the C1
ones.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv as _dgesv

from .. import _validate, constrained
from .._kernels import intent as _ki
from ..exceptions import ClosureError, ParameterError
from ..interface import InterfaceParameters, exo_interaction_state, wrap_angle
from ..phases import Phase
from .adaptation import ProjectedEstimate
from .balance import BalanceReference, BalancingForceReference
from .controller import ControllerContext, DesiredMotion, Measurement
from .differentiator import DifferentiatorFactory, StateVariableFilter

__all__ = ["FARCGains", "ForceIntentInference"]

_COMPONENTS = ("back", "l_cuff", "r_cuff")
#: FARC's backends (``ForceIntentInference(backend=...)``).
BACKENDS = ("compiled", "reference")


@dataclass(frozen=True)
class FARCGains:
    """FARC gains per interaction component (9: back, l_cuff, r_cuff x (x, y, theta)).

    Attributes:
        K1: force-loop rate [rad/s] per component (the paper's K1, see module docstring).
        gamma: adaptation rate of Delta1n [1/s^2 scaled by K_f] per component.
        k_s: smooth robust gain added to K1 [rad/s].
        differentiator_bandwidth: of the 4th-order differentiator [rad/s].
        delta_bound: |Delta1n - initial pose| bound [m, rad] of the projection for the y and
            theta components (x: 100 m, the wearer walks).
        human_feedforward: w in [0, 1], beyond the paper (default 0: the paper's FARC). With
            w > 0, x_m also follows the human's pose as the exoskeleton measures it,
            ``x_h_hat = x_e + K_f F_hm`` (its own interaction-frame poses by kinematics plus the
            measured force through the nominal compliance): x_m += w (x_h_hat - x_h_hat at the
            component's entry into control). The paper's FARC follows a moving human only
            through the force integral, which leaves the lag force K v / K1 at a human speed v;
            the feed-forward removes it, the integral then only corrects what the estimate
            misses.
    """

    K1: tuple[float, ...] = (8.0,) * 9
    gamma: tuple[float, ...] = (0.25, 0.25, 4.0, 0.25, 0.25, 0.25, 0.25, 0.25, 0.25)
    k_s: float = 0.0
    differentiator_bandwidth: float = 100.0
    delta_bound: float = 1.0
    human_feedforward: float = 0.0

    def __post_init__(self):
        _validate.gains("FARCGains", "K1", self.K1, size=9, allow_zero=False)
        _validate.gains("FARCGains", "gamma", self.gamma, size=9)
        _validate.gains("FARCGains", "k_s", self.k_s)
        _validate.gains(
            "FARCGains", "differentiator_bandwidth", self.differentiator_bandwidth, allow_zero=False
        )
        _validate.gains("FARCGains", "delta_bound", self.delta_bound, allow_zero=False)
        w = self.human_feedforward
        if isinstance(w, bool) or not isinstance(w, int | float) or not 0.0 <= w <= 1.0:
            raise ParameterError(f"FARCGains.human_feedforward: expected a number in [0, 1], got {w!r}")

    @classmethod
    def paper(cls, phase_name: str, low_level: str) -> FARCGains:
        """The paper's FARC gains for a phase ("LSP" or "DSP") and low level ("C1" or "C2")."""
        dsp = phase_name.upper() == "DSP"
        if low_level.upper() == "C1":
            if dsp:
                return cls(K1=(4.0,) * 9, gamma=(1.0, 1.0, 1.0) + (0.2,) * 6)
            return cls(K1=(4.0,) * 9, gamma=(0.2, 0.2, 2.0, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2))
        if dsp:
            return cls(K1=(8.0,) * 9, gamma=(4.0, 15.0, 4.0) + (0.25,) * 6)
        return cls()


class ForceIntentInference:
    """FARC (Eqs. 36-38) as the high level of a cascade.

    Args:
        gains: :class:`FARCGains` (or a mapping phase name -> gains, ``"default"`` for the rest).
        interface: the controller's nominal interface (its stiffness gives K_f = 1/K).
        differentiator: makes the differentiator of q_m
            (:data:`~exo_pin.control.differentiator.DifferentiatorFactory`, called at reset
            with (9, 4, the phase gains' bandwidth, dt)); default
            :class:`~exo_pin.control.differentiator.StateVariableFilter`.
        backend: ``"compiled"`` (default): each sample's force integral, adaptation and
            invkine in one compiled call (:func:`exo_pin._kernels.intent.farc_intent`, on the
            planar kernel) and the differentiator's ``update_compiled``; it takes the planar
            exoskeleton and phases whose contacts are planar targets, and a differentiator
            with ``update_compiled`` (both filters of :mod:`~exo_pin.control.differentiator`
            have it) — anything else is a ParameterError at reset or at the phase switch.
            ``"reference"``: numpy and Pinocchio. Both agree to round-off (a test holds them
            to 1e-9).
        balance: beyond the paper: a force reference that keeps the ground wrench feasible
            (:class:`~exo_pin.control.balance.BalanceReference`); FARC then integrates
            ``F_hm - F_ref`` instead of F_hm. None (default): the paper's FARC (F_ref = 0).
    """

    name = "FARC"

    def __init__(
        self,
        gains: FARCGains | Mapping[str, FARCGains] | None = None,
        interface: InterfaceParameters | None = None,
        *,
        differentiator: DifferentiatorFactory | None = None,
        backend: str = "compiled",
        balance: BalanceReference | None = None,
    ):
        if backend not in BACKENDS:
            raise ParameterError(
                f"ForceIntentInference: backend: expected one of {', '.join(BACKENDS)}, got {backend!r}"
            )
        self.backend = backend
        gains = gains or FARCGains()
        self._gain_table = gains if isinstance(gains, Mapping) else {"default": gains}
        self.interface = interface or InterfaceParameters()
        self.make_differentiator = differentiator or StateVariableFilter
        self._signals: dict[str, np.ndarray] = {}
        self.balance = BalancingForceReference(balance) if balance is not None else None

    def gains_for(self, phase: Phase) -> FARCGains:
        return self._gain_table.get(phase.name, self._gain_table.get("default", FARCGains()))

    def reset(self, context: ControllerContext) -> None:
        self.exo = context.exo
        self.dt = context.dt
        self._plate = None
        m = context.measurement
        self.K_f = 1.0 / np.asarray(self.interface.stiffness, dtype=float)  # nominal compliance K_f = K^-1
        self.x1 = np.zeros(9)
        pose0 = exo_interaction_state(self.exo, m.q, np.zeros(9)).poses.copy()
        g = self.gains_for(context.phase)
        # x may travel far (walking); y and theta stay within delta_bound of the start.
        span = np.tile([100.0, g.delta_bound, g.delta_bound], 3)
        self.delta = ProjectedEstimate(pose0, pose0 - span, pose0 + span, np.zeros(9))
        self.q_m = m.q.copy()
        self.x_m = pose0.copy()
        self.xh_ref = pose0 + self.K_f * np.asarray(m.F_hm, dtype=float)  # the human pose estimate
        self.filter = self.make_differentiator(9, 4, g.differentiator_bandwidth, self.dt)
        if self.backend == "compiled" and not callable(getattr(self.filter, "update_compiled", None)):
            raise ParameterError(
                f"ForceIntentInference(backend='compiled'): its differentiator "
                f"{type(self.filter).__name__} has no update_compiled; use backend='reference'"
            )
        # A run that starts in motion (ControllerContext.initial_velocity): with the human
        # feed-forward, invkine(x_m) moves with the wearer from the first sample, so the
        # differentiator starts at that velocity; without it x_m moves only once the force has
        # been integrated, and the differentiator starts at rest.
        v0 = context.initial_velocity
        if v0 is not None and g.human_feedforward > 0.0:
            self.filter.reset_on_ramp(m.q, g.human_feedforward * np.asarray(v0, dtype=float))
        else:
            self.filter.reset(m.q)
        self.phase = None
        self._enter_phase(context.phase, m, dict(context.contact_targets))
        if self.balance is not None:
            self.balance.reset(self.exo, self.dt, self.K_f)
            self._v_d = np.zeros(9) if v0 is None else np.array(v0, dtype=float)
            self._a_d = np.zeros(9)

    def _enter_phase(
        self, phase: Phase, m: Measurement, targets: Mapping[str, pin.SE3] | None = None
    ) -> None:
        g = self.gains_for(phase)
        switching = self.phase is not None
        old = set(self.rows.tolist()) if switching else set()
        rows = []
        for comp in phase.controlled:
            k = _COMPONENTS.index(comp.frame)
            rows.extend(3 * k + r for r in comp.rows)
        self.rows = np.array(rows, dtype=int)
        pose = exo_interaction_state(self.exo, m.q, np.zeros(9)).poses
        xh = pose + self.K_f * np.asarray(m.F_hm, dtype=float)
        for r in self.rows:  # newly controlled components start where they are (bumpless)
            if int(r) not in old:
                self.x1[r] = 0.0
                self.delta.theta[r] = pose[r]
                self.xh_ref[r] = xh[r]
        self.K1 = np.asarray(g.K1, dtype=float)[self.rows] + g.k_s
        self.feedforward = float(g.human_feedforward)
        rates = np.zeros(9)
        rates[self.rows] = np.asarray(g.gamma, dtype=float)[self.rows] * self.K_f[self.rows]
        self.delta.gains = rates
        self.phase = phase
        self.targets = (
            dict(targets) if targets is not None else constrained.contact_targets(self.exo, phase, m.q)
        )
        self._idx = constrained.phase_data(self.exo, phase)
        self._spec = self._compiled_spec() if self.backend == "compiled" else None
        if switching:
            self.filter.phase_switched(phase.name)

    def _refuse(self, why: str):
        raise ParameterError(
            f"ForceIntentInference(backend='compiled'): {why} (phase {self.phase.name}); use backend='reference'"
        )

    def _compiled_spec(self):
        """What the compiled update needs for this phase; ParameterError when it cannot take it."""
        tree = self.exo.planar_tree
        idx = self._idx
        if tree is None:
            self._refuse("the model has no planar kernel")
        if idx.m + self.rows.size != self.exo.model.nv or len(idx.hm_ids) != 3:
            self._refuse(
                "the locked rows and controlled components must number nv, with three interaction frames"
            )
        cfr, crow, ctg = [], [], []
        for c, fid, rows in zip(self.phase.contacts, idx.contact_ids, idx.row_index, strict=True):
            T = self.targets[c.frame]
            R, p = T.rotation, T.translation
            if not (R[2, 2] == 1.0 and R[0, 2] == R[1, 2] == R[2, 0] == R[2, 1] == 0.0):
                self._refuse(f"the target of {c.frame} does not rotate about z")
            for r in rows:
                if r not in (0, 1, 5):
                    self._refuse(f"the locked row {r} of {c.frame} is not planar")
                cfr.append(fid)
                crow.append(int(r))
                ctg.append((R[0, 0], R[0, 1]) if r == 5 else (p[r], 0.0))
        return (
            tree,
            np.array(cfr, dtype=np.int64),
            np.array(crow, dtype=np.int64),
            np.array(ctg, dtype=float).reshape(-1, 2),
            np.array(idx.hm_ids, dtype=np.int64),
            np.ascontiguousarray(self.K1 * self.K_f[self.rows]),
            np.ascontiguousarray(self.rows, dtype=np.int64),
        )

    def desired(self, t: float, m: Measurement) -> DesiredMotion:
        if self.balance is not None:
            d = self._desired_balanced(t, m)
            self._v_d, self._a_d = d.v, d.a
            return d
        return self._desired(t, m)

    def _desired_balanced(self, t: float, m: Measurement) -> DesiredMotion:
        """desired() on F_hm - F_ref (:mod:`exo_pin.control.balance`)."""
        plate = None
        if m.foot_loads is not None:
            if self._plate is None:
                from ..human.wearer import PlateWrench

                self._plate = PlateWrench(self.exo)
            plate = self._plate(m.q, m.foot_loads, m.phase)
        F_ref = self.balance.update(m.q, m.F_hm, m.phase, self._v_d, self._a_d, plate)
        d = self._desired(t, m._replace(F_hm=np.asarray(m.F_hm, dtype=float) - F_ref))
        if self._signals is not None:
            self._signals["force_reference"] = F_ref
        return d

    def _desired(self, t: float, m: Measurement) -> DesiredMotion:
        if m.phase is not self.phase:
            self._enter_phase(m.phase, m)
        if self._spec is not None:
            return self._desired_compiled(m)
        rows, dt = self.rows, self.dt
        F = m.F_hm[rows]
        self.x1[rows] += dt * F  # x1 = ∫ F_hm dt
        z1 = self.x1[rows]  # x1d = 0
        step = np.zeros(9)
        step[rows] = z1
        self.delta.update(step, dt)  # Delta1n' = Proj(Gamma1 K_f z1)
        x_m_c = self.delta.value[rows] + self.K1 * self.K_f[rows] * z1  # Eq. 36 (x1d' = 0)
        if self.feedforward:
            xh = exo_interaction_state(self.exo, m.q, np.zeros(9)).poses + self.K_f * m.F_hm
            d = xh[rows] - self.xh_ref[rows]
            ang = (rows % 3) == 2
            d[ang] = wrap_angle(d[ang])
            x_m_c = x_m_c + self.feedforward * d
        self.x_m[rows] = x_m_c
        self.q_m = self._invkine(x_m_c)  # Eq. 37
        d = self.filter.update(self.q_m)
        self._signals = {"x_m": self.x_m, "delta1n": self.delta.value, "force_integral": self.x1}
        return DesiredMotion(d.value, d.d1, d.d2, d.d3)

    def _desired_compiled(self, m: Measurement) -> DesiredMotion:
        """desired() in compiled calls (exo_pin._kernels.intent.farc_intent, then the
        differentiator's update_compiled)."""
        tree, cfr, crow, ctg, hm_ids, K1Kf, rows = self._spec
        F = m.F_hm
        if not (type(F) is np.ndarray and F.dtype == np.float64 and F.shape == (9,)):
            F = np.ascontiguousarray(F, dtype=float)
        est = self.delta
        q = self.q_m.copy()
        status = _ki.farc_intent(
            tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, F, rows, self.dt, self.x1, est.theta, est.gains,
            est.lower, est.upper, K1Kf, self.x_m, q, hm_ids, cfr, crow, ctg, m.q, self.K_f,
            self.feedforward, self.xh_ref,
        )  # fmt: skip
        self.q_m = q
        if status != _ki.OK:
            raise self.singular()
        d = self.filter.update_compiled(q)
        self._signals = None  # made when asked for (signals())
        return DesiredMotion(d.value, d.d1, d.d2, d.d3)

    def kernel_state(self):
        """The arrays of :func:`exo_pin._kernels.loop.cascade_tick`'s FARC part — (FARC's
        arrays, (G, Z, X) of its differentiator with X (4, 9) the desired motion's buffer) —
        for the compiled loop (:mod:`exo_pin.compiled_loop`), which updates them in place; None
        where the compiled update does not run (the reference backend, a differentiator other
        than :class:`~exo_pin.control.differentiator.StateVariableFilter`, before reset)."""
        if getattr(self, "_spec", None) is None or type(self.filter) is not StateVariableFilter:
            return None  # not reset yet, or not compiled
        tree, cfr, crow, ctg, hm_ids, K1Kf, rows = self._spec
        est = self.delta
        farc = (
            tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, rows, self.x1, est.theta, est.gains, est.lower,
            est.upper, K1Kf, self.x_m, self.q_m, hm_ids, cfr, crow, ctg, self.K_f, self.xh_ref,
            np.array([self.dt, self.feedforward]),
        )  # fmt: skip
        return farc, self.filter.kernel_state()

    def kernel_synced(self) -> None:
        """After the compiled loop ran: the signals are made when asked for (as after
        :meth:`desired`)."""
        self._signals = None

    def singular(self) -> ClosureError:
        """The error of a sample whose invkine found a singular Jacobian (at q_m)."""
        q = self.q_m
        return ClosureError(f"FARC invkine: singular Jacobian at q={np.round(q, 6).tolist()}", q)

    def _invkine(self, x_m_c: np.ndarray, max_iterations: int = 8, tol: float = 1e-10) -> np.ndarray:
        """q (9,) with the locked contacts at their poses and the controlled components at x_m."""
        exo, idx, rows = self.exo, self._idx, self.rows
        model, data = exo.model, exo.data
        q = self.q_m
        m = idx.m
        r = np.empty(m + rows.size)
        J = np.empty((m + rows.size, 9))
        hm_ids = idx.hm_ids
        for _ in range(max_iterations):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            if m:
                idx.constraint_residual(exo, self.targets, r[:m])
                J[:m] = idx.constraint_jacobian(exo)
            Jhm = idx.interaction_jacobian(exo)[rows]
            poses = _poses(data, hm_ids)[rows]
            err = poses - x_m_c
            err[(rows % 3) == 2] = wrap_angle(err[(rows % 3) == 2])
            r[m:] = err
            J[m:] = Jhm
            res = float(np.abs(r).max())
            if res <= tol:
                return q
            _, _, dq, info = _dgesv(J, -r)  # LAPACK directly: numpy's solve costs ~5x more here
            if info != 0 or np.abs(dq).max() > _ki.MAX_STEP:  # (near-)singular, a straight leg: damped
                dq = np.linalg.solve(J.T @ J + _ki.DAMPING**2 * np.eye(J.shape[1]), J.T @ -r)
                largest = np.abs(dq).max()
                if largest > _ki.MAX_STEP:
                    dq *= _ki.MAX_STEP / largest
            q = pin.integrate(model, q, dq)
            if res <= 1e-4:  # quadratic convergence: the step leaves ~res^2 (< 1e-8), no need to re-check
                return q
        return q

    def signals(self) -> Mapping[str, np.ndarray]:
        if self._signals is None:
            out = {"x_m": self.x_m, "delta1n": self.delta.value, "force_integral": self.x1}
            if self.balance is not None:
                out["force_reference"] = self.balance.value
            return out
        return self._signals


def _poses(data, frame_ids: Sequence[int]) -> np.ndarray:
    """Stacked planar poses (x, y, theta) of frames after updateFramePlacements, shape (3 n,)."""
    out = np.empty(3 * len(frame_ids))
    for k, fid in enumerate(frame_ids):
        M = data.oMf[fid]
        R, p = M.rotation, M.translation
        out[3 * k] = p[0]
        out[3 * k + 1] = p[1]
        out[3 * k + 2] = np.arctan2(R[1, 0], R[0, 0])
    return out
