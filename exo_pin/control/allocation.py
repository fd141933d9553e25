"""Torque allocation: the desired cylinder load forces P_Ld for a virtual torque (paper Eq. 40).

The low-level controller (Eq. 39) asks for a generalized force ``tau_d`` (k,) on the phase's
independent coordinates; the six cylinders deliver ``B_r h P_L`` with ``B_r = S^T B_a``
(k, 6) the phase's reduced actuation matrix and ``h = diag(dx_L/dq)`` (6,) the moment arms
(Eq. 34). Allocation finds ``P_Ld`` (6,) [N] with

    B_r h P_Ld = tau_d.                                                      (Eq. 40, Step 2)

- Single support (k = 6) is square: :func:`allocate_square`.
- Double support (k = 3) adds the paper's ratio rule (Eq. 40)
  ``J_ubL^-T tau_L / J_ubR^-T tau_R = x_TR / x_TL``: the wrench each leg exerts at the back
  is shared in the inverse ratio of the horizontal back-to-ankle distances (the leg whose
  ankle is nearer the back carries more). Written division-free as three linear rows
  (:func:`ratio_rule_rows`, :func:`double_support_ratio_rows`) and stacked under
  ``B_r h P_Ld = tau_d`` into a square system: :func:`allocate_ratio`.
- Every overactuated phase (double support, heel strike, toe off) can also use the QP
  :class:`QPAllocator` (proxsuite, warm-started): the ratio rule or a preferred force as the
  objective, the equality above, the cylinder force bounds (:func:`force_bounds`) and
  optional extra inequality rows (contact feasibility).
- Contact-aware allocation (:class:`ContactAllocation`, :class:`ContactAwareAllocator`, in
  :mod:`exo_pin.control.contact_allocation` and importable from here; off by default): at a
  given state the ground wrenches are affine in the cylinder forces,
  ``lambda = lambda_0 + Lambda (h P_L + tau_friction)``
  (:func:`exo_pin.constrained.contact_force_map`), so "every contact's normal force >= a
  margin" (optionally friction within mu) are linear rows on P_Ld for :class:`QPAllocator`.

Why the ratio rows are what they are. With the left sole fixed, the back moves with the left
joints by ``v_b = J_ubL q'_L``; with the right sole fixed, by ``v_b = J_ubR q'_R``. In double
support both hold, so ``q'_R = J_ubR^-1 J_ubL q'_L`` and virtual power gives the reduced
actuation ``B_r tau = tau_L + J_ubL^T J_ubR^-T tau_R = J_ubL^T (F_L + F_R)`` with
``F_L = J_ubL^-T tau_L``, ``F_R = J_ubR^-T tau_R`` the two legs' back wrenches. The equality
fixes ``F_L + F_R = J_ubL^-T tau_d``; the ratio rule fixes the split
``F_L = x_TR / (x_TL + x_TR) (F_L + F_R)``. The joint order and sign convention of the right
leg cancel in ``J_ubR^-T tau_R``, so our chain order ``tau_R = tau[3:6]`` (q4, q5, q6) gives the
paper's ``[tau6, tau5, tau4]`` result.

Choices the paper leaves open: ``x_TL``, ``x_TR`` are unsigned distances (the paper's word).
With the back between the ankles this is the lever rule of a load shared by two supports; with
the back ahead of both (a forward-leaning trunk, common in our DSP states) both shares stay
positive and the nearer ankle's leg still carries more (the lever rule would make the far leg
pull). The square solves do not apply the force bounds (the QP does).

The hot-path functions check shapes and nothing else (they run at 10 kHz); the small dense
algebra is in numba kernels (``inverse_equilibrated`` and friends, in
:mod:`exo_pin._kernels.allocation`), which the tests hold against numpy.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from proxsuite import proxqp

# The small dense algebra lives in exo_pin._kernels.allocation (C2's fused compiled tick
# calls it too).
from .._kernels import allocation as _kernels
from ..exceptions import AllocationError, ParameterError, ShapeError, SingularConstraintError
from ..hydraulics import HydraulicParameters
from .qp_polish import polish

__all__ = [
    "EVEN_SPLIT_DISTANCE",
    "LEFT_ANKLE_FRAME",
    "RIGHT_ANKLE_FRAME",
    "SINGULAR_CONDITION",
    "Allocation",
    "AllocationError",
    "ContactAllocation",
    "ContactAwareAllocator",
    "DoubleSupportGeometry",
    "ForceBounds",
    "QPAllocator",
    "allocate_ratio",
    "allocate_square",
    "double_support_geometry",
    "double_support_ratio_rows",
    "force_bounds",
    "ratio_rule_rows",
]

#: Frame whose origin is the left ankle axis (the left shank's joint frame).
LEFT_ANKLE_FRAME = "l_shank"
#: Frame whose origin is the right ankle axis (the right foot's joint frame).
RIGHT_ANKLE_FRAME = "r_foot"
#: A square system whose row-equilibrated condition estimate ``n max|A_s^-1|`` exceeds this
#: is singular (A_s: each row of A divided by its largest entry).
SINGULAR_CONDITION = 1e12
#: Below this x_TL + x_TR [m] the load is split evenly (the back above both ankles).
EVEN_SPLIT_DISTANCE = 1e-9
#: |p| within this of 1 (normalised force) counts as on a bound.
_ACTIVE_TOLERANCE = 1e-6
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_N = 6
_NO_ROWS = np.zeros((0, _N))


class ForceBounds(NamedTuple):
    """Cylinder load-force bounds [N], each shape (6,): ``lower <= P_L <= upper``."""

    lower: np.ndarray
    upper: np.ndarray


class Allocation(NamedTuple):
    """Result of :meth:`QPAllocator.solve`.

    Attributes:
        P_Ld: desired cylinder load forces [N], shape (6,).
        status: ``"solved"`` (any other outcome raises :class:`AllocationError`).
        iterations: proxsuite iterations of this call (0 when the warm start was optimal).
        active_bounds: cylinders whose force sits on a bound (within 1e-6 of the half range
            ``(upper - lower) / 2``), shape (6,) bool.
    """

    P_Ld: np.ndarray
    status: str
    iterations: int
    active_bounds: np.ndarray

    def residual(self, B_r, h, tau_d) -> np.ndarray:
        """Equality residual ``B_r h P_Ld - tau_d`` [N m], shape (k,)."""
        return (np.asarray(B_r, dtype=float) * np.asarray(h, dtype=float)) @ self.P_Ld - np.asarray(tau_d)


class DoubleSupportGeometry(NamedTuple):
    """What the ratio rule (Eq. 40) needs at a double-support configuration.

    Attributes:
        J_back_left: planar Jacobian (vx, vy, wz) of the back w.r.t. q1..q3 with the left
            sole fixed, shape (3, 3) [m/rad; m/rad; 1].
        J_back_right: the same w.r.t. q4..q6 (columns in that order) with the right sole
            fixed, shape (3, 3).
        x_TL: horizontal distance back -> left ankle [m], >= 0.
        x_TR: horizontal distance back -> right ankle [m], >= 0.
    """

    J_back_left: np.ndarray
    J_back_right: np.ndarray
    x_TL: float
    x_TR: float


# ----------------------------------------------------------------------------- helpers
def _array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as float64 of ``shape`` (no copy for arrays that already are)."""
    arr = value if type(value) is np.ndarray and value.dtype == np.float64 else np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ShapeError(f"{name}: expected shape {shape}, got {arr.shape}")
    return arr


