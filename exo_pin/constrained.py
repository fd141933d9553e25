"""The multiphase constrained layer (paper Eqs. 3-26, DESIGN.md section 4).

One general model (Eq. 2) plus a phase's holonomic constraints gives that phase's dynamics.
Every function here takes a :class:`~exo_pin.model.RigidBodyModel` (the exoskeleton, or any
Pinocchio robot) and a :class:`~exo_pin.phases.Phase` (data); none branches on the phase.

- :func:`forward_dynamics` solves the KKT system
  ``[M  -J_c^T; J_c  0] [q''; lambda] = [B_a tau + J_hm^T F_hm - C q' - G; -gamma]``
  (Eqs. 6, 12, 16, 22 written once); ``lambda`` are the ground wrenches on the robot.
- :func:`reduced_model` builds the phase's reduced model
  ``M_r q''_ind + C_r q'_ind + G_r = B_r tau + J_hm,r^T F_hm`` with ``q' = S q'_ind``:
  the paper's M_Lsp, M_Rsp, M_Dsp, M_Hs, B_Dsp, B_Hs ... (Eqs. 7-8, 13-14, 17-19, 24-26) are
  all this one construction with other rows and independent sets.
- :func:`solve_closure` is the paper's ``invkine``: it solves the dependent coordinates from
  the independent ones and the fixed contact poses; :func:`project_velocity` makes a velocity
  consistent; :func:`impact_map` is the plastic impact when a contact locks;
  :func:`contact_feasibility` checks unilateral contact, friction and centre of pressure.

Conventions: rows of J_c are the locked rows of each contact frame's LOCAL_WORLD_ALIGNED
spatial Jacobian (planar: vx, vy, wz); ``gamma = J_c' v`` is the classical acceleration of the
contact points at zero joint acceleration. ``lambda`` follows the contacts' rows in order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv as _dgesv

from . import _validate
from ._kernels.reduction import reduce_phase, reduce_phase_planar
from .exceptions import ClosureError, ParameterError, SingularConstraintError, UnreachableStanceError
from .model import INTERACTION_FRAMES, RigidBodyModel
from .phases import Phase

__all__ = [
    "ClosureResult",
    "ConstraintKinematics",
    "ContactFeasibility",
    "FeasibilityReport",
    "ForwardDynamics",
    "ImpactResult",
    "ReducedModel",
    "constraint_kinematics",
    "contact_feasibility",
    "contact_force_map",
    "contact_targets",
    "forward_dynamics",
    "impact_map",
    "interaction_force",
    "planar_target",
    "project_state",
    "project_velocity",
    "reduced_forward_dynamics",
    "reduced_model",
    "reduced_model_reference",
    "reduced_regressor",
    "solve_closure",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_PLANAR = np.array((0, 1, 5))
#: Smallest singular value of J_dep below which the constraint is called singular.
SINGULAR_TOLERANCE = 1e-6


# ----------------------------------------------------------------------------- indexing
@dataclass(frozen=True)
class _PhaseIndex:
    """Per (robot, phase) constant indexing, computed once and cached on the robot."""

    contact_ids: tuple[int, ...]
    row_index: tuple[np.ndarray, ...]  # rows (into 6) per contact
    slices: tuple[slice, ...]  # where each contact's rows sit in J_c
    m: int
    ind: np.ndarray
    dep: np.ndarray
    hm_ids: tuple[int, ...]  # interaction frame ids (planar robots)
    controlled_rows: np.ndarray  # into the stacked (3 * n_interaction) interaction rows
    flat_rows: np.ndarray  # locked rows into the (n_contacts * 6) stacked spatial Jacobians
    perm: np.ndarray  # columns reordered [dep..., ind...]
    work: dict = field(default_factory=dict, compare=False, repr=False)  # reusable buffers


def _index(robot: RigidBodyModel, phase: Phase) -> _PhaseIndex:
    hit = robot._cache.get(id(phase))  # hashing a Phase costs microseconds: look up by identity first
    if hit is not None and hit[0] is phase:
        return hit[1]
    key = ("phase", phase)
    cached = robot._cache.get(key)
    if cached is not None:
        robot._cache[id(phase)] = (phase, cached)
        return cached
    nv = robot.model.nv
    ids, rows, slices = [], [], []
    start = 0
    for c in phase.contacts:
        ids.append(robot.frame_id(c.frame))
        rows.append(np.array(c.rows))
        slices.append(slice(start, start + len(c.rows)))
        start += len(c.rows)
    ind = np.array(phase.independent, dtype=int)
    if ind.size and (ind.min() < 0 or ind.max() >= nv):
        raise ParameterError(
            f"phase {phase.name}: independent indices must be in 0..{nv - 1}, got {phase.independent}"
        )
    dep = np.array(phase.dependent(nv), dtype=int)
    if dep.size != start:
        raise ParameterError(
            f"phase {phase.name}: {start} locked rows but {dep.size} dependent coordinates "
            f"(nv {nv} - {ind.size} independent); they must be equal"
        )
    hm_frames = [f for f in INTERACTION_FRAMES if f in robot._frame_ids] if robot.planar else []
    hm_ids = tuple(robot.frame_id(f) for f in hm_frames)
    controlled = []
    for comp in phase.controlled:
        k = hm_frames.index(comp.frame)
        controlled.extend(3 * k + r for r in comp.rows)
    flat_rows = np.array([6 * k + r for k, c in enumerate(phase.contacts) for r in c.rows], dtype=int)
    out = _PhaseIndex(
        tuple(ids),
        tuple(rows),
        tuple(slices),
        start,
        ind,
        dep,
        hm_ids,
        np.array(controlled, dtype=int),
        flat_rows,
        np.concatenate((dep, ind)).astype(int),
    )
    robot._cache[key] = out
    robot._cache[id(phase)] = (phase, out)
    return out


# ----------------------------------------------------------------------------- kinematics
class ConstraintKinematics(NamedTuple):
    """Stacked locked rows of a phase at (q, v).

    Attributes:
        J: constraint Jacobian J_c, shape (m, nv).
        gamma: drift J_c' v (classical acceleration at zero q''), shape (m,).
        Jdot: time derivative of J_c along v, shape (m, nv) (None unless asked for).
    """

    J: np.ndarray
    gamma: np.ndarray
    Jdot: np.ndarray | None


def _kinematics(robot: RigidBodyModel, idx: _PhaseIndex, q, v, with_jdot: bool) -> ConstraintKinematics:
    model, data = robot.model, robot.data
    J = np.empty((idx.m, model.nv))
    gamma = np.empty(idx.m)
    Jdot = np.empty((idx.m, model.nv)) if with_jdot else None
    if with_jdot:
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
    else:
        pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    for fid, rows, sl in zip(idx.contact_ids, idx.row_index, idx.slices, strict=True):
        J[sl] = pin.getFrameJacobian(model, data, fid, _LWA).take(rows, axis=0)
        if with_jdot:
            Jdot[sl] = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA).take(rows, axis=0)
    if with_jdot:
        # d/dt of the LOCAL_WORLD_ALIGNED Jacobian times v is the classical acceleration.
        np.dot(Jdot, v, out=gamma)
    else:
        pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
        for fid, rows, sl in zip(idx.contact_ids, idx.row_index, idx.slices, strict=True):
            gamma[sl] = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector.take(rows)
    return ConstraintKinematics(J, gamma, Jdot)


def constraint_kinematics(
    robot: RigidBodyModel, phase: Phase, q, v, *, with_jdot: bool = False
) -> ConstraintKinematics:
    """J_c, gamma (and J_c') of a phase at (q [nq], v [nv])."""
    q = _validate.vector("q", q, robot.model.nq)
    v = _validate.vector("v", v, robot.model.nv)
    return _kinematics(robot, _index(robot, phase), q, v, with_jdot)


def _interaction_jacobian(robot: RigidBodyModel, idx: _PhaseIndex) -> np.ndarray:
    """Stacked planar Jacobians of the interaction frames, shape (3 n, nv) (kinematics done)."""
    model, data = robot.model, robot.data
    n = len(idx.hm_ids)
    out6 = np.empty((n, 6, model.nv))
    for k, fid in enumerate(idx.hm_ids):
        out6[k] = pin.getFrameJacobian(model, data, fid, _LWA)
    return out6.take(_PLANAR, axis=1).reshape(3 * n, model.nv)


def _stack_interaction(robot: RigidBodyModel, idx: _PhaseIndex, F_hm) -> np.ndarray | None:
    """F_hm as a stacked vector (3 n,) in INTERACTION_FRAMES order; None when absent."""
    if F_hm is None:
        return None
    n = 3 * len(idx.hm_ids)
    if isinstance(F_hm, Mapping):
        out = np.zeros(n)
        names = [f for f in INTERACTION_FRAMES if f in robot._frame_ids]
        for name, wrench in F_hm.items():
            if name not in names:
                from .exceptions import UnknownNameError

                raise UnknownNameError("interaction frame", name, names)
            k = names.index(name)
            out[3 * k : 3 * k + 3] = _validate.vector(f"F_hm[{name!r}]", wrench, 3)
        return out
    return _validate.vector("F_hm", F_hm, n)


def interaction_force(robot: RigidBodyModel, q, F_hm) -> np.ndarray:
    """Generalized force ``J_hm^T F_hm`` [N, N m], shape (nv,).

    ``F_hm`` maps interaction frames to planar wrenches [Fx N, Fy N, Tz N m] (or is the
    stacked (9,) vector back, l_cuff, r_cuff).
    """
    q = _validate.vector("q", q, robot.model.nq)
    idx = _index(robot, _NO_PHASE)
    F = _stack_interaction(robot, idx, F_hm)
    pin.computeJointJacobians(robot.model, robot.data, q)
    pin.updateFramePlacements(robot.model, robot.data)
    return _interaction_jacobian(robot, idx).T @ F


_NO_PHASE = Phase("free", "no contact", (), (), ())


# ----------------------------------------------------------------------------- forward dynamics
class ForwardDynamics(NamedTuple):
    """Result of the KKT forward dynamics of a phase.

    Attributes:
        qdd: generalized acceleration q'' [m/s^2, rad/s^2], shape (nv,).
        contact_forces: lambda, the ground wrench rows on the robot in contact order,
            shape (m,) [N, N m]; see ``by_contact``.
        by_contact: contact frame -> its rows of lambda (planar: [Fx, Fy(, Tz)] at that frame).
        F_L: net ground wrench on the left foot at ``l_sole`` [Fx N, Fy N, Tz N m], world
            axes, zero when the foot is free; None for robots without soles.
        F_R: the same for the right foot at ``r_sole``.
    """

    qdd: np.ndarray
    contact_forces: np.ndarray
    by_contact: dict[str, np.ndarray]
    F_L: np.ndarray | None
    F_R: np.ndarray | None


def forward_dynamics(robot: RigidBodyModel, phase: Phase, q, v, tau, F_hm=None) -> ForwardDynamics:
    """KKT forward dynamics of a phase (Eqs. 6, 12, 16, 22 in one).

    Args:
        robot: the model (e.g. :class:`~exo_pin.model.ExoModel`).
        phase: the walking phase (its locked rows).
        q: configuration, shape (nq,). v: velocity, shape (nv,).
        tau: actuator torques [N m], shape (nu,) (six joint torques for the exoskeleton).
        F_hm: interaction wrenches on the exoskeleton, a mapping frame -> [Fx, Fy, Tz] or the
            stacked (9,) vector (back, l_cuff, r_cuff); None for none.
    Returns:
        :class:`ForwardDynamics`.
    """
    model, data = robot.model, robot.data
    q = _validate.vector("q", q, model.nq)
    v = _validate.vector("v", v, model.nv)
    tau = _validate.vector("tau", tau, robot.B_a.shape[1])
    idx = _index(robot, phase)
    F = _stack_interaction(robot, idx, F_hm)
    kin = _kinematics(robot, idx, q, v, with_jdot=False)
    rhs = robot.B_a @ tau - pin.nonLinearEffects(model, data, q, v)
    if F is not None:
        rhs += _interaction_jacobian(robot, idx).T @ F
    M = pin.crba(model, data, q)
    qdd, lam = _solve_kkt(M, kin.J, rhs, kin.gamma, q)
    return _result(robot, phase, idx, q, qdd, lam)


def contact_force_map(robot: RigidBodyModel, phase: Phase, q, v, F_hm=None) -> tuple[np.ndarray, np.ndarray]:
    """The ground wrenches as an affine function of the actuator torques at a state.

    From the KKT system of :func:`forward_dynamics`,
    ``lambda = (J M^-1 J^T)^-1 (-gamma - J M^-1 (B_a tau + J_hm^T F_hm - C q' - G))``, so at a
    given (q, v, F_hm) ``lambda(tau) = lambda_0 + Lambda tau`` exactly. Torque allocation uses it
    to keep the contacts feasible (:class:`exo_pin.control.allocation.ContactAwareAllocator`).

    Args:
        robot, phase: the model and the phase (its locked rows).
        q: configuration, shape (nq,). v: velocity, shape (nv,).
        F_hm: interaction wrenches (as in :func:`forward_dynamics`), or None.
    Returns:
        ``(lambda_0, Lambda)``: lambda_0 [N, N m] shape (m,) (the wrenches at tau = 0) and
        Lambda shape (m, nu), rows in the order of :attr:`ForwardDynamics.contact_forces`.
        Leaves ``robot.data`` at q (frame placements updated).
    """
    model, data = robot.model, robot.data
    q = _validate.vector("q", q, model.nq)
    v = _validate.vector("v", v, model.nv)
    idx = _index(robot, phase)
    nu = robot.B_a.shape[1]
    if idx.m == 0:
        return np.zeros(0), np.zeros((0, nu))
    F = _stack_interaction(robot, idx, F_hm)
    kin = _kinematics(robot, idx, q, v, with_jdot=False)
    rhs = -pin.nonLinearEffects(model, data, q, v)
    if F is not None:
        rhs += _interaction_jacobian(robot, idx).T @ F
    M = pin.crba(model, data, q)
    # The KKT solve of forward_dynamics with one column for tau = 0 and one per actuator
    # (whose columns carry no drift): lambda(tau) = lambda_0 + Lambda tau.
    gamma = np.zeros((idx.m, 1 + nu))
    gamma[:, 0] = kin.gamma
    _, lam = _solve_kkt(M, kin.J, np.column_stack((rhs, robot.B_a)), gamma, q)
    return lam[:, 0], lam[:, 1:]


def _solve_kkt(M, J, rhs, gamma, q):
    """Solve [M -J^T; J 0][qdd; lam] = [rhs; -gamma] by the range-space method (rhs (nv,)
    with gamma (m,), or several right-hand sides as columns: rhs (nv, k), gamma (m, k))."""
    m = J.shape[0]
    try:
        L = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        raise SingularConstraintError(
            f"mass matrix not positive definite at q={np.round(q, 6).tolist()}", q
        ) from None
    if m == 0:
        return _cho_solve(L, rhs), np.zeros(0)
    Minv_JT = _cho_solve(L, J.T)
    Minv_rhs = _cho_solve(L, rhs)
    A = J @ Minv_JT  # Delassus matrix J M^-1 J^T
    try:
        lam = np.linalg.solve(A, -gamma - J @ Minv_rhs)
    except np.linalg.LinAlgError:
        raise SingularConstraintError(
            f"constraint Jacobian rank deficient at q={np.round(q, 6).tolist()}", q
        ) from None
    qdd = Minv_rhs + Minv_JT @ lam
    return qdd, lam


def _cho_solve(L, b):
    import scipy.linalg

    return scipy.linalg.cho_solve((L, True), b, check_finite=False)


def _result(robot, phase, idx, q, qdd, lam) -> ForwardDynamics:
    by_contact = {c.frame: lam[sl] for c, sl in zip(phase.contacts, idx.slices, strict=True)}
    F_L = F_R = None
    if robot.sole_frames:
        feet = {}
        for foot, sole in robot.sole_frames.items():
            total = np.zeros(3)
            for c, rows in zip(phase.contacts, idx.row_index, strict=True):
                if c.foot != foot:
                    continue
                wrench = np.zeros(3)  # planar [Fx, Fy, Tz] at the contact frame
                for r, value in zip(rows, by_contact[c.frame], strict=True):
                    wrench[{0: 0, 1: 1, 5: 2}[int(r)]] = value
                if c.frame != sole:
                    # shift to the sole: Tz += (p - s) x F
                    p = robot.data.oMf[robot.frame_id(c.frame)].translation
                    s = robot.data.oMf[robot.frame_id(sole)].translation
                    wrench[2] += (p[0] - s[0]) * wrench[1] - (p[1] - s[1]) * wrench[0]
                total += wrench
            feet[foot] = total
        F_L, F_R = feet.get("left"), feet.get("right")
    return ForwardDynamics(qdd, lam, by_contact, F_L, F_R)


class _FastPlan(NamedTuple):
    """What the plant's compiled fast path needs of a phase (exo_pin.sim.Plant, exo_pin._kernels.plant).

    Attributes:
        idx: the phase's :class:`_PhaseIndex`.
        c0, c1: frame ids of the (at most two) contacts, -1 when absent.
        crow: (m,) locked spatial row (0..5) of each constraint row; cidx: (m,) its contact (0, 1).
        feet: per contact on a foot with a sole: (foot, first row, rows end, planar slots of
            its rows, (contact frame id, sole frame id) when the wrench is shifted to the sole, else None).
    """

    idx: _PhaseIndex
    c0: int
    c1: int
    crow: np.ndarray
    cidx: np.ndarray
    feet: tuple


def _fast_plan(robot: RigidBodyModel, phase: Phase) -> _FastPlan | None:
    """The phase's :class:`_FastPlan` (cached on the robot), or None for more than two contacts."""
    key = ("fast_plan", id(phase))
    hit = robot._cache.get(key)
    if hit is not None and hit[0] is phase:
        return hit[1]
    idx = _index(robot, phase)
    plan = None
    if len(idx.contact_ids) <= 2:
        ids = (*idx.contact_ids, -1, -1)
        crow = np.array([r for rows in idx.row_index for r in rows], dtype=np.int64)
        cidx = np.array([k for k, rows in enumerate(idx.row_index) for _ in rows], dtype=np.int64)
        feet = []
        for c, sl, rows in zip(phase.contacts, idx.slices, idx.row_index, strict=True):
            sole = robot.sole_frames.get(c.foot)
            if sole is None:
                continue
            slots = tuple({0: 0, 1: 1, 5: 2}[int(r)] for r in rows)
            shift = None if c.frame == sole else (robot.frame_id(c.frame), robot.frame_id(sole))
            feet.append((c.foot, sl.start, sl.stop, slots, shift))
        plan = _FastPlan(idx, ids[0], ids[1], crow, cidx, tuple(feet))
    robot._cache[key] = (phase, plan)
    return plan


def _fast_result(robot: RigidBodyModel, phase: Phase, plan: _FastPlan, qdd, lam) -> ForwardDynamics:
    """:func:`_result` from a :class:`_FastPlan` (the same sums in the same order, on floats);
    placements from ``robot.data.oMi`` (kinematics done at the state of qdd)."""
    by_contact = {c.frame: lam[sl] for c, sl in zip(phase.contacts, plan.idx.slices, strict=True)}
    if not robot.sole_frames:
        return ForwardDynamics(qdd, lam, by_contact, None, None)
    values = lam.tolist()
    feet = {foot: [0.0, 0.0, 0.0] for foot in robot.sole_frames}
    for foot, start, _, slots, shift in plan.feet:
        w = [0.0, 0.0, 0.0]  # planar [Fx, Fy, Tz] at the contact frame
        for k, slot in enumerate(slots):
            w[slot] = values[start + k]
        if shift is not None:  # shift to the sole: Tz += (p - s) x F
            p = pin.updateFramePlacement(robot.model, robot.data, shift[0]).translation
            s = pin.updateFramePlacement(robot.model, robot.data, shift[1]).translation
            w[2] += float((p[0] - s[0]) * w[1] - (p[1] - s[1]) * w[0])
        total = feet[foot]
        total[0] += w[0]
        total[1] += w[1]
        total[2] += w[2]
    left, right = feet.get("left"), feet.get("right")
    return ForwardDynamics(
        qdd,
        lam,
        by_contact,
        None if left is None else np.array(left),
        None if right is None else np.array(right),
    )


# ----------------------------------------------------------------------------- reduced model
class ReducedModel(NamedTuple):
    """Reduced dynamics of a phase: ``M q''_ind + C q'_ind + G = B tau + J_hm^T F_hm``.

    With ``S[ind] = I``, ``S[dep] = -J_dep^-1 J_ind`` (so ``q' = S q'_ind``) and
    ``S'[ind] = 0``, ``S'[dep] = -J_dep^-1 J_c' S``:
    ``M = S^T M S``, ``C = S^T (M S' + C S)``, ``G = S^T G``, ``B = S^T B_a``, ``J_hm = J_hm S``.

    Attributes:
        M: reduced inertia, shape (k, k), symmetric positive definite (Property 1).
        C: reduced Coriolis matrix, shape (k, k); ``M' - 2C`` is skew (Property 2).
        G: reduced gravity [N m], shape (k,).
        B: reduced actuation ``S^T B_a``, shape (k, nu).
        J_hm: interaction Jacobian ``J_hm S`` of back, l_cuff, r_cuff rows, shape (9, k)
            (empty (0, k) for robots without interaction frames).
        S: velocity map, shape (nv, k). Sdot: its time derivative, shape (nv, k).
        independent: indices of the independent coordinates, shape (k,).
        dependent: indices of the dependent coordinates, shape (nv - k,).
        controlled_rows: rows of ``J_hm`` the phase regulates, shape (k,) for the exoskeleton.
    """

    M: np.ndarray
    C: np.ndarray
    G: np.ndarray
    B: np.ndarray
    J_hm: np.ndarray
    S: np.ndarray
    Sdot: np.ndarray
    independent: np.ndarray
    dependent: np.ndarray
    controlled_rows: np.ndarray


def _velocity_map(idx: _PhaseIndex, kin: ConstraintKinematics, q, with_sdot: bool):
    """S (nv, k) and S' (nv, k) of DESIGN.md section 4 from J_c (and J_c').

    One LU solve with stacked right-hand sides: X = J_dep^-1 [J_ind, J'_ind, J'_dep, I], then
    S_dep = -X_1 and S'_dep = -J_dep^-1 J' S = -(X_2 + X_3 S_dep); X_4 = J_dep^-1 gives the
    condition number for the singularity check.
    """
    J, m = kin.J, idx.m
    nv = J.shape[1]
    k = idx.ind.size
    S = np.zeros((nv, k))
    S[idx.ind, np.arange(k)] = 1.0
    Sdot = np.zeros((nv, k)) if with_sdot else None
    if m == 0:
        return S, Sdot
    J_dep = J.take(idx.dep, axis=1)
    if with_sdot:
        Jd = kin.Jdot
        rhs = np.concatenate(
            (J.take(idx.ind, axis=1), Jd.take(idx.ind, axis=1), Jd.take(idx.dep, axis=1), _eye(m)), axis=1
        )
    else:
        rhs = np.concatenate((J.take(idx.ind, axis=1), _eye(m)), axis=1)
    _, _, X, info = _dgesv(J_dep, rhs)
    J_inv = X[:, -m:]
    if info != 0 or float(np.abs(J_dep).max()) * float(np.abs(J_inv).max()) * m > 1.0 / SINGULAR_TOLERANCE**2:
        _raise_singular(J_dep, q)
    S_dep = -X[:, :k]
    S[idx.dep] = S_dep
    if with_sdot:
        Sdot[idx.dep] = -(X[:, k : 2 * k] + X[:, 2 * k : 2 * k + m] @ S_dep)
    return S, Sdot


def _eye(m: int) -> np.ndarray:
    return _EYES[m]


_EYES = [np.eye(m) for m in range(13)]


def _dependent_inverse(J_dep, q):
    """J_dep^-1, or SingularConstraintError when J_dep is (numerically) singular."""
    m = J_dep.shape[0]
    _, _, J_inv, info = _dgesv(J_dep, np.eye(m))
    if info != 0 or float(np.abs(J_dep).max()) * float(np.abs(J_inv).max()) * m > 1.0 / SINGULAR_TOLERANCE**2:
        _raise_singular(J_dep, q)
    return J_inv


def _raise_singular(J_dep, q):
    sv = np.linalg.svd(J_dep, compute_uv=False)
    raise SingularConstraintError(
        f"constraint Jacobian of the dependent coordinates is singular (singular values "
        f"{sv[0]:.2e} .. {sv[-1]:.2e}) at q={np.round(q, 6).tolist()}; e.g. a straight knee in double support",
        q,
    )


def reduced_model(robot: RigidBodyModel, phase: Phase, q, v) -> ReducedModel:
    """The phase's reduced model at a constraint-consistent state (q [nq], v [nv]).

    ``v`` should satisfy ``J_c v = 0`` (see :func:`project_velocity`); C uses it as given.
    Raises SingularConstraintError when J_dep is singular (the configuration is in the message).

    This is the fast path (a compiled kernel, exo_pin._kernels.reduction; for a planar robot M, C,
    G and the Jacobians come from the planar rigid-body kernel exo_pin._kernels.planar in the same
    call); :func:`reduced_model_reference` is the plain transcription of the formulas with
    Pinocchio's terms, and a test holds the two together.
    """
    model, data = robot.model, robot.data
    q = _validate.vector("q", q, model.nq)
    v = _validate.vector("v", v, model.nv)
    idx = _index(robot, phase)
    w = idx.work
    if not w:
        _init_work(robot, idx)
    tree = robot.planar_tree
    if tree is not None:  # the compiled planar kernel: one call (exo_pin._kernels.planar)
        if not (q.flags.writeable and v.flags.writeable):  # one numba type: compile once
            q, v = q.copy(), v.copy()
        M_r, C_r, G_r, B_r, J_hm, S, Sdot, ok = reduce_phase_planar(
            tree.JT, tree.JI, tree.FT, tree.FP, tree.KS, q, v, w["cids"], w["hids"], robot.B_a,
            idx.flat_rows, idx.dep, idx.ind, _PLANAR, 1.0 / SINGULAR_TOLERANCE**2, w["J6"], w["Jd6"], w["H6"],
        )  # fmt: skip
        if not ok:
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            _raise_singular(_stack_jacobian(robot, idx)[:, idx.dep], q)
        return ReducedModel(M_r, C_r, G_r, B_r, J_hm, S, Sdot, idx.ind, idx.dep, idx.controlled_rows)
    pin.computeJointJacobiansTimeVariation(model, data, q, v)
    pin.updateFramePlacements(model, data)
    J6, Jd6, H6 = w["J6"], w["Jd6"], w["H6"]
    for c, fid in enumerate(idx.contact_ids):
        J6[c] = pin.getFrameJacobian(model, data, fid, _LWA)
        Jd6[c] = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)
    for c, fid in enumerate(idx.hm_ids):
        H6[c] = pin.getFrameJacobian(model, data, fid, _LWA)
    M = pin.crba(model, data, q)
    C = pin.computeCoriolisMatrix(model, data, q, v)
    G = pin.computeGeneralizedGravity(model, data, q)
    M_r, C_r, G_r, B_r, J_hm, S, Sdot, ok = reduce_phase(
        M, C, G, robot.B_a, J6, Jd6, H6, idx.flat_rows, idx.dep, idx.ind, _PLANAR, 1.0 / SINGULAR_TOLERANCE**2
    )
    if not ok:
        _raise_singular(_stack_jacobian(robot, idx)[:, idx.dep], q)
    return ReducedModel(M_r, C_r, G_r, B_r, J_hm, S, Sdot, idx.ind, idx.dep, idx.controlled_rows)


