"""Contact-aware torque allocation: cylinder forces that keep the ground contacts feasible.

An option of C2 (:attr:`exo_pin.control.arc.ARCGains.contact`, off by default). At a given
state the ground wrenches are affine in the cylinder forces,
``lambda = lambda_0 + Lambda (h P_L + tau_friction)``
(:func:`exo_pin.constrained.contact_force_map`), so "every contact's normal force >= a
margin", "the heel's and the toe's share of a flat foot's normal force each >= a margin" (the
centre of pressure inside the foot) and "friction within mu" are linear rows on P_Ld.

In a phase with more cylinders than freedoms the rows go to
:class:`~exo_pin.control.allocation.QPAllocator`, whose objective stays the plain
allocation's (:mod:`exo_pin.control.allocation`, paper Eq. 40) and which keeps
``B_r h P_Ld = tau_d`` exactly. A square phase (single support) has no such freedom: there
(and wherever the exact allocation cannot meet the rows) the allocation is relaxed
(:class:`RelaxedAllocation`): the cylinder forces closest to delivering tau_d, in the
least-squares sense, that keep the rows — the motion then gives way (the stance foot's moment
is what the ground can carry, so the body leans on the interface instead of tipping the foot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import _validate, constrained
from ..exceptions import AllocationError
from ..hydraulics import HydraulicParameters, friction_torques
from .allocation import QPAllocator, allocate_square, double_support_ratio_rows
from .qp_polish import polish

__all__ = ["ContactAllocation", "ContactAwareAllocator", "RelaxedAllocation"]


@dataclass(frozen=True)
class ContactAllocation:
    """Contact-aware torque allocation (:class:`ContactAwareAllocator`), an option of C2
    (:attr:`exo_pin.control.arc.ARCGains.contact`).

    Attributes:
        normal_margin: every locked contact's predicted normal ground force stays >= this [N].
        mu: friction coefficient of optional friction rows ``|F_t| <= mu F_n`` [-]; None: none.
            They are dropped on a sample where they make the QP infeasible.
        point_margin: with a value, a flat foot's heel and toe shares of its normal force
            (from its wrench, the heel and toe offsets along the sole) each stay >= this [N]:
            the centre of pressure inside the foot. None: no such rows.
        double_support_margin: with a value, the heel and toe share rows of a phase with both
            soles flat (double support) keep this margin [N] instead of ``point_margin`` (e.g.
            the balancing reference's, so that the load split C2 allocates has the margins the
            reference's feasibility assumes; docs/walk.md). None: ``point_margin``.
        relax: with True, a square phase (single support) is allocated by the relaxed QP with
            the rows, and an overactuated phase whose rows make the exact QP infeasible too
            (instead of dropping the rows). False: square phases are allocated as without
            contact awareness.
        relax_weight: the relaxed QP's weight on staying near the plain allocation, relative
            to missing tau_d by 1 N m [1/N^2 on the normalised forces].
        unload_samples: in a phase with :attr:`~exo_pin.phases.Phase.unloading` points, the
            upper bound on each such point's predicted force (a flat foot's heel or toe share,
            or a point contact's normal force) falls linearly from its value at the phase's
            first sample to ``-unload_force`` over this many samples [-] (its lower row is
            dropped), so the load moves off the point smoothly and the plant lifts it.
        unload_force: the end of that ramp [N] (below 0: the actual force, which lags, crosses 0).
        unload_tangential: with a finite value, an unloading point contact's predicted
            tangential force is bounded too, in magnitude, by a ramp from its value at the
            phase's first sample to this [N] over the same samples: the point's whole force goes,
            so it neither slides as its normal force falls nor leaves the model's dynamics a
            load the swing's will not have. inf (default): no bound (the normal force only).
        smoothing_samples: with n > 0, in a phase with more cylinders than freedoms the
            allocation moves from the previous sample's P_Ld (also across a phase switch)
            towards the QP's solution by 1/n of the difference per sample: the load moves to a new contact
            over ~n samples instead of at once, which the pressure loop cannot follow (the
            forces nearest that target with B_r h P = tau_d exactly and the rows). 0: off.
    """

    normal_margin: float = 30.0
    mu: float | None = None
    point_margin: float | None = None
    double_support_margin: float | None = None
    relax: bool = False
    relax_weight: float = 1e-6
    unload_samples: int = 300
    unload_force: float = 40.0
    unload_tangential: float = math.inf
    smoothing_samples: int = 0

    def __post_init__(self):
        name = "ContactAllocation."
        _validate.number_at_least(name + "normal_margin", self.normal_margin, unit="[N]")
        _validate.number_at_least(name + "mu", self.mu, strict=True, none_ok=True)
        _validate.number_at_least(name + "point_margin", self.point_margin, unit="[N]", none_ok=True)
        _validate.number_at_least(
            name + "double_support_margin", self.double_support_margin, unit="[N]", none_ok=True
        )
        _validate.integer_at_least(name + "unload_samples", self.unload_samples, 1)
        _validate.integer_at_least(name + "smoothing_samples", self.smoothing_samples, 0)
        _validate.number_at_least(name + "unload_force", self.unload_force, unit="[N]")
        _validate.number_at_least(name + "unload_tangential", self.unload_tangential, unit="[N]", inf_ok=True)
        _validate.number_at_least(name + "relax_weight", self.relax_weight, strict=True)


def _normalised_rows(rows, c: np.ndarray, d: np.ndarray):
    """The contact rows ``l <= C P <= u`` on the scaled variable p (P = c + d p), each row of
    unit norm, an infinite bound as +-1e20 (proxsuite's "none"): (r, C (r, 6), l (r,), u (r,)),
    or (0, None, None, None) without rows."""
    C0, l0, u0 = rows
    n_in = len(l0)
    if not n_in:
        return 0, None, None, None
    C = np.asarray(C0, dtype=float) * d
    shift = np.asarray(C0, dtype=float) @ c
    norms = np.linalg.norm(C, axis=1)
    norms[norms == 0.0] = 1.0
    lo = np.nan_to_num((np.asarray(l0, dtype=float) - shift) / norms, neginf=-1e20, posinf=1e20)
    hi = np.nan_to_num((np.asarray(u0, dtype=float) - shift) / norms, neginf=-1e20, posinf=1e20)
    return n_in, C / norms[:, None], lo, hi


def _solve_on_the_box(
    qps: dict, key, eps_abs: float, what: str, problem, *, n_eq, n_in, c, d, tau_d, lower, upper
):
    """Solve ``min 1/2 p'Hp + g'p`` s.t. ``A p = b``, ``lo <= C p <= hi``, ``-1 <= p <= 1``
    with proxsuite (one QP object per ``key`` in ``qps``, warm-started from its previous
    result) and return P = c + d p [N] (6,); AllocationError naming ``what`` when it fails."""
    from proxsuite import proxqp

    qp = qps.get(key)
    box = np.ones(6)
    if qp is None:
        qp = proxqp.dense.QP(6, n_eq, n_in, True)
        qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.max_iter = eps_abs, 0.0, 300
        qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        qp.settings.verbose = False
        qp.init(*problem, -box, box)
        qps[key] = qp
    else:
        qp.update(*problem, -box, box)
    qp.solve()
    if qp.results.info.status != proxqp.PROXQP_SOLVED:
        qps.pop(key, None)
        raise AllocationError(
            f"{what}: {qp.results.info.status} after {qp.results.info.iter} iterations",
            tau_d=np.asarray(tau_d),
            lower=lower,
            upper=upper,
            status=str(qp.results.info.status),
        )
    return c + d * polish(qp.results, *problem, -box, box).x  # exact, deterministic


class ContactAwareAllocator:
    """Allocation of an overactuated phase by :class:`QPAllocator` with contact-feasibility rows.

    Per call, at the measured q, C2's velocity estimate v and the measured interaction wrench,
    the ground wrenches are affine in the cylinder forces,
    ``lambda(P) = lambda_0 + Lambda (h P + tau_f)`` (:func:`exo_pin.constrained.contact_force_map`;
    ``tau_f`` the pistons' viscous friction), and for each locked contact, with ``n = (-sin th,
    cos th)`` and ``t = (cos th, sin th)`` the normal and tangent of its frame (as in
    :func:`exo_pin.constrained.contact_feasibility`), the QP gets the rows

    - ``n . F(P) >= normal_margin`` and, with ``mu``, ``+-t . F(P) <= mu n . F(P)``.

    The objective is the plain allocation's (the ratio rule of Eq. 40 in double support, else
    the smallest normalised forces). The rows hold for the desired forces P_Ld; the actual load
    forces lag them, which the margin covers. When the rows make the QP infeasible (e.g. the
    cylinder bounds), the friction rows are dropped first (``relaxed`` counts those samples),
    then the normal rows too: the sample is allocated as without contact awareness and
    ``fallbacks`` counts it.

    Args:
        exo: the :class:`~exo_pin.model.ExoModel`. phase: the phase (k < 6).
        params: hydraulic parameters. settings: :class:`ContactAllocation`.

    Attributes:
        fallbacks: samples allocated without the contact rows. relaxed: samples allocated with
            the normal rows only. predicted_min_normal: the smallest predicted normal force of
            the last sample's P_Ld [N].
    """

    def __init__(self, exo, phase, params: HydraulicParameters, settings: ContactAllocation):
        self.exo, self.phase, self.params, self.settings = exo, phase, params, settings
        self._contact_force_map = constrained.contact_force_map
        self.qp = QPAllocator(params, len(phase.independent))
        self.double_flat = {"l_sole", "r_sole"} <= {c.frame for c in phase.contacts}
        dsm = settings.double_support_margin
        self._share_margin = dsm if self.double_flat and dsm is not None else settings.point_margin
        self.fallbacks = 0
        self.relaxed = 0
        self.predicted_min_normal = math.inf
        pd = constrained.phase_data(exo, phase)
        self._rows = tuple((sl.start, fid) for sl, fid in zip(pd.slices, pd.contact_ids, strict=True))
        soles = set(exo.sole_frames.values()) if exo.sole_frames else set()
        self._flat = tuple(
            (sl.start, _sole_offsets(exo, c.frame))
            for c, sl in zip(phase.contacts, pd.slices, strict=True)
            if c.frame in soles and tuple(c.rows) == (0, 1, 5)
        )
        # unloading points (Phase.unloading): a flat sole's heel or toe share, or a point contact
        unload = set(phase.unloading)
        self._unload_share = {
            sl.start: ("heel" if _point_of(exo, c.frame, "heel") in unload else "toe")
            for c, sl in zip(phase.contacts, pd.slices, strict=True)
            if c.frame in soles
            and tuple(c.rows) == (0, 1, 5)
            and unload & {_point_of(exo, c.frame, "heel"), _point_of(exo, c.frame, "toe")}
        }
        self._unload_point = {
            sl.start for c, sl in zip(phase.contacts, pd.slices, strict=True) if c.frame in unload
        }
        self._unload_start: dict[int, float] = {}
        self._unload_pending: dict[int, tuple] = {}
        self._calls = 0
        self._sole_ids = {sl.start: fid for sl, fid in zip(pd.slices, pd.contact_ids, strict=True)}
        self.square = len(phase.independent) == 6
        self._plate = None
        self.relaxed_qp = RelaxedAllocation(self.qp.bounds, settings.relax_weight) if settings.relax else None
        self._smoother = _NearestAllocation(self.qp.bounds)
        self._level_rows = None
        self.relaxations = 0
        self._P_last = None

    def _unload_row(self, key: int, row, value0: float, P_prev):
        """The row ``value0 + row . P <= bound`` of an unloading point, the bound ramping from its
        predicted value at the phase's first sample (at that sample's P_Ld: the first sample has
        no bound) to ``-unload_force``."""
        s = self.settings
        if key not in self._unload_start:
            if P_prev is None:
                self._unload_pending[key] = (row, value0, float)
                return (row, -math.inf, math.inf, 0.0)
            self._unload_start[key] = value0 + float(row @ P_prev)
        u = min(self._calls / s.unload_samples, 1.0)
        bound = (1.0 - u) * self._unload_start[key] - u * s.unload_force
        return (row, -math.inf, bound - value0, 0.0)

    def _unload_tangent_rows(self, key: int, row, value0: float, P_prev):
        """The rows ``|value0 + row . P| <= bound`` of an unloading point contact's tangential
        force, the bound ramping from its magnitude at the phase's first sample (at that
        sample's P_Ld: the first sample has no bound) to ``unload_tangential`` over the same
        samples as its normal force."""
        s = self.settings
        key = -1 - key  # apart from the normal ramp's start
        if key not in self._unload_start:
            if P_prev is None:
                self._unload_pending[key] = (row, value0, abs)
                return []
            self._unload_start[key] = abs(value0 + float(row @ P_prev))
        u = min(self._calls / s.unload_samples, 1.0)
        bound = (1.0 - u) * self._unload_start[key] + u * s.unload_tangential
        return [(row, -math.inf, bound - value0, 0.0), (-row, -math.inf, bound + value0, 0.0)]

    def contact_rows(self, h, q, v, F_hm=None, foot_loads=None, P_prev=None):
        """``(normal, friction)``: lists of (row (6,) on P [N/N], lower, upper, its margin [N])
        at the state (normal rows: each contact's normal force, and with ``point_margin`` a flat
        foot's heel and toe shares; friction rows with ``mu``)."""
        s = self.settings
        if foot_loads is not None:  # the wearer's weight on the plates loads the contacts too
            if self._plate is None:
                from ..human.wearer import PlateWrench

                self._plate = PlateWrench(self.exo)
            W = self._plate(q, foot_loads)
            F_hm = W if F_hm is None else np.asarray(F_hm, dtype=float) + W
        lam0, Lam = self._contact_force_map(self.exo, self.phase, q, v, F_hm)  # leaves oMf at q
        lam0 = lam0 + Lam @ friction_torques(self.params, q[3:], v[3:])
        G = Lam * h  # lambda = lam0 + G P
        inf = math.inf
        normal, friction = [], []
        self._calls += 1
        share = self._share_margin
        for start, (x_h, x_t) in self._flat:  # heel, toe shares of a flat foot's F_n (local frame)
            unload = self._unload_share.get(start)
            if share is None and unload is None:
                continue
            R = self.exo.data.oMf[self._sole_ids[start]].rotation
            cth, sth = float(R[0, 0]), float(R[1, 0])
            n0 = -sth * lam0[start] + cth * lam0[start + 1]
            nG = -sth * G[start] + cth * G[start + 1]
            toe0 = (lam0[start + 2] - x_h * n0) / (x_t - x_h)
            toeG = (G[start + 2] - x_h * nG) / (x_t - x_h)
            for name, row, value0 in (("toe", toeG, toe0), ("heel", nG - toeG, n0 - toe0)):
                if name == unload:
                    normal.append(self._unload_row(start, row, value0, P_prev))
                elif share is not None:
                    normal.append((row, share - value0, inf, share))
        for start, fid in self._rows:
            R = self.exo.data.oMf[fid].rotation
            cth, sth = float(R[0, 0]), float(R[1, 0])
            n0 = -sth * lam0[start] + cth * lam0[start + 1]
            nG = -sth * G[start] + cth * G[start + 1]
            if start in self._unload_point:
                normal.append(self._unload_row(start, nG, n0, P_prev))
                if math.isfinite(s.unload_tangential):  # and its tangential force, to 0
                    t0 = cth * lam0[start] + sth * lam0[start + 1]
                    tG = cth * G[start] + sth * G[start + 1]
                    normal.extend(self._unload_tangent_rows(start, tG, t0, P_prev))
                continue
            normal.append((nG, s.normal_margin - n0, inf, s.normal_margin))
            if s.mu is not None:
                t0 = cth * lam0[start] + sth * lam0[start + 1]
                tG = cth * G[start] + sth * G[start + 1]
                for sign in (1.0, -1.0):
                    friction.append((sign * tG - s.mu * nG, -inf, s.mu * n0 - sign * t0, 0.0))
        return normal, friction

    def __call__(self, red, h, tau_d, q, *, v, F_hm=None, foot_loads=None, P_prev=None, **_) -> np.ndarray:
        self._level_rows = None
        P = self._allocate(red, h, tau_d, q, v, F_hm, foot_loads)
        n = self.settings.smoothing_samples
        if n and not self.square and P_prev is not None and self._level_rows is not None:
            target = P_prev + (P - P_prev) / n
            try:
                P = self._smoother.solve(red.B, h, tau_d, target, _stack(self._level_rows))
            except AllocationError:
                pass  # keep the QP's solution
        self._P_last = P
        # the unloading ramps start here, at this sample's force (a tangential ramp's magnitude)
        for key, (row, value0, start) in self._unload_pending.items():
            self._unload_start[key] = start(value0 + float(row @ P))
        self._unload_pending.clear()
        return P

    def _allocate(self, red, h, tau_d, q, v, F_hm, foot_loads) -> np.ndarray:
        normal, friction = self.contact_rows(h, q, v, F_hm, foot_loads, self._P_last)
        # the row sets tried, strictest first: all rows; without friction; the normal rows at
        # zero margin (forces that only just push)
        levels = [normal + friction] if friction else []
        levels += [normal, [(row, lower - margin, upper, 0.0) for row, lower, upper, margin in normal]]
        if self.relaxed_qp is not None:
            levels.append([])  # the cylinder bounds only: always feasible
        if self.square:
            P_plain = allocate_square(red.B, h, tau_d)
            if self.relaxed_qp is None:
                return P_plain
            return self._relaxed(red, h, tau_d, P_plain, levels)
        ratio = double_support_ratio_rows(self.exo, q) if self.double_flat else None
        exact = levels[:-2] if self.relaxed_qp is not None else levels[:-1]
        for level, rows in enumerate(exact):
            try:
                P = self.qp.solve(red.B, h, tau_d, ratio_rows=ratio, extra_inequalities=_stack(rows)).P_Ld
            except AllocationError:
                continue
            self._level_rows = rows
            self.relaxed += level > 0
            margin = self.settings.normal_margin
            self.predicted_min_normal = min(float(r[0] @ P) + margin - r[1] for r in normal)
            return P
        if self.relaxed_qp is not None:
            try:
                P_plain = self.qp.solve(red.B, h, tau_d, ratio_rows=ratio).P_Ld
            except AllocationError:  # tau_d beyond the cylinders: the relaxed QP still answers
                P_plain = self.relaxed_qp.c
            return self._relaxed(red, h, tau_d, P_plain, levels)
        self.fallbacks += 1
        return self.qp.solve(red.B, h, tau_d, ratio_rows=ratio).P_Ld

    def _relaxed(self, red, h, tau_d, P_plain, levels) -> np.ndarray:
        """The relaxed allocation with the strictest feasible row set of ``levels``; the plain
        one (counted in ``fallbacks``) when none is (the cylinder bounds)."""
        for level, rows in enumerate(levels):
            try:
                P = self.relaxed_qp.solve(red.B, h, tau_d, P_plain, _stack(rows))
            except AllocationError:
                continue
            self.relaxed += level > 0
            if not np.allclose(red.B @ (h * P), tau_d, rtol=1e-9, atol=1e-6):
                self.relaxations += 1
            return P
        self.fallbacks += 1
        return P_plain


def _point_of(exo, sole: str, point: str) -> str:
    """The name of a sole's heel or toe frame (``"l_sole"``, ``"heel"`` -> ``"l_heel"``)."""
    side = next((foot for foot, frame in exo.sole_frames.items() if frame == sole), None)
    return f"{ {'left': 'l', 'right': 'r'}.get(side, '') }_{point}"


def _stack(rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C (r, 6), l (r,), u (r,)) of rows (row, lower, upper, margin)."""
    if not rows:
        return np.zeros((0, 6)), np.zeros(0), np.zeros(0)
    return (np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows]))


def _sole_offsets(exo, sole: str) -> tuple[float, float]:
    """(heel x, toe x) [m] along a sole: its foot's heel and toe frames in the sole's frame."""
    import pinocchio as pin

    side = next((foot for foot, frame in exo.sole_frames.items() if frame == sole), None)
    prefix = {"left": "l", "right": "r"}.get(side, "")
    model = exo.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    S = data.oMf[exo.frame_id(sole)]
    heel = S.actInv(data.oMf[exo.frame_id(f"{prefix}_heel")]).translation[0]
    toe = S.actInv(data.oMf[exo.frame_id(f"{prefix}_toe")]).translation[0]
    return float(heel), float(toe)


class _NearestAllocation:
    """The cylinder forces nearest a target that give exactly ``B_r h P = tau_d`` and keep rows:
    ``min ||(P - target) / d||^2`` s.t. ``B_r h P = tau_d``, ``l <= C P <= u`` and the force
    bounds (d their half ranges), one warm-started proxsuite problem per number of rows
    (:class:`ContactAllocation`'s ``smoothing_samples``)."""

    def __init__(self, bounds):
        lo, hi = np.asarray(bounds.lower, dtype=float), np.asarray(bounds.upper, dtype=float)
        self.c, self.d = 0.5 * (hi + lo), 0.5 * (hi - lo)
        self._qps: dict[tuple[int, int], object] = {}

    def solve(self, B_r, h, tau_d, target, rows) -> np.ndarray:
        """P_Ld [N] (6,); AllocationError when infeasible."""

        c, d = self.c, self.d
        A = np.asarray(B_r, dtype=float) * (h * d)
        b = np.asarray(tau_d, dtype=float) - np.asarray(B_r, dtype=float) @ (h * c)
        scale = np.linalg.norm(A, axis=1)
        scale[scale == 0.0] = 1.0
        A, b = A / scale[:, None], b / scale
        H = 2.0 * np.eye(6)
        g = -2.0 * (np.asarray(target, dtype=float) - c) / d
        n_in, C, lo, hi = _normalised_rows(rows, c, d)
        return _solve_on_the_box(
            self._qps,
            (A.shape[0], n_in),
            1e-10,
            "nearest allocation",
            (H, g, A, b, C, lo, hi),
            n_eq=A.shape[0],
            n_in=n_in,
            c=c,
            d=d,
            tau_d=tau_d,
            lower=c - d,
            upper=c + d,
        )


class RelaxedAllocation:
    """The cylinder forces closest to delivering a virtual torque that keep linear rows.

    ``min_P ||B_r h P - tau_d||^2 / s^2 + w ||(P - P_plain) / d||^2`` subject to
    ``l <= C P <= u`` and the cylinder force bounds, with d the bounds' half ranges (the forces
    normalised as in :class:`~exo_pin.control.allocation.QPAllocator`), s the RMS row norm of
    ``B_r diag(h d)`` (so the problem is of order 1 whatever the moment arms) and
    w = ``relax_weight``: when the rows allow it, B_r h P = tau_d holds to within w (the plain
    allocation P_plain resolves what tau_d leaves free); when they do not, tau_d is missed by
    the least squares. One proxsuite dense problem per number of rows, warm-started.

    Args:
        bounds: :class:`~exo_pin.control.allocation.ForceBounds` [N].
        relax_weight: w > 0.
    """

    def __init__(self, bounds, relax_weight: float = 1e-6):
        self.lo, self.hi = np.asarray(bounds.lower, dtype=float), np.asarray(bounds.upper, dtype=float)
        self.c, self.d = 0.5 * (self.hi + self.lo), 0.5 * (self.hi - self.lo)
        self.w = float(relax_weight)
        self._qps: dict[int, object] = {}

    def solve(self, B_r, h, tau_d, P_plain, rows) -> np.ndarray:
        """P_Ld [N] (6,) for tau_d (k,) given B_r (k, 6), h (6,), the plain P_Ld (6,) and rows
        (C (r, 6), l (r,), u (r,)) on P. Raises AllocationError when infeasible."""

        c, d = self.c, self.d
        A = np.asarray(B_r, dtype=float) * (h * d)  # tau(P) = A p + tau(c), P = c + d p
        r0 = np.asarray(B_r, dtype=float) @ (h * c) - tau_d
        scale = max(float(np.linalg.norm(A)) / math.sqrt(A.shape[0]), 1e-12)  # H of order 1
        A, r0 = A / scale, r0 / scale
        p_plain = np.clip((np.asarray(P_plain, dtype=float) - c) / d, -1.0, 1.0)
        H = 2.0 * (A.T @ A + self.w * np.eye(6))
        g = 2.0 * (A.T @ r0 - self.w * p_plain)
        n_in, C, lo, hi = _normalised_rows(rows, c, d)
        return _solve_on_the_box(
            self._qps,
            n_in,
            1e-9,
            "relaxed allocation",
            (H, g, None, None, C, lo, hi),
            n_eq=0,
            n_in=n_in,
            c=c,
            d=d,
            tau_d=tau_d,
            lower=self.lo,
            upper=self.hi,
        )
