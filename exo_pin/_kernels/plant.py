"""Kernels of the plant's right-hand side on the planar rigid-body kernel: the fast path of
:class:`exo_pin.plant.Plant`.

One RK4 stage of the plant needs, besides the rigid-body terms (:mod:`exo_pin._kernels.planar`),
only small arithmetic: the six cylinders (:mod:`exo_pin._kernels.hydraulics`), the interface
springs (Eq. 28, :mod:`exo_pin._kernels.interface`) and the KKT solve of the phase's forward
dynamics (:mod:`exo_pin._kernels.linalg`). This module strings them together:
:func:`planar_stage` evaluates the state derivative, :func:`planar_rk4` a step and
:func:`planar_sim_step` what the simulator does per step, each in one compiled call with few
arguments (the packed arrays of :func:`pack`). It also holds the stage's parts that the
Pinocchio-fed stage (:mod:`exo_pin._kernels.pinocchio_stage`, for robots the planar kernel does
not cover) shares.

The references (tests/test_fast_paths.py holds them to 1e-9): ``Plant(backend="reference")``,
i.e. :func:`exo_pin.hydraulics.pressure_derivatives`, :func:`~exo_pin.hydraulics.joint_torques`,
:func:`~exo_pin.hydraulics.friction_torques`, :func:`~exo_pin.hydraulics.valve_derivatives`,
:func:`exo_pin.interface.exo_interaction_state` with :func:`~exo_pin.interface.interaction_wrench`,
:func:`exo_pin.constrained.forward_dynamics`; in the references' order (mostly bit for bit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..hydraulics.parameters import PACKED_ROWS
from . import planar as _kpl
from .human import human_sample, wearer_plate_force
from .hydraulics import cavitating_rhs, cavitation_step, hydraulic_rhs, valve_rhs
from .interface import (
    planar_interface_kinematics,
    spring_wrench,
)
from .jit import entry, kernel
from .linalg import OK, kkt_solve_force_ws, kkt_solve_ws, nan_max, row_dot

# Status codes of the stages: OK, NON_FINITE, and the KKT solve's NOT_PD = 2, SINGULAR = 3
# (exo_pin._kernels.linalg).
NON_FINITE = 1
HUMAN_OUT_OF_RANGE = 4  # status: a time outside the human's grid

# ----------------------------------------------------------------------------- packing
# The plant's constant data travel in two arrays (a compiled call costs ~0.1 us per argument).
# W (float64): hydraulics (PACKED_ROWS x 6), B (nv x 6), interface gains (2 x 9), per constraint
# row its sliding friction coefficient (MAX_ROWS), the wearer's block (WEARER_SIZE: a flag, the
# cuffs' (x, y) in their soles' frames (2 x 2), per RK4 stage time (F_L, cop_L, F_R, cop_R),
# written by the caller: exo_pin.human.wearer), then the outputs tau (6), F_hm (9), x_e (9),
# 3 spare, lambda (up to 12), then the stages' scratch. si (int64): valve dynamics, human,
# damping, m, cavitation, then crow (m), cidx (m), the interaction frames' support (3 x nv).
W_HYD = 0
W_B = W_HYD + PACKED_ROWS * 6
MAX_ROWS = 12
WEARER_SIZE = 5 + 3 * 4
I_VALVE, I_HUMAN, I_DAMPED, I_M, I_CAVITATION, I_ROWS = range(6)
AUX_TAU, AUX_F, AUX_POSE, AUX_LAM = 0, 6, 15, 27
AUX_SIZE = AUX_LAM + 12


def scratch_size(nv: int) -> int:
    """Length of the scratch block after W's aux part (planar_stage's work arrays)."""
    return 8 * nv * nv + 64 * nv + 512


@njit(cache=True, nogil=True, inline="always")
def _aux_offset(nv):
    """Where W's aux block starts: after hp, B (nv x 6), gains (18), friction (MAX_ROWS) and
    the wearer block (WEARER_SIZE)."""
    return W_B + nv * 6 + 18 + MAX_ROWS + WEARER_SIZE


@njit(cache=True, nogil=True, inline="always")
def wearer_block(W, nv):
    """View of W's wearer block (WEARER_SIZE,): [flag, cuff offsets (4), loads (3 x 4)]."""
    o = W_B + nv * 6 + 18 + MAX_ROWS
    return W[o : o + WEARER_SIZE]