def _init_work(robot: RigidBodyModel, idx: _PhaseIndex) -> None:
    nv = robot.model.nv
    w = idx.work
    w["J6"] = np.zeros((len(idx.contact_ids), 6, nv))
    w["Jd6"] = np.zeros((len(idx.contact_ids), 6, nv))
    w["H6"] = np.zeros((len(idx.hm_ids), 6, nv))
    w["cids"] = np.array(idx.contact_ids, dtype=np.int64)
    w["hids"] = np.array(idx.hm_ids, dtype=np.int64)


def reduced_model_reference(robot: RigidBodyModel, phase: Phase, q, v) -> ReducedModel:
    """Plain transcription of the reduced-model formulas (DESIGN.md section 4), for checking
    :func:`reduced_model`: M_r = S^T M S, C_r = S^T (M S' + C S), G_r = S^T G, B_r = S^T B_a."""
    model, data = robot.model, robot.data
    q = _validate.vector("q", q, model.nq)
    v = _validate.vector("v", v, model.nv)
    idx = _index(robot, phase)
    kin = _kinematics(robot, idx, q, v, with_jdot=True)
    J_hm = _interaction_jacobian(robot, idx)
    S, Sdot = _velocity_map(idx, kin, q, with_sdot=True)
    M = pin.crba(model, data, q)
    C = pin.computeCoriolisMatrix(model, data, q, v)
    G = pin.computeGeneralizedGravity(model, data, q)
    return ReducedModel(
        S.T @ M @ S,
        S.T @ (M @ Sdot + C @ S),
        S.T @ G,
        S.T @ robot.B_a,
        J_hm @ S,
        S,
        Sdot,
        idx.ind,
        idx.dep,
        idx.controlled_rows,
    )


