"""The plant's stage on Pinocchio's arrays: the fast path of :class:`exo_pin.plant.Plant` for a
robot the planar kernel does not cover (:func:`exo_pin.model.planar_tree` is None).

Pinocchio computes M, nle, the Jacobians and the frames' placements; :func:`plant_stage` does
the rest of one RK4 stage in one compiled call, with the same parts as the planar path
(:mod:`exo_pin._kernels.plant`: the cylinders, the interface force, the KKT solve). Also the
interface wrench (:func:`interface_wrench`, Plant.interaction) and the constraint residual
(:func:`constraint_residual`) from Pinocchio's arrays. The references are the plant's
reference path (``Plant(backend="reference")``); tests/test_fast_paths.py holds them together.
"""

from __future__ import annotations

import math

import numpy as np

from .interface import interface_kinematics, spring_wrench
from .jit import entry
from .linalg import OK, kkt_solve, nan_max, row_dot
from .plant import (
    I_DAMPED,
    I_HUMAN,
    I_M,
    I_ROWS,
    I_VALVE,
    NON_FINITE,
    actuated_force,
    actuation,
    cavitation_update,
    interface_force,
    nan_sum,
    output_views,
    packed_views,
    rk4_update,
)


# ----------------------------------------------------------------------------- interface
@entry(refcounts=True)
def interface_wrench(Hb, Hl, Hr, Jw, v, h_pose, h_vel, W, si, out):
    """The interface wrench at the current kinematics (Plant.interaction).

    Hb, Hl, Hr: placements (4 x 4) of back, l_cuff, r_cuff; Jw: Pinocchio's ``data.J``;
    v (nv,); W, si: the packed work arrays (:func:`~exo_pin._kernels.plant.pack`).
    Writes ``out`` (27,): F_hm (9), x_e (9), x_e' (9).
    """
    nv = v.shape[0]
    m = si[I_M]
    support = si[I_ROWS + 2 * m : I_ROWS + 2 * m + 3 * nv].reshape((3, nv))
    Jh = np.empty((3, 3, nv))
    interface_kinematics(Hb, Hl, Hr, Jw, support, v, Jh, out[9:18], out[18:27])
    gains = packed_views(W, nv)[2]
    spring_wrench(h_pose, h_vel, out[9:18], out[18:27], gains, si[I_DAMPED] != 0, out[0:9])