def _torque_matrix(B_r) -> np.ndarray:
    B = B_r if type(B_r) is np.ndarray and B_r.dtype == np.float64 else np.asarray(B_r, dtype=float)
    if B.ndim != 2 or B.shape[1] != _N or not 1 <= B.shape[0] <= _N:
        raise ShapeError(f"B_r: expected shape (k, 6) with 1 <= k <= 6, got {B.shape}")
    return B


def _singular(what: str, A: np.ndarray, cond: float) -> SingularConstraintError:
    with np.errstate(all="ignore"):
        sv = np.linalg.svd(np.nan_to_num(A), compute_uv=False)
    return SingularConstraintError(
        f"{what} is singular (condition estimate {cond:.2e} > {SINGULAR_CONDITION:.0e}; "
        f"singular values {sv[0]:.2e} .. {sv[-1]:.2e})"
    )


# ----------------------------------------------------------------------------- bounds
def force_bounds(params: HydraulicParameters) -> ForceBounds:
    """Cylinder load-force bounds [N], each shape (6,).

    ``P_L = A1 P1 - A2 P2`` with both chamber pressures in ``[P_r, P_s]`` spans
    ``[A1 P_r - A2 P_s, A1 P_s - A2 P_r]``.
    """
    A1, A2 = params.cap_area, params.rod_side_area
    P_s, P_r = params.supply_pressure, params.return_pressure
    return ForceBounds(A1 * P_r - A2 * P_s, A1 * P_s - A2 * P_r)