def reduced_forward_dynamics(reduced: ReducedModel, v, tau, F_hm=None) -> np.ndarray:
    """Full q'' [nv] from the reduced model: ``q''_ind = M^-1 (B tau + J_hm^T F - C q'_ind - G)``,
    then ``q'' = S q''_ind + S' q'_ind``. ``F_hm`` is the stacked (9,) interaction wrench."""
    v_ind = np.asarray(v, dtype=float)[reduced.independent]
    rhs = reduced.B @ np.asarray(tau, dtype=float) - reduced.C @ v_ind - reduced.G
    if F_hm is not None:
        rhs += reduced.J_hm.T @ np.asarray(F_hm, dtype=float)
    qdd_ind = np.linalg.solve(reduced.M, rhs)
    return reduced.S @ qdd_ind + reduced.Sdot @ v_ind


def reduced_regressor(robot: RigidBodyModel, phase: Phase, q, v, qdd_ind) -> tuple[np.ndarray, np.ndarray]:
    """Property 3: ``M_r q''_ind + C_r q'_ind + G_r = Y_r pi``.

    ``Y_r = S^T Y(q, S q'_ind, S q''_ind + S' q'_ind)`` with Y Pinocchio's joint-torque
    regressor and ``pi`` the stacked dynamic parameters (10 per body). Returns (Y_r, pi),
    shapes (k, 10 n_bodies) and (10 n_bodies,).
    """
    red = reduced_model(robot, phase, q, v)
    v_ind = np.asarray(v, dtype=float)[red.independent]
    a = red.S @ np.asarray(qdd_ind, dtype=float) + red.Sdot @ v_ind
    Y = pin.computeJointTorqueRegressor(robot.model, robot.data, q, red.S @ v_ind, a)
    pi = np.concatenate(
        [robot.model.inertias[i].toDynamicParameters() for i in range(1, robot.model.njoints)]
    )
    return red.S.T @ Y, pi