def pack(
    hp, B, gains, valve_dynamics, human, damped, crow, cidx, support, friction=None, cuffs=None, cavitation=False
):  # fmt: skip
    """(W, si, aux) for the stages (:func:`planar_stage`,
    :func:`exo_pin._kernels.pinocchio_stage.plant_stage`); aux is the view of W that receives
    the outputs. ``friction`` (m,): per constraint row its sliding friction coefficient
    (default none). ``cuffs`` (2, 2): the cuffs' (x, y) in their soles' frames, turning the
    wearer's foot-plate loads on (they then need a human); default off. ``cavitation``: the
    state carries the chambers' 12 void volumes."""
    nv = B.shape[0]
    w_gains = W_B + nv * 6
    w_aux = _aux_offset(nv)
    W = np.zeros(w_aux + AUX_SIZE + scratch_size(nv))
    W[W_HYD:W_B] = np.asarray(hp, dtype=float).ravel()
    W[W_B:w_gains] = np.asarray(B, dtype=float).ravel()
    W[w_gains : w_gains + 18] = np.asarray(gains, dtype=float).ravel()
    m = len(crow)
    if m > MAX_ROWS:
        raise ValueError(f"pack: {m} constraint rows, at most {MAX_ROWS}")
    if friction is not None:
        W[w_gains + 18 : w_gains + 18 + m] = np.asarray(friction, dtype=float)
    if cuffs is not None:
        o = w_gains + 18 + MAX_ROWS
        W[o] = 1.0
        W[o + 1 : o + 5] = np.asarray(cuffs, dtype=float).ravel()
    si = np.concatenate(
        (
            np.array([int(valve_dynamics), int(human), int(damped), m, int(cavitation)], dtype=np.int64),
            np.asarray(crow, dtype=np.int64),
            np.asarray(cidx, dtype=np.int64),
            np.asarray(support, dtype=np.int64).ravel(),
        )
    )
    return W, si, W[w_aux:]


@njit(cache=True, nogil=True, inline="always")
def packed_views(W, nv):
    """Views of W's constant blocks (:func:`pack`): hp (PACKED_ROWS, 6), B (nv, 6), gains
    (2, 9), and the aux block (AUX_SIZE,) that receives the outputs."""
    w_gains = W_B + nv * 6
    w_aux = _aux_offset(nv)
    hp = W[W_HYD : W_HYD + PACKED_ROWS * 6].reshape((PACKED_ROWS, 6))
    B = W[W_B:w_gains].reshape((nv, 6))
    gains = W[w_gains : w_gains + 18].reshape((2, 9))
    return hp, B, gains, W[w_aux : w_aux + AUX_SIZE]


@njit(cache=True, nogil=True, inline="always")
def _friction_rows(W, nv, m):
    """View of W's friction coefficients of the m constraint rows (:func:`pack`)."""
    o = W_B + nv * 6 + 18
    return W[o : o + m]


@njit(cache=True, nogil=True, inline="always")
def output_views(aux, m):
    """Views of the aux block's outputs: tau (6,), F_hm (9,), x_e (9,) and lambda (m,)."""
    return (
        aux[AUX_TAU : AUX_TAU + 6],
        aux[AUX_F : AUX_F + 9],
        aux[AUX_POSE : AUX_POSE + 9],
        aux[AUX_LAM : AUX_LAM + m],
    )


@njit(cache=True, nogil=True, inline="always")
def nan_sum(x, n):
    """sum of ``x[i] * 0.0`` over the first n entries: 0.0, or NaN when one is not finite."""
    finite = 0.0
    for i in range(n):
        finite += x[i] * 0.0
    return finite


@njit(cache=True, nogil=True, inline="always")
def state_nv(n, si):
    """nv of a state of length n = 2 nv + 12 (P1, P2) [+ 12 valve] [+ 12 voids]."""
    return (n - 12 - (12 if si[I_VALVE] != 0 else 0) - (12 if si[I_CAVITATION] != 0 else 0)) // 2


@njit(cache=True, nogil=True, inline="always")
def void_offset(nv, si):
    """Index of the first void volume in the state (valid with cavitation)."""
    return 2 * nv + 12 + (12 if si[I_VALVE] != 0 else 0)