# ----------------------------------------------------------------------------- square solves
def allocate_square(B_r, h, tau_d) -> np.ndarray:
    """Single support: solve ``B_r h P_Ld = tau_d`` directly (k = 6).

    Args:
        B_r: reduced actuation matrix, shape (6, 6).
        h: moment arms dx_L/dq [m/rad], shape (6,).
        tau_d: virtual torque [N m], shape (6,).
    Returns:
        P_Ld [N], shape (6,) (a new array). Force bounds are not applied.
    Raises:
        SingularConstraintError: ``B_r h`` is singular.
    """
    B = _array("B_r", B_r, (_N, _N))
    h = _array("h", h, (_N,))
    tau_d = _array("tau_d", tau_d, (_N,))
    P, cond = _kernels.solve_stacked(B, _NO_ROWS, h, tau_d)
    if not cond <= SINGULAR_CONDITION:
        raise _singular("allocate_square: B_r h", B * h, cond)
    return P


def ratio_rule_rows(J_back_left, J_back_right, x_TL: float, x_TR: float) -> np.ndarray:
    """The ratio rule (Eq. 40) as three linear rows ``R tau = 0``, shape (3, 6).

    ``J_ubL^-T tau_L / J_ubR^-T tau_R = x_TR / x_TL`` written division-free,

        w_L J_ubL^-T tau[0:3] - w_R J_ubR^-T tau[3:6] = 0,   (w_L, w_R) = (x_TL, x_TR) / (x_TL + x_TR),

    i.e. ``R = [w_L J_ubL^-T, -w_R J_ubR^-T]`` [1/m, 1/m, 1 per row] acting on the joint torques
    ``tau = h P_Ld`` (so ``R * h`` acts on P_Ld). Dividing by ``x_TL + x_TR`` makes the
    weights dimensionless; when both distances vanish (the back above both ankles) the split
    is even.

    Args:
        J_back_left: back Jacobian w.r.t. q1..q3, left sole fixed, shape (3, 3).
        J_back_right: back Jacobian w.r.t. q4..q6 (columns in that order), right sole fixed,
            shape (3, 3).
        x_TL, x_TR: horizontal distances back -> left / right ankle [m], >= 0.
    Raises:
        SingularConstraintError: a leg's back Jacobian is singular (straight knee).
        ParameterError: a distance is negative or not finite.
    """
    J_L = _array("J_back_left", J_back_left, (3, 3))
    J_R = _array("J_back_right", J_back_right, (3, 3))
    x_TL, x_TR = float(x_TL), float(x_TR)
    if not (x_TL >= 0.0 and x_TR >= 0.0 and math.isfinite(x_TL + x_TR)):
        raise ParameterError(f"ratio_rule_rows: x_TL, x_TR: expected distances >= 0 [m], got {x_TL}, {x_TR}")
    total = x_TL + x_TR
    w_L, w_R = (x_TL / total, x_TR / total) if total > EVEN_SPLIT_DISTANCE else (0.5, 0.5)
    R, cond_L, cond_R = _kernels.ratio_rows(J_L, J_R, w_L, w_R)  # Eq. 40, division-free
    if not cond_L <= SINGULAR_CONDITION:
        raise _singular("ratio_rule_rows: the left leg's back Jacobian J_ubL", J_L, cond_L)
    if not cond_R <= SINGULAR_CONDITION:
        raise _singular("ratio_rule_rows: the right leg's back Jacobian J_ubR", J_R, cond_R)
    return R