# ----------------------------------------------------------------------------- closure
def planar_target(x: float, y: float, theta: float) -> pin.SE3:
    """SE3 target for a planar contact pose (x [m], y [m], theta [rad]); z is not constrained."""
    return pin.SE3(pin.utils.rotate("z", float(theta)), np.array([float(x), float(y), 0.0]))


def contact_targets(robot: RigidBodyModel, phase: Phase, q) -> dict[str, pin.SE3]:
    """The current pose of each of the phase's contact frames (to hold them fixed)."""
    q = _validate.vector("q", q, robot.model.nq)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    return {c.frame: pin.SE3(robot.data.oMf[robot.frame_id(c.frame)]) for c in phase.contacts}


def _residual(robot, idx, phase, targets, out):
    """Locked-row residual of the contact poses (positions and world-frame orientation error)."""
    data = robot.data
    for c, fid, rows, sl in zip(phase.contacts, idx.contact_ids, idx.row_index, idx.slices, strict=True):
        T = targets[c.frame]
        oMf = data.oMf[fid]
        e = np.concatenate([oMf.translation - T.translation, pin.log3(oMf.rotation @ T.rotation.T)])
        out[sl] = e.take(rows)
    return out


class ClosureResult(NamedTuple):
    """Result of :func:`solve_closure`: the closed configuration q (nq,), Newton iterations, residual norm."""

    q: np.ndarray
    iterations: int
    residual: float