@kernel
def cavitation_update(hp, x, nv, si):
    """After an RK4 step: the chambers' (P, void) of state x made consistent in place
    (:func:`exo_pin._kernels.hydraulics.cavitation_step`); nothing without cavitation."""
    if si[I_CAVITATION] == 0:
        return
    s = 2 * nv
    c = void_offset(nv, si)
    cavitation_step(hp, x[nv - 6 : nv], x[s : s + 6], x[s + 6 : s + 12], x[c : c + 6], x[c + 6 : c + 12])


# ----------------------------------------------------------------------------- RK4
@kernel
def rk4_update(x0, K, stage, dt, out):
    """The state after RK4 stage ``stage`` (0..3): x0 + c K[stage] for the next stage's
    evaluation (c = dt/2, dt/2, dt), or after stage 3 the step's result
    ``x0 + dt/6 (k1 + 2 k2 + 2 k3 + k4)``. Nothing for stage < 0."""
    n = x0.shape[0]
    if stage == 0 or stage == 1:
        c = 0.5 * dt
        for i in range(n):
            out[i] = x0[i] + c * K[stage, i]
    elif stage == 2:
        for i in range(n):
            out[i] = x0[i] + dt * K[2, i]
    elif stage == 3:
        c = dt / 6.0
        for i in range(n):
            out[i] = x0[i] + c * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])


# ----------------------------------------------------------------------------- stage parts
@kernel
def actuation(hp, xs, u, nv, valve_dynamics, tau, dx, si):
    """The cylinders' part of a stage at xs: the chambers' (valve's, voids') derivatives into
    dx, joint torques [N m] into tau (6,). 0.0, or NaN when a torque is not finite."""
    s = 2 * nv
    x_v = xs[s + 12 : s + 18] if valve_dynamics else u
    if si[I_CAVITATION] != 0:
        c = void_offset(nv, si)
        cavitating_rhs(
            hp, xs[nv - 6 : nv], xs[s - 6 : s], xs[s : s + 6], xs[s + 6 : s + 12], x_v, xs[c : c + 6],
            xs[c + 6 : c + 12], tau, dx[s : s + 6], dx[s + 6 : s + 12], dx[c : c + 6], dx[c + 6 : c + 12],
        )  # fmt: skip
    else:
        hydraulic_rhs(
            hp, xs[nv - 6 : nv], xs[s - 6 : s], xs[s : s + 6], xs[s + 6 : s + 12], x_v, tau, dx[s : s + 6],
            dx[s + 6 : s + 12],
        )  # fmt: skip
    if valve_dynamics:
        valve_rhs(hp, xs[s + 12 : s + 18], xs[s + 18 : s + 24], u, dx[s + 12 : s + 18], dx[s + 18 : s + 24])
    return nan_sum(tau, 6)


@kernel
def actuated_force(B, tau, nle, rhs):
    """rhs (nv,) = B tau - nle: the actuators' generalized force less the bias terms."""
    for i in range(rhs.shape[0]):
        acc = 0.0
        for j in range(6):
            acc += B[i, j] * tau[j]
        rhs[i] = acc - nle[i]


@njit(cache=True, nogil=True, inline="always")
def interface_force(h_pose, h_vel, ep, ev, Jh, gains, si, F, rhs):
    """The interface wrench F (9,) (Eq. 28) from the frames' poses ep, velocities ev (9,), the
    human's h_pose, h_vel; ``rhs += J_hm^T F`` (Jh (3, 3, nv)). 0.0, or NaN when not finite."""
    finite = 0.0
    spring_wrench(h_pose, h_vel, ep, ev, gains, si[I_DAMPED] != 0, F)
    for i in range(9):
        finite += F[i] * 0.0 + h_vel[i] * 0.0
    for i in range(rhs.shape[0]):
        acc = 0.0
        for k in range(3):
            acc += Jh[k, 0, i] * F[3 * k] + Jh[k, 1, i] * F[3 * k + 1] + Jh[k, 2, i] * F[3 * k + 2]
        rhs[i] += acc
    return finite


# ----------------------------------------------------------------------------- planar path
# The same stage on the compiled planar rigid-body kernel (exo_pin._kernels.planar) instead
# of Pinocchio: one compiled call per RK4 step. ``fr`` (5,) holds the frame ids of the (up to
# two) contacts (-1 when absent) and of back, l_cuff, r_cuff; ``Hh`` (6, 9) the human's poses
# and velocities at t, t + dt/2 and t + dt (rows pose, velocity per time).


