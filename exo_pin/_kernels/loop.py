"""The compiled closed loop: the built-in controllers' tick and many plant steps per call.

:func:`cascade_tick` is one sample of a built-in cascade in one call: FARC's update and its
differentiator (:func:`~exo_pin._kernels.intent.farc_intent`,
:func:`~exo_pin._kernels.filters.filter_step`), or a desired motion given on a time grid, then
C2's fused tick (:func:`~exo_pin._kernels.arc.c2_tick`) or C1's PID (Eq. 50). The controllers'
states are the controllers' own arrays, updated in place.

:func:`run_steps` is :func:`exo_pin.sim.simulate`'s loop for a run of steps: per step the
controller tick every ``control_period`` (zero-order hold between), the plant's simulator
step (:func:`~exo_pin._kernels.plant.planar_sim_step`), the invariant checks and one log row
every ``log_every`` control periods. It returns to Python at the end of the run of steps or
at the first step that needs Python (an event, see ``EV_*``), with the loop's counters in
``ic`` / ``fc`` so that Python can finish that step on the per-step path and call it again.

References (tests/test_compiled_loop.py holds them to 1e-9): the per-step loop of
:func:`exo_pin.sim.simulate` with the controllers' Python methods
(``CascadeController.step``, ``ForceIntentInference.desired``,
``AdaptiveRobustLowLevel.command``, ``PIDLowLevel.command``) and the plant's ``advance``.
"""

from __future__ import annotations

import math

import numpy as np

from . import planar as _kpl
from .arc import TICK_OK, c2_tick
from .filters import filter_step, filtered_difference
from .hydraulics import length_and_arm
from .intent import farc_intent
from .jit import entry, kernel
from .plant import planar_sim_step_in, stage_views, state_nv

# The high and low levels of a cascade (cascade_tick's ``levels``).
HIGH_FARC, HIGH_GRID = 0, 1
LOW_C2, LOW_C1 = 0, 1
# cascade_tick's status: done, FARC's invkine singular, C2's tick failed (its status in
# ``ic[IC_DETAIL]``), a non-finite command.
TICK_DONE, TICK_FARC_SINGULAR, TICK_C2_FAILED, TICK_NON_FINITE = 0, 1, 2, 3

# run_steps' events (its return value): the end of the run of steps, a state to project onto
# the constraints, an invariant violated (the plant step's info says which), a plant step the
# kernel could not finish (Python redoes it from the tick on), a failed controller tick, a
# tick whose interface wrench Python must compute (after a projection).
EV_END, EV_PROJECT, EV_FAULT, EV_PLANT, EV_TICK, EV_WRENCH = 0, 1, 2, 3, 4, 5

# Integer counters ``ic``: the current step, the end step, steps per control period, log_every,
# control samples so far, the next wrench is known (F_now valid), C2 has a previous P_Ld,
# high level, low level, true velocity, log rows written, the tick's detail status, the log
# wanted at the current step, cavitation.
IC_STEP, IC_END, IC_NCTRL, IC_LOG_EVERY, IC_SAMPLE, IC_HAVE_F, IC_HAVE_PREV = range(7)
IC_HIGH, IC_LOW, IC_TRUE_V, IC_ROWS, IC_DETAIL, IC_WANT, IC_CAVITATION = range(7, 14)
IC_SIZE = 14
# Float values ``fc``: dt, the last position residual, the pressure limit P_s + margin, the
# residual that stops the run, the projection tolerance, the human grid's inverse spacing.
FC_DT, FC_RESIDUAL, FC_P_HIGH, FC_MAX_RESIDUAL, FC_PROJECTION, FC_INV_SPACING = range(6)
FC_SIZE = 6

# A log row (``LB``): the standard signals, then the controllers' signals.
LOG_T, LOG_Q, LOG_V, LOG_P1, LOG_P2, LOG_U = 0, 1, 10, 19, 25, 31
LOG_TAU, LOG_F, LOG_XH, LOG_FL, LOG_FR, LOG_RES = 37, 43, 52, 61, 64, 67
LOG_VOID1, LOG_VOID2 = 68, 74
LOG_QD, LOG_VD, LOG_XM, LOG_DELTA, LOG_X1 = 80, 89, 98, 107, 116
LOG_VHAT, LOG_PLD, LOG_TAUN, LOG_Z2 = 125, 134, 140, 141
LOG_SIZE = 147


