"""Kernel of FARC's per-sample update (:class:`exo_pin.control.intent.ForceIntentInference`).

One compiled call does what ``ForceIntentInference.desired`` does in numpy and Pinocchio on
the reference path (``backend="reference"``): the force integral, the projected adaptation of
Delta1n and x_m (Eq. 36) and the invkine Newton iterations (Eq. 37) on the planar kernel
(exo_pin._kernels.planar). The differentiator's step that follows is its own kernel
(:func:`exo_pin._kernels.filters.filter_step`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import planar as _kpl
from .jit import kernel
from .linalg import solve_in_place

OK, SINGULAR, NOT_SQUARE = 0, 1, 2

#: The largest Newton step of invkine [rad or m per iteration] taken as it is. A larger one (a
#: target near or beyond the edge of the legs' reach: a straight knee) is replaced by the damped
#: least-squares step with DAMPING^2 on the step's squared norm, and that by a step of at most
#: this size. At 10 kHz no joint of the walk or the Sets moves by this much between samples; a
#: phase switch's invkine jump can (up to 0.087 rad measured, at 1 m/s), and the damped steps
#: then take it in more iterations of the same sample, to the same q to about 1e-6 relative.
MAX_STEP = 0.05
#: The damping of that step [m or rad]: directions of the Jacobian with a singular value below it
#: move by at most (residual) / (2 DAMPING).
DAMPING = 0.01

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@kernel(refcounts=True)
def invkine(JT, JI, FT, FP, KS, q, x_m_c, rows, hm_ids, cfr, crow, ctg, max_iterations, tol):
    """FARC's invkine (Eq. 37): Newton on [locked contact rows; controlled components] =
    [held poses; x_m] in all nv coordinates, q (nv,) updated in place.

    rows (n,): controlled components into the stacked 9 (back, l_cuff, r_cuff x (x, y, theta));
    hm_ids (3,): their frames; cfr, crow (m,): each locked row's frame and spatial row (0, 1, 5);
    ctg (m, 2): its target: the coordinate for a translation row, (T00, T01) of the target
    rotation for the angle row (the residual is ``atan2`` of ``R R_T^T``, Pinocchio's log3 about z).
    Stops when max |r| <= tol, or one step after max |r| <= 1e-4 (quadratic convergence). A
    Newton step larger than MAX_STEP in any coordinate (a near-singular Jacobian: a leg nearly
    straight under a target beyond its reach), or none at all (an exactly singular one: a knee
    at straight), is replaced by :func:`damped_step`. Returns OK or NOT_SQUARE (the callers treat
    any other status as a failed invkine; SINGULAR stays a code of this module's status set).
    """
    nv = q.shape[0]
    m = cfr.shape[0]
    n = rows.shape[0]
    if m + n != nv:
        return NOT_SQUARE
    J = np.empty((nv, nv))
    r = np.empty(nv)
    dq = np.empty(nv)
    J0 = np.empty((nv, nv))  # J and r as built: the Newton solve overwrites them
    r0 = np.empty(nv)
    Jp = np.empty((3, nv))
    pose = np.empty(5)
    zero = np.zeros(nv)
    for _ in range(max_iterations):
        _kpl.forward(JT, JI, q, zero, KS)
        here = -1  # the frame whose pose and Jacobian are in pose, Jp (a frame's rows are adjacent)
        for k in range(m):
            f = cfr[k]
            row = crow[k]
            if f != here:
                _kpl.frame_pose(FT, FP, KS, f, pose)
                _kpl.frame_jacobian(JI, FT, FP, KS, f, Jp)
                here = f
            if row == 5:
                c = pose[3]
                s = pose[4]
                E00 = c * ctg[k, 0] - s * ctg[k, 1]
                E10 = s * ctg[k, 0] + c * ctg[k, 1]
                r[k] = math.atan2(E10, E00)
                pr = 2
            else:
                r[k] = pose[row] - ctg[k, 0]
                pr = row
            for i in range(nv):
                J[k, i] = Jp[pr, i]
        for k in range(n):
            comp = rows[k]
            f = hm_ids[comp // 3]
            pr = comp % 3
            if f != here:
                _kpl.frame_pose(FT, FP, KS, f, pose)
                _kpl.frame_jacobian(JI, FT, FP, KS, f, Jp)
                here = f
            if pr == 2:
                e = math.atan2(pose[4], pose[3]) - x_m_c[k]
                e = _PI - (_PI - e) % _TWO_PI  # wrap to (-pi, pi], as numpy.remainder
            else:
                e = pose[pr] - x_m_c[k]
            r[m + k] = e
            for i in range(nv):
                J[m + k, i] = Jp[pr, i]
        res = 0.0
        for i in range(nv):
            a = abs(r[i])
            if a > res or a != a:
                res = a
        if res <= tol:
            return OK
        for i in range(nv):
            r[i] = -r[i]
            r0[i] = r[i]
            for j in range(nv):
                J0[i, j] = J[i, j]
        solved = solve_in_place(J, r, dq)  # False: exactly singular (a leg at straight)
        largest = 0.0
        if solved:
            for i in range(nv):
                largest = max(largest, abs(dq[i]))
        if not solved or largest > MAX_STEP:  # one call site: damped_step is inlined once
            damped_step(J0, r0, dq, J, r)
        for i in range(nv):
            q[i] += dq[i]
        if res <= 1e-4:
            return OK
    return OK


@njit(cache=True, nogil=True, inline="always")
def damped_step(J, r, dq, A, b) -> None:
    """dq = (J^T J + DAMPING^2 I)^-1 J^T r (J (n, n), r (n,)), then scaled to at most MAX_STEP in
    every coordinate; A (n, n) and b (n,) are work arrays. J^T J + DAMPING^2 I is positive
    definite, so the solve cannot fail."""
    n = J.shape[0]
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += J[k, i] * r[k]
        b[i] = acc
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += J[k, i] * J[k, j]
            A[i, j] = acc
        A[i, i] += DAMPING * DAMPING
    solve_in_place(A, b, dq)
    largest = 0.0
    for i in range(n):
        largest = max(largest, abs(dq[i]))
    if largest > MAX_STEP:
        scale = MAX_STEP / largest
        for i in range(n):
            dq[i] *= scale


@kernel(refcounts=True)
def farc_intent(
    JT, JI, FT, FP, KS, F, rows, dt, x1, theta, gains, lower, upper, K1Kf, x_m, q_m,
    hm_ids, cfr, crow, ctg, q_meas, Kf, feedforward, xh_ref,
):  # fmt: skip
    """One FARC sample (Eqs. 36-37), all in place.

    F (9,): measured F_hm; x1 (9,) force integral; theta, gains, lower, upper (9,): the
    projected estimate of Delta1n; K1Kf (n,): K1 K_f of the controlled rows; x_m (9,);
    q_m (nv,): invkine's warm start, overwritten with the solution. With ``feedforward`` w != 0,
    x_m also gets ``w (x_h_hat - xh_ref)`` with the human's pose estimated from the measured
    configuration q_meas (nv,) and force, ``x_h_hat = x_e(q_meas) + K_f F`` (Kf (9,), the
    angles wrapped). Returns invkine's status.
    """
    n = rows.shape[0]
    for k in range(n):
        r = rows[k]
        x1[r] += dt * F[r]  # x1 = int F_hm dt
    # Delta1n' = Proj(Gamma1 K_f z1): the step is z1 on the controlled rows, 0 elsewhere
    for k in range(n):
        r = rows[k]
        theta[r] += (gains[r] * x1[r]) * dt
    for i in range(theta.shape[0]):
        if theta[i] < lower[i]:
            theta[i] = lower[i]
        if theta[i] > upper[i]:
            theta[i] = upper[i]
    x_m_c = np.empty(n)
    for k in range(n):
        r = rows[k]
        x_m_c[k] = theta[r] + K1Kf[k] * x1[r]  # Eq. 36 (x1d' = 0)
    if feedforward != 0.0:
        pose = np.empty(5)
        _kpl.forward(JT, JI, q_meas, np.zeros(q_meas.shape[0]), KS)
        for k in range(n):
            r = rows[k]
            _kpl.frame_pose(FT, FP, KS, hm_ids[r // 3], pose)
            pr = r % 3
            e = math.atan2(pose[4], pose[3]) if pr == 2 else pose[pr]
            d = e + Kf[r] * F[r] - xh_ref[r]
            if pr == 2:
                d = _PI - (_PI - d) % _TWO_PI
            x_m_c[k] += feedforward * d
    for k in range(n):
        x_m[rows[k]] = x_m_c[k]
    return invkine(JT, JI, FT, FP, KS, q_m, x_m_c, rows, hm_ids, cfr, crow, ctg, 8, 1e-10)
