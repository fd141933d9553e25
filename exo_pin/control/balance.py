"""A feasible interaction-force reference for FARC: the straps carry the balancing wrench.

Beyond the paper. FARC (:mod:`exo_pin.control.intent`) drives the interaction forces to
zero, so the exoskeleton follows the wearer's motion exactly; on feet that can tip and slide
(:mod:`exo_pin.contact`) that is not enough: the exoskeleton's own masses move as the wearer
does, not as a balanced body would, and the ground moment this motion needs puts the centre
of pressure behind the heel or beyond the toe in single support (measured on the ideal walk:
up to 39 N of interaction force are needed to keep it under the foot). A real foot then
tips. :class:`BalancingForceReference` gives FARC a force reference F_ref instead of 0: the
smallest force on one interaction component (default the back's x) with which the motion
the controller asks for leaves the ground wrench feasible.

At fixed motion (q, v, a) the floating-base rows of the dynamics (M a + C v + G = B tau +
J_hm^T F_hm + J_c^T lambda, DESIGN.md section 4) hold no actuator:

    rnea(q, v, a)[base] = sum_points J_p[base]^T f_p + J_hm[base]^T F_hm,

so the ground forces f_p of the points the phase has down (a flat foot: heel and toe) and the
interaction force are tied by three linear rows whatever the cylinders do. Per sample a
small QP (proxsuite, warm-started) solves

    min  f^2 + eps |f_p|^2   s.t.  the three base rows, with F_hm = the measured wrench except
                                   the chosen component, which is f,
         each point's normal force >= normal_margin, |f_t| <= mu f_n, |f| <= max_force,

with (q, v, a) the measured configuration and the desired velocity and acceleration (FARC's
own differentiator output of the previous sample). When the margins make it infeasible it is
solved at zero margin; when that fails too, the last reference is kept (``infeasible``
counts those samples). The reference goes through a critically damped second-order filter
(``bandwidth``) so that FARC's desired motion stays smooth: x_m moves by K_f F_ref.

FARC then integrates F_hm - F_ref instead of F_hm (and its wearer feed-forward subtracts
K_f F_ref), so it settles where the strap carries F_ref.

Entry blend: a component that becomes controlled at a phase switch (the trailing cuff's angle
at toe off) may carry a force at that instant (the wearer's foot has turned while the
exoskeleton's was held flat). FARC's integral (K1 = 200 rad/s in the walk) would close that
gap within ~5 ms, a ramp of the desired motion that the bumpless differentiator does not
absorb (measured: the desired knee acceleration went from -24 to 2 300 rad/s^2 within 1.2 ms of
a toe off, 7.7 N m on the cuff), and FARC's wearer feed-forward steps the rate of the desired
motion to the wearer's (the wearer's foot is turning, the exoskeleton's starts at rest). So
the force that component's FARC sees is blended in, ``s(tau / entry_blend) F_hm`` (s the
quintic smoothstep, zero rate at 0), i.e. its reference is ``(1 - s) F_hm``: at the switch
FARC's target moves with the exoskeleton's own pose and its correction grows smoothly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError
from .qp_polish import polish

__all__ = ["BalanceReference", "BalancingForceReference"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_COMPONENT_NAMES = ("back", "l_cuff", "r_cuff")


@dataclass(frozen=True)
class BalanceReference:
    """Settings of :class:`BalancingForceReference` (an option of FARC,
    :class:`~exo_pin.control.intent.ForceIntentInference`'s ``force_reference``).

    Attributes:
        normal_margin: each ground point's normal force >= this [N] (a flat foot's heel and
            toe: the centre of pressure inside the foot by at least margin / F_n of its length).
        mu: friction coefficient of the reference's cone rows [-] (below the plant's, a margin).
        bandwidth: of the critically damped second-order filter on the reference [rad/s].
        component: the interaction component that carries the reference, an index into F_hm
            (0..8: back, l_cuff, r_cuff x (x, y, theta)); default 0, the back's x.
        max_force: |F_ref| bound [N or N m].
        point_contact_margin: the margin [N] on a point contact's normal force (the heel of heel
            strike, the toe of toe off). Measured: 0 instead of 40 N made the first heel strike
            fail (the walk stopped at 0.80 s).
        entry_blend: how long the force a newly controlled component's FARC sees takes to
            blend in [s] (module docstring); 0: no entry blend.
    """

    normal_margin: float = 40.0  # [N]
    mu: float = 0.6  # [-]
    bandwidth: float = 40.0  # [rad/s]
    component: int = 0  # index into F_hm (9,)
    max_force: float = 80.0  # [N or N m]
    entry_blend: float = 0.1  # [s]
    point_contact_margin: float = 40.0  # [N]

    def __post_init__(self):
        for name in ("normal_margin", "mu", "bandwidth", "max_force", "entry_blend", "point_contact_margin"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ParameterError(f"BalanceReference.{name}: expected a finite number, got {value!r}")
        for name in ("normal_margin", "entry_blend", "point_contact_margin"):
            if getattr(self, name) < 0.0:
                raise ParameterError(
                    f"BalanceReference.{name}: expected a number >= 0, got {getattr(self, name)!r}"
                )
        for name in ("mu", "bandwidth", "max_force"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(
                    f"BalanceReference.{name}: expected a positive number, got {getattr(self, name)!r}"
                )
        if (
            isinstance(self.component, bool)
            or not isinstance(self.component, int)
            or not 0 <= self.component < 9
        ):
            raise ParameterError(
                f"BalanceReference.component: expected an integer in 0..8, got {self.component!r}"
            )


class BalancingForceReference:
    """The per-sample reference of :class:`BalanceReference` (module docstring).

    Args:
        settings: :class:`BalanceReference`.

    Attributes:
        value: the filtered reference F_ref [N, N m], shape (9,) (one non-zero component).
        target: the last QP solution (before the filter) [N].
        point_forces: the ground forces of that solution at the phase's points, world (x, y)
            [N], shape (n, 2) (the split the reference assumes; kept when a sample is infeasible).
        point_frames: the frame ids of those n points.
        infeasible: samples where even the zero-margin QP was infeasible (reference kept).
        relaxed: samples solved at zero margin.
    """

    def __init__(self, settings: BalanceReference | None = None):
        self.settings = settings or BalanceReference()
        self.value = np.zeros(9)
        self.target = 0.0
        self.point_forces = np.zeros((0, 2))
        self.point_frames: list[int] = []
        self.infeasible = 0
        self.relaxed = 0

    def reset(self, exo, dt: float, compliance=None) -> None:
        """Start a run on the controller's model ``exo`` with sampling period ``dt`` [s] and
        FARC's nominal interface compliance K_f (9,) [m/N, rad/(N m)] (None: 1e-4, 2e-3)."""
        self.exo, self.dt = exo, float(dt)
        self.K_f = (
            np.tile([1e-4, 1e-4, 2e-3], 3) if compliance is None else np.asarray(compliance, dtype=float)
        )
        self.data = exo.model.createData()
        self._hm = [exo.frame_id(name) for name in _COMPONENT_NAMES]
        self._points = {
            name: exo.frame_id(name)
            for name in ("l_heel", "l_toe", "r_heel", "r_toe")
            if exo.model.existFrame(name)
        }
        self._qps: dict[int, object] = {}
        self._phase = None
        self._rows: set[int] | None = None
        self._entry: dict[int, list[float]] = {}  # row -> [elapsed time since it became controlled]
        self.value = np.zeros(9)
        self._y = self._yd = 0.0
        self.target = 0.0
        self.point_forces = np.zeros((0, 2))
        self.point_frames = []
        self.infeasible = self.relaxed = 0

    def _phase_points(self, phase) -> tuple[list[int], np.ndarray]:
        """Frame ids of the ground points the phase has down (a flat sole: its heel and toe),
        without those it unloads (:attr:`~exo_pin.phases.Phase.unloading`), and their margins
        (``normal_margin`` on a flat sole's points, ``point_contact_margin`` on a point contact)."""
        names, margins = [], []
        for c in phase.contacts:
            frame = c.frame
            if frame.endswith("_sole"):
                pair = [f"{frame[0]}_heel", f"{frame[0]}_toe"]
                margin = self.settings.normal_margin
            elif frame in self._points:
                pair, margin = [frame], self.settings.point_contact_margin
            else:
                continue
            for name in pair:
                if name not in phase.unloading:
                    names.append(name)
                    margins.append(margin)
        return [self._points[n] for n in names], np.array(margins, dtype=float)

    def update(self, q, F_hm, phase, v, a, plate=None) -> np.ndarray:
        """F_ref (9,) [N, N m] at the measured q (9,), F_hm (9,) and phase, for the desired
        velocity v (9,) and acceleration a (9,); advances the filter by one sample. ``plate``
        (9,): the wearer's plate loads as wrenches at the cuffs
        (:class:`~exo_pin.human.wearer.PlateWrench`), known external wrenches of the base rows
        (they load the ground points), or None."""
        s = self.settings
        model, data = self.exo.model, self.data
        points, margins = self._phase_points(phase)
        tau = pin.rnea(model, data, q, v, a)  # M a + C v + G
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        Jfull = np.vstack([pin.getFrameJacobian(model, data, f, _LWA)[[0, 1, 5], :] for f in self._hm])
        Jh = Jfull[:, :3]  # (9, 3)
        F = np.asarray(F_hm, dtype=float).copy()
        F[s.component] = 0.0
        if plate is not None:
            F += plate
        b = tau[:3] - Jh.T @ F
        n = len(points)
        nz = 2 * n + 1
        A = np.empty((3, nz))
        for i, fid in enumerate(points):
            A[:, 2 * i : 2 * i + 2] = pin.getFrameJacobian(model, data, fid, _LWA)[:2, :3].T
        A[:, -1] = Jh[s.component]
        x = self._solve(A, b, n, margins)
        if x is None and margins.any():
            x = self._solve(A, b, n, 0.0 * margins)
            self.relaxed += x is not None
        if x is None:
            self.infeasible += 1
            target = self.target
        else:
            target = float(x[-1])
            self.point_forces, self.point_frames = x[:-1].reshape(n, 2), points
        self.target = target
        w, dt = s.bandwidth, self.dt  # critically damped: y'' = w^2 (u - y) - 2 w y'
        self._yd += dt * (w * w * (target - self._y) - 2.0 * w * self._yd)
        self._y += dt * self._yd
        self.value[:] = 0.0
        self.value[s.component] = self._y
        self._blend_entries(phase, F_hm, Jfull @ np.asarray(v, dtype=float))
        return self.value

    def _blend_entries(self, phase, F_hm, velocity) -> None:
        """Add the entry reference of components that became controlled (module docstring)."""
        s = self.settings
        rows = {3 * _COMPONENT_NAMES.index(c.frame) + r for c in phase.controlled for r in c.rows}
        data = self.data
        pose = np.empty(9)
        for k, fid in enumerate(self._hm):
            M = data.oMf[fid]
            pose[3 * k], pose[3 * k + 1] = M.translation[0], M.translation[1]
            pose[3 * k + 2] = math.atan2(M.rotation[1, 0], M.rotation[0, 0])
        if self._rows is not None and rows != self._rows and s.entry_blend > 0.0:
            for r in rows - self._rows:
                if r != s.component:
                    self._entry[r] = [0.0, float(pose[r]), float(velocity[r])]
            for r in list(self._entry):
                if r not in rows:
                    del self._entry[r]
        self._rows = rows
        for r, entry in list(self._entry.items()):
            tau, x0, v0 = entry
            u = min(tau / s.entry_blend, 1.0)
            # FARC's target: (1 - s) (x0 + v0 tau) + s (the wearer's pose), via F_hm - F_ref
            gap = x0 + v0 * tau - pose[r]
            if r % 3 == 2:
                gap = math.remainder(gap, 2.0 * math.pi)
            weight = 1.0 - u * u * u * (u * (6.0 * u - 15.0) + 10.0)
            self.value[r] += weight * (float(F_hm[r]) - gap / self.K_f[r])
            entry[0] += self.dt
            if u >= 1.0:
                del self._entry[r]

    def _solve(self, A, b, n: int, margin: np.ndarray) -> np.ndarray | None:
        """The QP of the module docstring: its solution (the points' (f_x, f_y) pairs, then
        f), or None when infeasible."""
        from proxsuite import proxqp

        s = self.settings
        nz = 2 * n + 1
        H = np.full(nz, 1e-6)
        H[-1] = 1.0
        H = np.diag(2.0 * H)
        g = np.zeros(nz)
        C = np.zeros((3 * n + 1, nz))
        lo = np.full(3 * n + 1, -1e20)
        hi = np.full(3 * n + 1, 1e20)
        for i in range(n):
            C[3 * i, 2 * i + 1] = 1.0  # f_n >= margin
            lo[3 * i] = margin[i]
            C[3 * i + 1, 2 * i], C[3 * i + 1, 2 * i + 1] = 1.0, -s.mu  # f_t - mu f_n <= 0
            hi[3 * i + 1] = 0.0
            C[3 * i + 2, 2 * i], C[3 * i + 2, 2 * i + 1] = -1.0, -s.mu  # -f_t - mu f_n <= 0
            hi[3 * i + 2] = 0.0
        C[-1, -1] = 1.0
        lo[-1], hi[-1] = -s.max_force, s.max_force
        key = (n, margin.any())
        qp = self._qps.get(key)
        if qp is None:
            qp = proxqp.dense.QP(nz, 3, 3 * n + 1)
            qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.max_iter = 1e-7, 0.0, 200
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            qp.settings.verbose = False
            qp.init(H, g, A, b, C, lo, hi)
            self._qps[key] = qp
        else:
            qp.update(H, g, A, b, C, lo, hi)
        qp.solve()
        if qp.results.info.status != proxqp.PROXQP_SOLVED:
            self._qps.pop(key, None)
            return None
        return polish(qp.results, H, g, A, b, C, lo, hi).x  # exact, deterministic