@kernel
def _planar_row(r):
    if r == 0:
        return 0
    if r == 1:
        return 1
    if r == 5:
        return 2
    return -1


@entry
def planar_supported(si):
    """True when every locked row is in the plane (vx, vy, wz)."""
    m = si[I_M]
    for r in range(m):
        if _planar_row(si[I_ROWS + r]) < 0:
            return False
    return True


@kernel(refcounts=True)  # returns views: see exo_pin._kernels.jit
def stage_views(W, si, nv, nj):
    """Views of W's blocks for :func:`_stages` ((hp, B, gains, aux, friction, wearer), and
    the work arrays in its scratch block): made once per compiled call (about 0.5 us)."""
    m = si[I_M]
    hp, B, gains, aux = packed_views(W, nv)
    o = _aux_offset(nv) + AUX_SIZE
    M = W[o : o + nv * nv].reshape((nv, nv))
    o += nv * nv
    nle = W[o : o + nv]
    o += nv
    G = W[o : o + nv]
    o += nv
    rhs = W[o : o + nv]
    o += nv
    ev = W[o : o + 9]
    o += 9
    Jh = W[o : o + 9 * nv].reshape((3, 3, nv))
    o += 9 * nv
    Jc = W[o : o + m * nv].reshape((m, nv))
    o += m * nv
    gamma = W[o : o + m]
    o += m
    Jf = W[o : o + 6 * nv].reshape((2, 3, nv))
    o += 6 * nv
    af = W[o : o + 6].reshape((2, 3))
    o += 6
    pose = W[o : o + 5]
    o += 5
    work = W[o : o + 6 * nj].reshape((nj, 6))
    o += 6 * nj
    L = W[o : o + nv * nv].reshape((nv, nv))
    o += nv * nv
    X = W[o : o + nv * (m + 1)].reshape((nv, m + 1))
    o += nv * (m + 1)
    y = W[o : o + nv]
    o += nv
    A = W[o : o + m * m].reshape((m, m))
    o += m * m
    b = W[o : o + m]
    o += m
    Jforce = W[o : o + m * nv].reshape((m, nv))
    consts = (hp, B, gains, aux, _friction_rows(W, nv, m), wearer_block(W, nv))
    return consts, (M, nle, G, rhs, ev, Jh, Jc, gamma, Jf, af, pose, work, L, X, y, A, b, Jforce)


@entry(refcounts=True)
def planar_stage(xs, u, JT, JI, FT, FP, KS, fr, Hh, W, si, K, row):
    """The plant's state derivative at xs into K[row] on the planar kernel (as
    :func:`plant_stage`, without the RK4 update), the human's pose and velocity in Hh's rows 0
    and 1 (9,). Returns OK, NON_FINITE, NOT_PD or SINGULAR."""
    views = stage_views(W, si, state_nv(xs.shape[0], si), JT.shape[0])
    return _stages(xs, u, 0.0, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, xs, xs, views, si, row)[0]