def solve_closure(
    robot: RigidBodyModel,
    phase: Phase,
    q,
    targets: Mapping[str, pin.SE3] | None = None,
    *,
    tol: float = 1e-12,
    max_iterations: int = 50,
) -> ClosureResult:
    """Solve the dependent coordinates so the phase's contacts sit at ``targets`` (the paper's invkine).

    The independent coordinates of ``q`` are kept; the dependent ones start from ``q``
    (warm start) and follow damped Newton steps on the locked-row residual.

    Args:
        q: initial configuration, shape (nq,). targets: contact frame -> SE3 pose; default
            the current poses of the contacts (useful to re-project after drift).
        tol: residual norm [m, rad] at which to stop.
    Raises:
        SingularConstraintError: J_dep singular at the solution (e.g. a straight knee in DSP).
        UnreachableStanceError: the contacts cannot be reached (feet too far apart).
        ClosureError: no convergence in ``max_iterations``.
    """
    model, data = robot.model, robot.data
    q = _validate.vector("q", q, model.nq).copy()
    idx = _index(robot, phase)
    if targets is None:
        targets = contact_targets(robot, phase, q)
    missing = [c.frame for c in phase.contacts if c.frame not in targets]
    if missing:
        raise ParameterError(f"solve_closure: targets lack contact frames {missing}")
    r = np.empty(idx.m)
    dv = np.zeros(model.nv)
    damping = 1e-10
    norm = math.inf
    for it in range(max_iterations + 1):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        _residual(robot, idx, phase, targets, r)
        norm = float(np.linalg.norm(r))
        if norm <= tol:
            J_dep = _stack_jacobian(robot, idx)[:, idx.dep]
            _dependent_inverse(J_dep, q)  # raises SingularConstraintError at a singular solution
            return ClosureResult(q, it, norm)
        if it == max_iterations:
            break
        J_dep = _stack_jacobian(robot, idx)[:, idx.dep]
        # Levenberg-Marquardt step, robust near singular configurations.
        H = J_dep.T @ J_dep
        g = J_dep.T @ r
        step = -np.linalg.solve(H + damping * np.eye(idx.m), g)
        q_new, norm_new = _try_step(robot, idx, phase, targets, q, dv, step, r)
        if norm_new < norm:
            q = q_new
            damping = max(damping / 10.0, 1e-12)
            continue
        damping *= 100.0
        if damping > 1e6:
            # No step reduces ||r||: a stationary point of the residual with r != 0.
            raise UnreachableStanceError(
                f"phase {phase.name}: contact poses cannot be reached (closest residual "
                f"{norm:.3e} m/rad at q={np.round(q, 6).tolist()}); feet too far apart?"
            )
    # Out of iterations: if the residual is (nearly) orthogonal to what J_dep can move, the
    # iterate sits at the stretched limit of the legs: unreachable, not merely slow.
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    _residual(robot, idx, phase, targets, r)
    J_dep = _stack_jacobian(robot, idx)[:, idx.dep]
    alignment = np.linalg.norm(J_dep.T @ r) / (np.linalg.norm(J_dep, 2) * max(np.linalg.norm(r), 1e-300))
    if norm > 1e-6 and alignment < 1e-3:
        raise UnreachableStanceError(
            f"phase {phase.name}: contact poses cannot be reached (closest residual "
            f"{norm:.3e} m/rad at q={np.round(q, 6).tolist()}); feet too far apart?"
        )
    raise ClosureError(
        f"phase {phase.name}: closure did not converge (residual {norm:.3e} > {tol:.1e} after "
        f"{max_iterations} iterations) at q={np.round(q, 6).tolist()}",
        q,
        norm,
    )