# ----------------------------------------------------------------------------- one stage
@entry(refcounts=True)
def plant_stage(
    xs, u, M, nle, Jc0, Jc1, ac0, ac1, Jw, Hb, Hl, Hr, h_pose, h_vel, W, si, K, row, stage, x0, dt, xs_out
):
    """The plant's state derivative at xs (DESIGN.md section 8) into ``K[row]``, and the next
    RK4 stage state into ``xs_out``.

    Args:
        xs: state [q (9), v (9), P1 (6), P2 (6), (x_v (6), x_v' (6)), (void1 (6), void2 (6))]. u: valve command (6,).
        M, nle: Pinocchio's mass matrix and nonlinear effects at xs.
        Jc0, Jc1: 6 x nv LWA Jacobians of the (up to two) contact frames; ac0, ac1 their
            classical accelerations (6,) at zero q'' (stand-ins when absent).
        Jw: Pinocchio's joint Jacobians ``data.J`` (6, nv, world frame).
        Hb, Hl, Hr: placements (4 x 4) of back, l_cuff, r_cuff; h_pose, h_vel (9,): the
            human's poses and velocities (stand-ins without a human).
        W, si: the packed constants and output slots (:func:`~exo_pin._kernels.plant.pack`);
            the outputs tau, F_hm, x_e and lambda land in W's aux part.
        K (rows, n): K[row] receives the derivative. stage, x0, dt, xs_out: see
            :func:`~exo_pin._kernels.plant.rk4_update` (stage < 0: no update).
    Returns:
        OK, or NON_FINITE (q, v, tau, the human's state or F_hm not finite), NOT_PD,
        SINGULAR: the caller redoes the evaluation on the reference path, which raises the
        matching error.
    """
    nv = M.shape[0]
    hp, B, gains, aux = packed_views(W, nv)
    valve_dynamics = si[I_VALVE] != 0
    m = si[I_M]
    crow = si[I_ROWS : I_ROWS + m]
    cidx = si[I_ROWS + m : I_ROWS + 2 * m]
    dx = K[row]
    v = xs[nv : 2 * nv]
    tau, F, ep, lam = output_views(aux, m)
    finite = nan_sum(xs, 2 * nv)
    finite += actuation(hp, xs, u, nv, valve_dynamics, tau, dx, si)
    # generalized force B tau - nle (+ J_hm^T F_hm)
    rhs = np.empty(nv)
    actuated_force(B, tau, nle, rhs)
    if si[I_HUMAN] != 0:
        support = si[I_ROWS + 2 * m : I_ROWS + 2 * m + 3 * nv].reshape((3, nv))
        ev = np.empty(9)
        Jh = np.empty((3, 3, nv))
        interface_kinematics(Hb, Hl, Hr, Jw, support, v, Jh, ep, ev)
        finite += interface_force(h_pose, h_vel, ep, ev, Jh, gains, si, F, rhs)
    else:
        F[:] = 0.0
    if finite != 0.0:  # NaN: something above was not finite
        return NON_FINITE
    Jc = np.empty((m, nv))
    gamma = np.empty(m)
    for r in range(m):
        cr = crow[r]
        if cidx[r] == 0:
            for i in range(nv):
                Jc[r, i] = Jc0[cr, i]
            gamma[r] = ac0[cr]
        else:
            for i in range(nv):
                Jc[r, i] = Jc1[cr, i]
            gamma[r] = ac1[cr]
    status = kkt_solve(M, rhs, Jc, gamma, dx[nv : 2 * nv], lam)
    if status != OK:
        return status
    for i in range(nv):
        dx[i] = v[i]
    rk4_update(x0, K, stage, dt, xs_out)
    if stage == 3:  # the step's result: the chambers made consistent (cavitation)
        cavitation_update(hp, xs_out, nv, si)
    return OK


# ----------------------------------------------------------------------------- constraint residual
@entry(refcounts=True)
def constraint_residual(H0, H1, T0, T1, J0, J1, v, si, out):
    """Position and velocity residual of the locked rows (exo_pin.plant.Plant.reference_constraint_residual).

    H0, H1: placements (4 x 4) of the (up to two) contact frames; T0, T1: their targets;
    J0, J1: their 6 x nv LWA Jacobians; v (nv,); si: see :func:`~exo_pin._kernels.plant.pack` (crow, cidx).
    Rows 0..2 compare translations, rows 3..5 the rotation error ``log3(R R_T^T)``, here
    only for a rotation about z (a planar robot): ``(0, 0, atan2(E10, E00))``.
    Writes out = (max |r|, max |J_c v|). Returns False for a non-planar rotation error
    (the caller then takes the reference path, pinocchio.log3).
    """
    m = si[I_M]
    pos = 0.0
    vel = 0.0
    E = np.empty((3, 3))
    for r in range(m):
        row = si[I_ROWS + r]
        k = si[I_ROWS + m + r]
        H = H0 if k == 0 else H1
        T = T0 if k == 0 else T1
        J = J0 if k == 0 else J1
        if row < 3:
            e = H[row, 3] - T[row, 3]
        else:
            for i in range(3):
                for j in range(3):
                    acc = 0.0
                    for l in range(3):
                        acc += H[i, l] * T[j, l]
                    E[i, j] = acc
            if not (
                E[0, 2] == 0.0 and E[1, 2] == 0.0 and E[2, 0] == 0.0 and E[2, 1] == 0.0 and E[2, 2] == 1.0
            ):
                return False
            e = math.atan2(E[1, 0], E[0, 0]) if row == 5 else 0.0
        pos = nan_max(pos, abs(e))
        vel = nan_max(vel, abs(row_dot(J, row, v)))
    out[0] = pos
    out[1] = vel
    return True