@kernel(refcounts=False)
def _stages(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0, views, extras, row):
    """The plant's stages with W's views made (:func:`stage_views`): with ``row`` < 0 the four
    stages of an RK4 step from x (:func:`planar_rk4_in`; the human at t, t + dt/2, t + dt in
    Hh's rows 0..5), else one stage, the derivative at x into K[row] (the human in Hh's rows 0,
    1). The views' tuples are taken apart once per call, not per stage. extras: None for the
    packaged plant's features (cavitation; no valve dynamics, sliding contacts, wearer's
    loads: numba compiles only them), else si (each looked up at run time). Returns (status,
    stage) as :func:`planar_rk4`.

    A kernel of its own, not numba-inlined (which copied and retyped its IR into each caller:
    about 1.4 s of the plant step's 11 s compile); LLVM sees it whole in the compiled loop's
    module. It allocates nothing and returns numbers, so it is marked ``refcounts=False``:
    every caller, the counting entries and the loop's uncounted step alike, gets that one
    compilation (unmarked, it would take its first caller's setting)."""
    nv = state_nv(x.shape[0], si)
    consts, ws = views
    hp, B, gains, aux, friction, wearer = consts
    M, nle, G, rhs, ev, Jh, Jc, gamma, Jf, af, pose, work, L, X, y, A, b, Jforce = ws
    valve_dynamics = si[I_VALVE] != 0
    m = si[I_M]
    tau, F, ep, lam = output_views(aux, m)
    w_aux = _aux_offset(nv)
    sliding = False  # which rows slide is fixed for the call: once, not per stage
    if extras is not None:
        for r in range(m):
            sliding = sliding or friction[r] != 0.0
    for stage in range(4 if row < 0 else 1):
        # hs: which of the step's stage times (0, 1, 2: t, t + dt/2, t + dt), for the
        # wearer's loads and the human's rows
        hs = 0 if stage == 0 else (1 if stage < 3 else 2)
        xs_ = x if stage == 0 else xs
        dx = K[stage] if row < 0 else K[row]
        h_pose = Hh[2 * hs]
        h_vel = Hh[2 * hs + 1]
        q = xs_[0:nv]
        v = xs_[nv : 2 * nv]
        finite = nan_sum(xs_, 2 * nv)
        if finite != 0.0:
            return NON_FINITE, stage
        _kpl.forward(JT, JI, q, v, KS)
        if extras is None:  # actuation's path with cavitation, without valve dynamics
            s = 2 * nv
            c = void_offset(nv, si)
            cavitating_rhs(
                hp, xs_[nv - 6 : nv], xs_[s - 6 : s], xs_[s : s + 6], xs_[s + 6 : s + 12], u, xs_[c : c + 6],
                xs_[c + 6 : c + 12], tau, dx[s : s + 6], dx[s + 6 : s + 12], dx[c : c + 6], dx[c + 6 : c + 12],
            )  # fmt: skip
            finite += nan_sum(tau, 6)
        else:
            finite += actuation(hp, xs_, u, nv, valve_dynamics, tau, dx, si)
        _kpl.mass_matrix(JT, JI, KS, M, work)
        _kpl.bias_terms(JT, JI, KS, nle, G, work)
        actuated_force(B, tau, nle, rhs)
        if si[I_HUMAN] != 0:
            planar_interface_kinematics(JT, JI, FT, FP, KS, fr, v, Jh, ep, ev, pose)
            finite += interface_force(h_pose, h_vel, ep, ev, Jh, gains, si, F, rhs)
            if extras is not None:
                if wearer[0] != 0.0:
                    finite += wearer_plate_force(wearer, hs, ep, Jh, rhs)
        else:
            F[:] = 0.0
        if finite != 0.0:  # NaN: something above was not finite
            return NON_FINITE, stage
        for c in range(2):
            f = fr[c]
            if f >= 0:
                _kpl.frame_jacobian(JI, FT, FP, KS, f, Jf[c])
                _kpl.frame_drift(FT, FP, KS, f, af[c])
        for r in range(m):
            pr = _planar_row(si[I_ROWS + r])
            c = si[I_ROWS + m + r]
            for i in range(nv):
                Jc[r, i] = Jf[c, pr, i]
            gamma[r] = af[c, pr]
        # sliding: F_x = c F_n on their normal rows, J_f = J_c + c J_x there
        if extras is not None and sliding:
            for r in range(m):
                c = si[I_ROWS + m + r]
                for i in range(nv):
                    Jforce[r, i] = Jc[r, i] + friction[r] * Jf[c, 0, i]
            status = kkt_solve_force_ws(M, rhs, Jc, Jforce, gamma, dx[nv : 2 * nv], lam, L, X, y, A, b)
        else:
            status = kkt_solve_ws(M, rhs, Jc, gamma, dx[nv : 2 * nv], lam, L, X, y, A, b)
        if status != OK:
            return status, stage
        for i in range(nv):
            dx[i] = v[i]
        if row < 0:
            if stage == 0:
                for i in range(AUX_SIZE):
                    aux0[i] = W[w_aux + i]
            rk4_update(x, K, stage, dt, out if stage == 3 else xs)
    if row < 0:
        cavitation_update(hp, out, nv, si)
    return OK, -1