@kernel(refcounts=False)
def cascade_tick(ic, q, v, P1, P2, F, farc, flt, c2h, c2s, c1, grid, t, u):
    """One sample of a built-in cascade at time t [s] from the measurement q (9,), v (9,, used
    with ``ic[IC_TRUE_V]``), P1, P2 (6,), F (9,): the command into u (6,).

    farc: FARC's arrays and its differentiator's (G, Z, X) in ``flt``; the desired motion is
    X's rows 0..2 (with ``ic[IC_HIGH] == HIGH_GRID``, X's rows are taken from ``grid`` instead:
    (Q, V, A (r, 9), [1 / control period [1/s], the control sample of row 0])). c2h, c2s: C2's
    constant arguments and states; c1: C1's gains and states. Returns a ``TICK_*`` status.
    """
    use_true = ic[IC_TRUE_V] != 0
    G, Z, X = flt
    if ic[IC_HIGH] == HIGH_FARC:
        (
            JT,
            JI,
            FT,
            FP,
            KS,
            rows,
            x1,
            theta,
            gains,
            lower,
            upper,
            K1Kf,
            x_m,
            q_m,
            ids,
            cfr,
            crow,
            ctg,
            Kf,
            xr,
            ff,
        ) = farc
        status = farc_intent(
            JT, JI, FT, FP, KS, F, rows, ff[0], x1, theta, gains, lower, upper, K1Kf, x_m, q_m,
            ids, cfr, crow, ctg, q, Kf, ff[1], xr,
        )  # fmt: skip
        if status != 0:
            return TICK_FARC_SINGULAR
        filter_step(G, Z, q_m, X)
    else:
        GQ, GV, GA, gs = grid
        i = int(t * gs[0] + 0.5) - int(gs[1])  # the control sample, less the rows' first
        for j in range(9):
            X[0, j] = GQ[i, j]
            X[1, j] = GV[i, j]
            X[2, j] = GA[i, j]
    q_d = X[0]
    v_d = X[1]
    a_d = X[2]
    if ic[IC_LOW] == LOW_C2:
        JT2, JI2, FT2, FP2, KS2, pi, pf, B_a, hp, J6, Jd6, H6 = c2h
        y, w, v_hat, th3, g3, lo3, up3, th4, g4, lo4, up4, P_prev, out = c2s
        have_prev = ic[IC_HAVE_PREV] != 0
        status = c2_tick(
            JT2,
            JI2,
            FT2,
            FP2,
            KS2,
            pi,
            pf,
            B_a,
            hp,
            J6,
            Jd6,
            H6,
            q,
            v_hat,
            P1,
            P2,
            F,
            q_d,
            v_d,
            a_d,
            y,
            w,
            v,
            use_true,
            th3,
            g3,
            lo3,
            up3,
            th4,
            g4,
            lo4,
            up4,
            P_prev,
            have_prev,
            out,
        )  # fmt: skip (v and P_prev are read only with use_true, have_prev)
        if status != TICK_OK:
            ic[IC_DETAIL] = status
            return TICK_C2_FAILED
        for i in range(9):
            v_hat[i] = out[6 + i]
        for j in range(6):
            P_prev[j] = out[15 + j]
            u[j] = out[j]
        ic[IC_HAVE_PREV] = 1
    else:
        gains, hp1, dv, x_prev, integral, z2, cf, v_ext, v_ret = c1
        nv = q.shape[0]
        if not use_true:
            filtered_difference(dv, x_prev, q[nv - 6 :], cf[0], cf[1])
        dt = cf[2]
        limit = cf[3]
        for j in range(6):
            qj = q[nv - 6 + j]
            rate = v[nv - 6 + j] if use_true else dv[j]
            e = qj - q_d[nv - 6 + j]
            e_dot = rate - v_d[nv - 6 + j]
            integral[j] += dt * e
            arm = length_and_arm(hp1, j, qj)[1]
            vd = v_d[nv - 6 + j]
            w = (
                -gains[0, j] * e - gains[1, j] * integral[j] - gains[2, j] * e_dot + gains[3, j] * vd
            )  # Eq. 50
            if cf[5] != 0.0:  # flow-normalised
                s = arm * w
                uj = (v_ext[j] if s > 0.0 else v_ret[j]) * s
            else:
                sign = 1.0 if arm > 0.0 else (-1.0 if arm < 0.0 else 0.0)
                uj = sign * w
                if cf[4] != 0.0:
                    s = arm * vd
                    uj += cf[4] * ((v_ext[j] if s > 0.0 else v_ret[j]) * s)
            u[j] = min(max(uj, -limit), limit)
            z2[j] = e
    total = 0.0
    for j in range(6):
        total += u[j]
    if not math.isfinite(total):
        return TICK_NON_FINITE
    return TICK_DONE