def allocate_ratio(B_r, h, tau_d, ratio_rows) -> np.ndarray:
    """Double support by the paper's ratio rule (Eq. 40): one square 6 x 6 solve.

    Solves ``[B_r h; R h] P_Ld = [tau_d; 0]``.

    Args:
        B_r: reduced actuation matrix, shape (k, 6) (k = 3 in double support).
        h: moment arms [m/rad], shape (6,).
        tau_d: virtual torque [N m], shape (k,).
        ratio_rows: R from :func:`ratio_rule_rows`, shape (6 - k, 6).
    Returns:
        P_Ld [N], shape (6,) (a new array). Force bounds are not applied (see :class:`QPAllocator`).
    Raises:
        SingularConstraintError: the stacked system is singular.
    """
    B = _torque_matrix(B_r)
    k = B.shape[0]
    h = _array("h", h, (_N,))
    tau_d = _array("tau_d", tau_d, (k,))
    R = _array("ratio_rows", ratio_rows, (_N - k, _N))
    P, cond = _kernels.solve_stacked(B, R, h, tau_d)
    if not cond <= SINGULAR_CONDITION:
        raise _singular("allocate_ratio: [B_r h; R h]", np.vstack((B, R)) * h, cond)
    return P


# ----------------------------------------------------------------------------- geometry
def double_support_geometry(exo, q) -> DoubleSupportGeometry:
    """Back Jacobians of each leg and back-to-ankle distances at a configuration q (9,).

    ``J_back_left`` = columns q1..q3 of the back's planar Jacobian relative to the left sole,
    ``J_back_right`` = columns q4..q6 of the back's planar Jacobian relative to the right sole
    (relative to a body s: ``v_rel = v_b - v_s - w_s x (p_b - p_s)``, ``w_rel = w_b - w_s``);
    the ankles are the origins of :data:`LEFT_ANKLE_FRAME` and :data:`RIGHT_ANKLE_FRAME`.
    Defined at any q; meaningful in double support. Uses (and overwrites) ``exo.data``.

    Args:
        exo: an :class:`~exo_pin.model.ExoModel`.
        q: configuration [m, m, rad, rad x 6], shape (9,).
    """
    model, data = exo.model, exo.data
    q = _array("q", q, (model.nq,))
    sole = exo.sole_frames
    back, l_sole, r_sole, l_ankle, r_ankle = exo.frame_ids(
        ("back", sole["left"], sole["right"], LEFT_ANKLE_FRAME, RIGHT_ANKLE_FRAME)
    )
    pin.computeJointJacobians(model, data, q)  # also the joint placements
    place = pin.updateFramePlacement  # five frames only: cheaper than updateFramePlacements
    p_b = place(model, data, back).translation
    J_L, J_R = _kernels.leg_jacobians(
        pin.getFrameJacobian(model, data, back, _LWA),
        pin.getFrameJacobian(model, data, l_sole, _LWA),
        pin.getFrameJacobian(model, data, r_sole, _LWA),
        p_b,
        place(model, data, l_sole).translation,
        place(model, data, r_sole).translation,
    )
    x_b = float(p_b[0])
    x_TL = abs(x_b - float(place(model, data, l_ankle).translation[0]))
    x_TR = abs(x_b - float(place(model, data, r_ankle).translation[0]))
    return DoubleSupportGeometry(J_L, J_R, x_TL, x_TR)


def double_support_ratio_rows(exo, q) -> np.ndarray:
    """The ratio rows R (3, 6) of Eq. 40 at a double-support configuration q (9,).

    ``ratio_rule_rows(*double_support_geometry(exo, q))``; pass R to :func:`allocate_ratio`
    or :meth:`QPAllocator.solve`.
    """
    J_L, J_R, x_TL, x_TR = double_support_geometry(exo, q)
    return ratio_rule_rows(J_L, J_R, x_TL, x_TR)


# ----------------------------------------------------------------------------- QP
_STATUS = {
    proxqp.PROXQP_SOLVED: "solved",
    proxqp.PROXQP_MAX_ITER_REACHED: "max_iter_reached",
    proxqp.PROXQP_PRIMAL_INFEASIBLE: "primal_infeasible",
    proxqp.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: "solved_closest_primal_feasible",
    proxqp.PROXQP_DUAL_INFEASIBLE: "dual_infeasible",
    proxqp.PROXQP_NOT_RUN: "not_run",
}