@njit(cache=True, nogil=True, inline="always")
def planar_rk4(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0):
    """One RK4 step of the plant on the planar kernel: ``out`` = the state after dt [s].

    Stage 0's outputs (tau, F_hm, x_e, lambda: W's aux block) are copied to aux0. With
    cavitation the result's chambers are made consistent (:func:`cavitation_update`). Returns
    (OK, -1), or (status, stage) of the first failing evaluation (the caller then redoes the
    step on the reference path, which raises the documented error).
    """
    views = stage_views(W, si, state_nv(xs.shape[0], si), JT.shape[0])
    return planar_rk4_in(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0, views, si)


@njit(cache=True, nogil=True, inline="always")
def planar_rk4_in(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0, views, extras):
    """:func:`planar_rk4` with ``views`` = :func:`stage_views`' (the compiled loop's, once per
    call); extras: None for the packaged plant's features (see :func:`_stages`), else si."""
    return _stages(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0, views, extras, -1)


@entry
def planar_interaction(q, v, h_pose, h_vel, JT, JI, FT, FP, KS, fr, W, si, out):
    """The interface wrench at (q, v) (Plant.interaction): out (27,) = F_hm, x_e, x_e' (9 each)."""
    _kpl.forward(JT, JI, q, v, KS)
    _interaction_here(v, h_pose, h_vel, JT, JI, FT, FP, KS, fr, W, si, out)


@kernel(refcounts=True)
def _interaction_here(v, h_pose, h_vel, JT, JI, FT, FP, KS, fr, W, si, out):
    """:func:`planar_interaction` with KS already at (q, v)."""
    nv = v.shape[0]
    Jh = np.empty((3, 3, nv))
    planar_interface_kinematics(JT, JI, FT, FP, KS, fr, v, Jh, out[9:18], out[18:27], np.empty(5))
    gains = packed_views(W, nv)[2]
    spring_wrench(h_pose, h_vel, out[9:18], out[18:27], gains, si[I_DAMPED] != 0, out[0:9])


@entry(refcounts=True)
def planar_constraint_residual(q, v, T0, T1, JT, JI, FT, FP, KS, fr, si, out):
    """:func:`constraint_residual` on the planar kernel: T0, T1 the contacts' target placements
    (4 x 4). Writes out = (max |r|, max |J_c v|); False for a target rotation not about z."""
    nv = q.shape[0]
    _kpl.forward(JT, JI, q, v, KS)
    m = si[I_M]
    pos = 0.0
    vel = 0.0
    pose = np.empty(5)
    Jp = np.empty((3, nv))
    here = -1  # the contact whose pose and Jacobian are in pose, Jp (each contact's rows are adjacent)
    for r in range(m):
        row = si[I_ROWS + r]
        k = si[I_ROWS + m + r]
        f = fr[k]
        T = T0 if k == 0 else T1
        if k != here:
            _kpl.frame_pose(FT, FP, KS, f, pose)
            _kpl.frame_jacobian(JI, FT, FP, KS, f, Jp)
            here = k
        if row < 3:
            e = pose[row] - T[row, 3]
        else:
            if not (
                T[0, 2] == 0.0 and T[1, 2] == 0.0 and T[2, 0] == 0.0 and T[2, 1] == 0.0 and T[2, 2] == 1.0
            ):
                return False
            c = pose[3]
            s = pose[4]
            E00 = c * T[0, 0] - s * T[0, 1]  # (R R_T^T)[0, 0]
            E10 = s * T[0, 0] + c * T[0, 1]  # (R R_T^T)[1, 0]
            e = math.atan2(E10, E00) if row == 5 else 0.0
        pos = nan_max(pos, abs(e))
        pr = _planar_row(row)
        if pr >= 0:
            vel = nan_max(vel, abs(row_dot(Jp, pr, v)))
        else:
            vel = nan_max(vel, 0.0)
    out[0] = pos
    out[1] = vel
    return True