@kernel(refcounts=True)
def _log_row(LB, r, t, x, u, pc, Hh, human, feet_i, feet_f, ic, fc, farc, flt, c2s, c1):
    """Row r of the log block: the sample at t (the state x and command u at the start of the
    step, the plant step's first-stage outputs, the controllers' signals)."""
    JT, JI, FT, FP, KS = pc[0], pc[1], pc[2], pc[3], pc[4]
    aux0 = pc[10]
    nv = 9
    row = LB[r]
    row[LOG_T] = t
    for i in range(nv):
        row[LOG_Q + i] = x[i]
        row[LOG_V + i] = x[nv + i]
    for j in range(6):
        row[LOG_P1 + j] = x[2 * nv + j]
        row[LOG_P2 + j] = x[2 * nv + 6 + j]
        row[LOG_U + j] = u[j]
        row[LOG_TAU + j] = aux0[j]  # AUX_TAU
    for i in range(9):
        row[LOG_F + i] = aux0[6 + i] if human else 0.0  # AUX_F
        row[LOG_XH + i] = Hh[0, i] if human else np.nan
    for i in range(3):
        row[LOG_FL + i] = 0.0
        row[LOG_FR + i] = 0.0
    if feet_i.shape[0] > 0:
        lam0 = 27  # AUX_LAM
        shifted = False
        for f in range(feet_i.shape[0]):
            if feet_i[f, 6] >= 0:
                shifted = True
        if shifted:
            _kpl.forward(JT, JI, x[0:nv], x[nv : 2 * nv], KS)
        pose = np.empty(5)
        for f in range(feet_i.shape[0]):
            w0 = 0.0
            w1 = 0.0
            w2 = 0.0
            start = feet_i[f, 1]
            for k in range(feet_i[f, 2]):
                val = aux0[lam0 + start + k]
                slot = feet_i[f, 3 + k]
                if slot == 0:
                    w0 = val
                elif slot == 1:
                    w1 = val
                else:
                    w2 = val
            if feet_f[f] != 0.0:
                w0 = feet_f[f] * w1
            if feet_i[f, 6] >= 0:  # the wrench shifted to the sole: Tz += (p - s) x F
                _kpl.frame_pose(FT, FP, KS, feet_i[f, 6], pose)
                px = pose[0]
                py = pose[1]
                _kpl.frame_pose(FT, FP, KS, feet_i[f, 7], pose)
                w2 += (px - pose[0]) * w1 - (py - pose[1]) * w0
            o = LOG_FL if feet_i[f, 0] == 0 else LOG_FR
            row[o] += w0
            row[o + 1] += w1
            row[o + 2] += w2
    row[LOG_RES] = fc[FC_RESIDUAL]
    if ic[IC_CAVITATION] != 0:
        c = x.shape[0] - 12
        for j in range(6):
            row[LOG_VOID1 + j] = x[c + j]
            row[LOG_VOID2 + j] = x[c + 6 + j]
    X = flt[2]
    for i in range(9):
        row[LOG_QD + i] = X[0, i]
        row[LOG_VD + i] = X[1, i]
    if ic[IC_HIGH] == HIGH_FARC:
        x1 = farc[6]
        theta = farc[7]
        x_m = farc[12]
        for i in range(9):
            row[LOG_XM + i] = x_m[i]
            row[LOG_DELTA + i] = theta[i]
            row[LOG_X1 + i] = x1[i]
    if ic[IC_LOW] == LOW_C2:
        out = c2s[12]
        k = out.shape[0] - 22
        for i in range(9):
            row[LOG_VHAT + i] = out[6 + i]
        for j in range(6):
            row[LOG_PLD + j] = out[15 + j]
        row[LOG_TAUN] = out[21 + k]
    else:
        z2 = c1[5]
        for j in range(6):
            row[LOG_Z2 + j] = z2[j]