class QPAllocator:
    """Torque allocation by a dense QP (proxsuite), warm-started between calls.

    In the normalised forces ``p = (P - c) / d`` (``c``, ``d`` the centre and half range of
    the bounds, so the bounds are ``-1 <= p <= 1``) it solves

        min_p  ||R h P||^2 / sigma + w_reg sum_i W_i (p_i - p_pref,i)^2   (with ratio rows R)
        min_p  sum_i W_i (p_i - p_pref,i)^2                               (without)
        s.t.   B_r h P = tau_d                        (Eq. 40; rows scaled to unit norm)
               lower <= P <= upper                    (:func:`force_bounds`; box constraints)
               l <= C P <= u                          (optional ``extra_inequalities``)

    with ``sigma`` the mean diagonal of the ratio term's Hessian, so that ``w_reg`` is
    relative. With ratio rows and no bound active the solution is :func:`allocate_ratio`'s up
    to about ``w_reg`` relative. The problem is normalised here, so proxsuite's own
    preconditioner is off. One proxsuite problem per (k, number of extra rows) is built on first
    use and warm-started from its previous solution afterwards; a failed solve discards it.

    Args:
        params: hydraulic parameters (the force bounds come from them).
        n_torques: k of the phase this allocator serves (that problem is built now); other k
            are built on demand. Default: on demand.
        weights: W (6,), > 0, on the normalised forces; default ones.
        regularization: w_reg >= 0 (default 1e-10); only used with ratio rows.
        eps_abs: proxsuite's absolute tolerance on the normalised problem (default 1e-10).
        max_iter: proxsuite's iteration limit (default 200).
    """

    def __init__(
        self,
        params: HydraulicParameters,
        n_torques: int | None = None,
        *,
        weights=None,
        regularization: float = 1e-10,
        eps_abs: float = 1e-10,
        max_iter: int = 200,
    ):
        lo, hi = force_bounds(params)
        if not (hi > lo).all():
            raise ParameterError(f"QPAllocator: force bounds must satisfy lower < upper, got {lo}, {hi}")
        self.bounds = ForceBounds(lo, hi)
        self._c = 0.5 * (hi + lo)  # centre [N]
        self._d = 0.5 * (hi - lo)  # half range [N]
        W = np.ones(_N) if weights is None else np.array(_array("weights", weights, (_N,)))
        if not (np.isfinite(W).all() and (W > 0).all()):
            raise ParameterError(f"QPAllocator: weights: expected 6 positive numbers, got {W.tolist()}")
        self.weights = W
        w = float(regularization)
        if not (math.isfinite(w) and w >= 0.0):
            raise ParameterError(
                f"QPAllocator: regularization: expected a number >= 0, got {regularization!r}"
            )
        self.regularization = w
        self.eps_abs = _positive_setting("eps_abs", eps_abs)
        self.max_iter = int(_positive_setting("max_iter", max_iter))
        self._qps: dict[tuple[int, int], proxqp.dense.QP] = {}
        self._ready: set[tuple[int, int]] = set()  # problems initialised (warm-startable)
        self._box_lo, self._box_hi = -np.ones(_N), np.ones(_N)
        self._p_zero = -self._c / self._d  # P_pref = 0 in normalised forces
        if n_torques is not None:
            if not 1 <= int(n_torques) <= _N:
                raise ParameterError(f"QPAllocator: n_torques: expected 1..6, got {n_torques!r}")
            self._problem(int(n_torques), 0)

    def _problem(self, k: int, n_in: int) -> proxqp.dense.QP:
        qp = self._qps.get((k, n_in))
        if qp is None:
            qp = proxqp.dense.QP(_N, k, n_in, True)
            s = qp.settings
            s.eps_abs, s.eps_rel, s.max_iter = self.eps_abs, 0.0, self.max_iter
            s.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            s.verbose = False
            self._qps[(k, n_in)] = qp
        return qp

    def reset(self) -> None:
        """Forget the warm starts (e.g. after a discontinuity)."""
        self._qps.clear()
        self._ready.clear()

    def solve(self, B_r, h, tau_d, ratio_rows=None, P_pref=None, extra_inequalities=None) -> Allocation:
        """Allocate ``tau_d`` over the six cylinders.

        Args:
            B_r: reduced actuation matrix, shape (k, 6).
            h: moment arms [m/rad], shape (6,).
            tau_d: virtual torque [N m], shape (k,).
            ratio_rows: R (r, 6) acting on joint torques (:func:`ratio_rule_rows`), or None.
            P_pref: preferred forces [N], shape (6,); default zero.
            extra_inequalities: ``(C, l, u)`` with C (m, 6) acting on P_Ld [N] and l, u (m,);
                +-inf for one-sided rows.
        Returns:
            :class:`Allocation`.
        Raises:
            AllocationError: the problem is infeasible, or the solver did not converge.
        """
        B = _torque_matrix(B_r)
        k = B.shape[0]
        h = _array("h", h, (_N,))
        tau_d = _array("tau_d", tau_d, (k,))
        c, d = self._c, self._d
        p_pref = self._p_zero if P_pref is None else (_array("P_pref", P_pref, (_N,)) - c) / d
        if ratio_rows is None:
            R = _NO_ROWS
        else:
            R = np.asarray(ratio_rows, dtype=float)
            if R.ndim != 2 or R.shape[1] != _N:
                raise ShapeError(f"ratio_rows: expected shape (r, 6), got {R.shape}")
        H, g, A, b = _kernels.qp_data(B, h, tau_d, c, d, R, self.weights, self.regularization, p_pref)
        if extra_inequalities is None:
            n_in, C, l, u = 0, None, None, None
        else:
            C, l, u = self._inequalities(extra_inequalities)
            n_in = C.shape[0]
        key = (k, n_in)
        qp = self._problem(k, n_in)
        if key in self._ready:
            qp.update(H, g, A, b, C, l, u, self._box_lo, self._box_hi)
        else:
            qp.init(H, g, A, b, C, l, u, self._box_lo, self._box_hi, compute_preconditioner=False)
            self._ready.add(key)
        qp.solve()
        res = qp.results
        info = res.info
        if info.status != proxqp.PROXQP_SOLVED:
            self._qps.pop(key, None)  # a fresh problem next time: no warm start from a failure
            self._ready.discard(key)
            raise self._failure(_STATUS.get(info.status, str(info.status)), int(info.iter), tau_d)
        p = polish(res, H, g, A, b, C, l, u, self._box_lo, self._box_hi).x  # exact, deterministic
        active = np.abs(np.abs(p) - 1.0) <= _ACTIVE_TOLERANCE
        return Allocation(c + d * p, "solved", int(info.iter), active)

    def _inequalities(self, extra) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``l <= C0 P <= u`` as ``l_n <= C_n p <= u_n`` with unit-norm rows."""
        C0, l0, u0 = extra
        C0 = np.asarray(C0, dtype=float)
        if C0.ndim != 2 or C0.shape[1] != _N:
            raise ShapeError(f"extra_inequalities: C: expected shape (m, 6), got {C0.shape}")
        m = C0.shape[0]
        l0 = _array("extra_inequalities: l", l0, (m,))
        u0 = _array("extra_inequalities: u", u0, (m,))
        C = C0 * self._d
        norm = np.sqrt(np.einsum("ij,ij->i", C, C))
        norm[norm == 0.0] = 1.0
        C /= norm[:, None]
        Cc = C0 @ self._c
        return C, (l0 - Cc) / norm, (u0 - Cc) / norm

    def _failure(self, status: str, iterations: int, tau_d: np.ndarray) -> AllocationError:
        lo, hi = self.bounds
        return AllocationError(
            f"torque allocation failed ({status} after {iterations} iterations): no cylinder forces "
            f"within lower {np.round(lo, 3).tolist()} N and upper {np.round(hi, 3).tolist()} N give "
            f"B_r h P_Ld = tau_d = {np.round(tau_d, 6).tolist()} N m",
            tau_d.copy(),
            lo,
            hi,
            status,
        )


def _positive_setting(name: str, value) -> float:
    x = float(value)
    if not (math.isfinite(x) and x > 0.0):
        raise ParameterError(f"QPAllocator: {name}: expected a positive number, got {value!r}")
    return x


# Contact-aware allocation builds on QPAllocator: defined in its own module, importable from here.
from .contact_allocation import ContactAllocation, ContactAwareAllocator  # noqa: E402