def _try_step(robot, idx, phase, targets, q, dv, step, r):
    dv[:] = 0.0
    dv[idx.dep] = step
    q_new = pin.integrate(robot.model, q, dv)
    pin.framesForwardKinematics(robot.model, robot.data, q_new)
    r_new = np.empty_like(r)
    _residual(robot, idx, phase, targets, r_new)
    return q_new, float(np.linalg.norm(r_new))


def _stack_jacobian(robot, idx) -> np.ndarray:
    J = np.empty((idx.m, robot.model.nv))
    for fid, rows, sl in zip(idx.contact_ids, idx.row_index, idx.slices, strict=True):
        J[sl] = pin.getFrameJacobian(robot.model, robot.data, fid, _LWA).take(rows, axis=0)
    return J


def project_state(
    robot: RigidBodyModel, phase: Phase, q, v, targets: Mapping[str, pin.SE3], *, tol: float = 1e-12
) -> tuple[np.ndarray, np.ndarray]:
    """Project a drifted state back onto the constraints: closure for q (independent
    coordinates kept), then the kinetic-energy-metric projection of v (as the impact map),
    which changes v least in the M metric and never adds energy. Returns (q, v)."""
    q = solve_closure(robot, phase, q, targets, tol=tol).q
    return q, impact_map(robot, phase, q, v).v_plus