@entry(refcounts=False)
def run_steps(
    ic, fc, x, F_now, u, pc, Hh, HP, HV, T0, T1, out, feet_i, feet_f, farc, flt, c2h, c2s, c1, grid, LB, extras,
):  # fmt: skip
    """Steps ``ic[IC_STEP]`` up to ``ic[IC_END]`` of the closed loop (see the module docstring).

    x (n,): the state at the current step, updated; F_now (9,): the interface wrench there
    (valid with ``ic[IC_HAVE_F]``; Python computes it otherwise); u (6,): the held command;
    pc, Hh, HP, HV, T0, T1, out: :func:`planar_sim_step`'s arguments (the grid's inverse
    spacing in ``fc[FC_INV_SPACING]``; HP has one row without a human grid); feet_i (nf, 8),
    feet_f (nf,): how the contact forces make F_L, F_R (per foot entry: foot (0 left, 1
    right), first multiplier, count, its planar slots (3), the contact and sole frames of a
    shifted wrench (-1 when not shifted); its friction coefficient); LB (rows, LOG_SIZE): the
    log rows of this call, from row 0 (``ic[IC_ROWS]`` of them on return). extras: None for
    a plant with the packaged features (cavitation; no valve dynamics, sliding contacts or
    wearer's loads: a type, so numba compiles this run_steps without the others), else si
    (each feature looked up at run time; :func:`~exo_pin._kernels.plant.planar_rk4_in`).

    Returns an ``EV_*`` event: EV_END (``ic[IC_STEP] == ic[IC_END]``), or at step
    ``ic[IC_STEP]``: EV_TICK (the tick failed, its status in ``ic[IC_DETAIL]``), EV_PLANT (the
    tick done, the plant step not: Python redoes it, its log row not written, ``ic[IC_WANT]``
    says whether it is wanted), EV_FAULT (the step done and logged, ``out`` the new state
    whose invariant failed, x unchanged), EV_PROJECT (the step done, x the new state to
    project; ``ic[IC_STEP]`` then already points at the next step) and EV_WRENCH (a tick is
    due and F_now is not known: Python computes it, sets ``ic[IC_HAVE_F]`` and calls again).
    """
    JT, JI, FT, FP, KS, fr, W, si, K, xs, aux0, info, F27 = pc
    dt = fc[FC_DT]
    n_ctrl = ic[IC_NCTRL]
    human = si[1] != 0  # I_HUMAN
    gridded = HP.shape[0] > 1
    n = x.shape[0]
    nv = 9
    views = stage_views(W, si, state_nv(n, si), JT.shape[0])  # once per call, not per step
    ic[IC_ROWS] = 0
    while ic[IC_STEP] < ic[IC_END]:
        step = ic[IC_STEP]
        t = step * dt
        want = False
        if step % n_ctrl == 0:
            if ic[IC_HAVE_F] == 0:
                return EV_WRENCH
            status = cascade_tick(
                ic, x[0:nv], x[nv : 2 * nv], x[2 * nv : 2 * nv + 6], x[2 * nv + 6 : 2 * nv + 12], F_now,
                farc, flt, c2h, c2s, c1, grid, t, u,
            )  # fmt: skip
            if status != TICK_DONE:
                ic[IC_DETAIL] = status if status != TICK_C2_FAILED else 10 + ic[IC_DETAIL]
                return EV_TICK
            want = ic[IC_SAMPLE] % ic[IC_LOG_EVERY] == 0
            ic[IC_SAMPLE] += 1
        ic[IC_WANT] = 1 if want else 0
        t_next = (step + 1) * dt
        status, _ = planar_sim_step_in(
            x, u, t, t_next, dt, Hh, gridded, HP, HV, fc[FC_INV_SPACING], T0, T1, out,
            JT, JI, FT, FP, KS, fr, W, si, K, xs, aux0, info, F27, views, extras,
        )  # fmt: skip
        res_ok = info[5]
        if status != 0 or res_ok % 2.0 != 1.0 or (human and res_ok >= 2.0):
            return EV_PLANT
        if want:
            _log_row(LB, ic[IC_ROWS], t, x, u, pc, Hh, human, feet_i, feet_f, ic, fc, farc, flt, c2s, c1)
            ic[IC_ROWS] += 1
        fc[FC_RESIDUAL] = info[3]
        if info[0] != 1.0 or info[1] < 0.0 or info[2] > fc[FC_P_HIGH] or info[3] > fc[FC_MAX_RESIDUAL]:
            return EV_FAULT
        for i in range(n):
            x[i] = out[i]
        for i in range(9):
            F_now[i] = F27[i]
        ic[IC_HAVE_F] = 1
        ic[IC_STEP] = step + 1
        tol = fc[FC_PROJECTION]
        if info[3] > tol or info[4] > tol:
            ic[IC_HAVE_F] = 0
            return EV_PROJECT
    return EV_END