@njit(cache=True, nogil=True, inline="always")
def planar_sim_step(
    x, u, t, t_next, dt, Hh, grid, HP, HV, inv_spacing, T0, T1, out, JT, JI, FT, FP, KS, fr, W, si, K, xs,
    aux0, info, F27,
):  # fmt: skip
    """What the simulator does per plant step, in one call: :func:`planar_rk4` into ``out``,
    then at the new state the invariants and the next measurement's interface wrench.

    The human at t, t + dt/2, t + dt (Hh (8, 9) rows 0..5) and t_next (rows 6, 7) is sampled
    from the grid HP, HV (:func:`human_sample`) when ``grid``, else given in Hh. info (6,):
    finite (1.0 / 0.0), the smallest and largest chamber pressure [Pa], the position and
    velocity residuals (:func:`planar_constraint_residual`, T0, T1), 1.0 when computable
    (targets rotating about z; + 2.0 when the next wrench is not finite). F27 (27,):
    :func:`planar_interaction` at (t_next, out) (0 without a human). Returns (status, stage)
    as :func:`planar_rk4`, or (HUMAN_OUT_OF_RANGE, -1)."""
    views = stage_views(W, si, state_nv(x.shape[0], si), JT.shape[0])
    return planar_sim_step_in(
        x, u, t, t_next, dt, Hh, grid, HP, HV, inv_spacing, T0, T1, out, JT, JI, FT, FP, KS, fr, W, si, K, xs,
        aux0, info, F27, views, si,
    )  # fmt: skip


@kernel(refcounts=False)
def planar_sim_step_in(
    x, u, t, t_next, dt, Hh, grid, HP, HV, inv_spacing, T0, T1, out, JT, JI, FT, FP, KS, fr, W, si, K, xs,
    aux0, info, F27, views, extras,
):  # fmt: skip
    """:func:`planar_sim_step` with ``views`` = :func:`stage_views`', ``extras`` as planar_rk4_in's."""
    end = t + dt
    hrow = 4 if t_next == end else 6
    if grid and si[I_HUMAN] != 0:
        half = t + 0.5 * dt
        ok = human_sample(HP, HV, inv_spacing, t, Hh[0], Hh[1])
        ok = ok and human_sample(HP, HV, inv_spacing, half, Hh[2], Hh[3])
        ok = ok and human_sample(HP, HV, inv_spacing, end, Hh[4], Hh[5])
        if hrow == 6:
            ok = ok and human_sample(HP, HV, inv_spacing, t_next, Hh[6], Hh[7])
        if not ok:
            return HUMAN_OUT_OF_RANGE, -1
    status, stage = planar_rk4_in(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0, views, extras)  # fmt: skip
    if status != OK:
        return status, stage
    n = out.shape[0]
    nv = state_nv(n, si)
    info[0] = 1.0 if nan_sum(out, n) == 0.0 else 0.0
    lo = math.inf
    hi = -math.inf
    for i in range(2 * nv, 2 * nv + 12):
        p = out[i]
        if p < lo:
            lo = p
        if p > hi:
            hi = p
    info[1] = lo
    info[2] = hi
    q = out[0:nv]
    v = out[nv : 2 * nv]
    if si[I_M] == 0:
        info[3] = 0.0
        info[4] = 0.0
        info[5] = 1.0
    else:
        ok = planar_constraint_residual(q, v, T0, T1, JT, JI, FT, FP, KS, fr, si, info[3:5])
        info[5] = 1.0 if ok else 0.0
    if si[I_HUMAN] != 0:
        if si[I_M] == 0:
            _kpl.forward(JT, JI, q, v, KS)  # else the residual's, at the same (q, v)
        _interaction_here(v, Hh[hrow], Hh[hrow + 1], JT, JI, FT, FP, KS, fr, W, si, F27)
        finite = 0.0
        for i in range(9):
            finite += Hh[hrow + 1, i] * 0.0 + F27[i] * 0.0
        if finite != 0.0:
            info[5] = info[5] + 2.0  # flag: the next wrench is not finite
    else:
        for i in range(27):
            F27[i] = 0.0
    return OK, -1


@kernel
def planar_rk4_sampled(x, u, t, dt, Hh, HP, HV, inv_spacing, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0):
    """:func:`planar_rk4` with the human at t, t + dt/2, t + dt from its grid into Hh rows 0..5
    (:func:`human_sample`). Returns (HUMAN_OUT_OF_RANGE, -1) outside it."""
    ok = human_sample(HP, HV, inv_spacing, t, Hh[0], Hh[1])
    ok = ok and human_sample(HP, HV, inv_spacing, t + 0.5 * dt, Hh[2], Hh[3])
    if not (ok and human_sample(HP, HV, inv_spacing, t + dt, Hh[4], Hh[5])):
        return HUMAN_OUT_OF_RANGE, -1
    return planar_rk4(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0)