def project_velocity(robot: RigidBodyModel, phase: Phase, q, v) -> np.ndarray:
    """Constraint-consistent velocity (nv,): keep ``v[ind]``, set ``v[dep] = -J_dep^-1 J_ind v[ind]``."""
    q = _validate.vector("q", q, robot.model.nq)
    v = _validate.vector("v", v, robot.model.nv)
    idx = _index(robot, phase)
    kin = _kinematics(robot, idx, q, v, with_jdot=False)
    S, _ = _velocity_map(idx, kin, q, with_sdot=False)
    return S @ v[idx.ind]


# ----------------------------------------------------------------------------- impacts
class ImpactResult(NamedTuple):
    """Plastic impact when a phase's contacts lock.

    Attributes:
        v_plus: post-impact velocity, shape (nv,), with ``J_c v_plus = 0``.
        impulse: contact impulse rows [N s, N m s], shape (m,).
        kinetic_energy_before / kinetic_energy_after: [J]; after <= before.
    """

    v_plus: np.ndarray
    impulse: np.ndarray
    kinetic_energy_before: float
    kinetic_energy_after: float


def impact_map(robot: RigidBodyModel, phase: Phase, q, v_minus) -> ImpactResult:
    """``v+ = (I - M^-1 J_c^T (J_c M^-1 J_c^T)^-1 J_c) v-`` for the rows locked in ``phase``."""
    model, data = robot.model, robot.data
    q = _validate.vector("q", q, model.nq)
    v = _validate.vector("v_minus", v_minus, model.nv)
    idx = _index(robot, phase)
    kin = _kinematics(robot, idx, q, v, with_jdot=False)
    M = pin.crba(model, data, q)
    L = np.linalg.cholesky(M)
    Minv_JT = _cho_solve(L, kin.J.T)
    A = kin.J @ Minv_JT
    impulse = np.linalg.solve(A, -kin.J @ v)
    v_plus = v + Minv_JT @ impulse
    return ImpactResult(v_plus, impulse, 0.5 * float(v @ M @ v), 0.5 * float(v_plus @ M @ v_plus))


# ----------------------------------------------------------------------------- feasibility
@dataclass(frozen=True)
class ContactFeasibility:
    """One foot's contact check (forces in the sole frame).

    Attributes:
        foot: "left" or "right". frame: the contact frame.
        normal_force: [N] (>= 0 means the ground pushes). tangential_force: [N].
        friction_ratio: |Ft| / Fn (inf when Fn <= 0). cop: centre of pressure along the
            sole from the sole origin [m] (None for a point contact). cop_range: (heel, toe) [m].
        ok_normal, ok_friction, ok_cop: each condition.
    """

    foot: str
    frame: str
    normal_force: float
    tangential_force: float
    friction_ratio: float
    cop: float | None
    cop_range: tuple[float, float] | None
    ok_normal: bool
    ok_friction: bool
    ok_cop: bool

    @property
    def ok(self) -> bool:
        return self.ok_normal and self.ok_friction and self.ok_cop


@dataclass(frozen=True)
class FeasibilityReport:
    """Contact feasibility of a phase's ground wrenches: normal >= 0, |Ft| <= mu Fn, CoP in the foot."""

    contacts: tuple[ContactFeasibility, ...]
    mu: float
    violations: tuple[str, ...] = field(default=())

    @property
    def feasible(self) -> bool:
        return not self.violations

    @property
    def min_normal_force(self) -> float:
        return min((c.normal_force for c in self.contacts), default=math.inf)


def contact_feasibility(
    robot: RigidBodyModel, phase: Phase, q, dynamics: ForwardDynamics, *, mu: float = 0.8
) -> FeasibilityReport:
    """Check a planar robot's ground wrenches (from :func:`forward_dynamics`) for feasibility.

    Args:
        q: the configuration the wrenches belong to, shape (nq,).
        dynamics: the forward-dynamics result at q.
        mu: Coulomb friction coefficient [-].
    """
    if not robot.planar:
        raise ParameterError("contact_feasibility: needs a planar robot (ExoModel)")
    mu = _validate.positive("mu", mu)
    q = _validate.vector("q", q, robot.model.nq)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    reports, violations = [], []
    for c in phase.contacts:
        lam = dynamics.by_contact[c.frame]
        oMf = robot.data.oMf[robot.frame_id(c.frame)]
        R = oMf.rotation
        theta = math.atan2(R[1, 0], R[0, 0])
        cth, sth = math.cos(theta), math.sin(theta)
        Fx, Fy = float(lam[0]), float(lam[1])
        Ft = cth * Fx + sth * Fy  # along the sole
        Fn = -sth * Fx + cth * Fy  # normal to the sole
        ratio = abs(Ft) / Fn if Fn > 0 else math.inf
        cop = cop_range = None
        ok_cop = True
        if 5 in c.rows:  # flat foot: the moment locates the centre of pressure
            Tz = float(lam[list(c.rows).index(5)])
            heel, toe = _foot_extent(robot, c.foot, c.frame)
            cop_range = (heel, toe)
            cop = Tz / Fn if Fn > 0 else math.nan
            ok_cop = Fn > 0 and heel <= cop <= toe
        rep = ContactFeasibility(
            c.foot, c.frame, Fn, Ft, ratio, cop, cop_range, Fn >= 0.0, ratio <= mu, ok_cop
        )
        reports.append(rep)
        if not rep.ok_normal:
            violations.append(f"{c.frame}: normal force {Fn:.1f} N < 0")
        if rep.ok_normal and not rep.ok_friction:
            violations.append(f"{c.frame}: friction ratio {ratio:.2f} > mu {mu}")
        if rep.ok_normal and not rep.ok_cop:
            violations.append(f"{c.frame}: centre of pressure {cop:.3f} m outside {cop_range}")
    return FeasibilityReport(tuple(reports), mu, tuple(violations))


def _foot_extent(robot: RigidBodyModel, foot: str, sole: str) -> tuple[float, float]:
    """Heel and toe positions along the sole's x axis [m], from the model's frames."""
    key = ("foot_extent", sole)
    if key not in robot._cache:
        prefix = sole.split("_")[0]
        frames = robot.model.frames
        s = frames[robot.frame_id(sole)]
        out = []
        for point in (f"{prefix}_heel", f"{prefix}_toe"):
            p = frames[robot.frame_id(point)]
            if p.parentJoint != s.parentJoint:
                raise ParameterError(f"{point} and {sole} must be on the same link")
            out.append(float((s.placement.inverse() * p.placement).translation[0]))
        robot._cache[key] = (min(out), max(out))
    return robot._cache[key]
