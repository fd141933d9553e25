"""Kernels of C2's per-sample arithmetic (:class:`exo_pin.control.arc.AdaptiveRobustLowLevel`).

``arc_before_allocation``: cylinder geometry, the observer step and the virtual torque
(Eqs. 39, 41-42). ``arc_after_allocation``: the desired flow and the valve voltage
(Eqs. 43, 45). The cylinder formulas are :mod:`exo_pin._kernels.hydraulics`' (the same as the
plant's). The reference is the numpy transcription in ``control/arc.py`` (``fast=False``).
"""

from __future__ import annotations

import math

import numpy as np

from ..hydraulics.parameters import COL_BETA, COL_P_RETURN, COL_P_SUPPLY, COL_U_LIMIT, ROW_SCALARS
from . import hydraulics as _kh
from . import planar as _kpl
from . import reduction as _kred
from .allocation import ratio_rows, solve_stacked
from .jit import kernel
from .linalg import lapack_solve


@kernel(refcounts=True)
def arc_before_allocation(
    M, C, G, B, J_hm, S, q_ind, qj, P1, P2, F, q_d, v_d, a_d, y, w, v_true, use_true, delta3,
    K2, K3, L1, L2, dt, hp,
):  # fmt: skip
    """Observer update (y, w in place) and tau_d. Returns (tau_d, z3, v_ind, v_full, h, P_L, V1, V2).

    hp: the packed hydraulic parameters (HydraulicParameters.packed).
    """
    k = q_ind.shape[0]
    nv = S.shape[0]
    h = np.empty(6)
    P_L = np.empty(6)
    V1 = np.empty(6)
    V2 = np.empty(6)
    tau_P = np.empty(6)
    for j in range(6):
        x_L, h[j] = _kh.length_and_arm(hp, j, qj[j])
        V1[j], V2[j] = _kh.chamber_volumes(hp, j, x_L)
        P_L[j] = _kh.load_force(hp, j, P1[j], P2[j])
        tau_P[j] = h[j] * P_L[j]
    # friction in reduced coordinates: Fr = S_j^T diag(b_v h^2) S_j
    Fr = np.zeros((k, k))
    _kh.reduced_friction(hp, h, S, Fr)
    JF = np.zeros(k)
    for a in range(k):
        acc = 0.0
        for r in range(J_hm.shape[0]):
            acc += J_hm[r, a] * F[r]
        JF[a] = acc
    # observer: w' = M^-1 (B h P_L + J^T F - C w - G - Fr w) + L2 e, y' = w + L1 e
    drive = np.empty(k)
    for a in range(k):
        acc = JF[a] - G[a]
        for j in range(6):
            acc += B[a, j] * tau_P[j]
        for b in range(k):
            acc -= (C[a, b] + Fr[a, b]) * w[b]
        drive[a] = acc
    accel = lapack_solve(M, drive)  # np.linalg.solve's LAPACK call, bit for bit
    for a in range(k):
        e = q_ind[a] - y[a]
        y[a] += dt * (w[a] + L1 * e)
        w[a] += dt * (accel[a] + L2 * e)
    v_ind = v_true.copy() if use_true else w.copy()
    v_full = np.zeros(nv)
    for i in range(nv):
        acc = 0.0
        for a in range(k):
            acc += S[i, a] * v_ind[a]
        v_full[i] = acc
    # Eq. 39
    v_r = np.empty(k)
    a_r = np.empty(k)
    z3 = np.empty(k)
    for a in range(k):
        z2 = q_ind[a] - q_d[a]
        v_r[a] = v_d[a] - K2 * z2
        a_r[a] = a_d[a] - K2 * (v_ind[a] - v_d[a])
        z3[a] = v_ind[a] - v_r[a]
    tau_d = np.empty(k)
    for a in range(k):
        acc = G[a] - delta3[a] - JF[a] - K3 * z3[a]
        for b in range(k):
            acc += M[a, b] * a_r[b] + (C[a, b] + Fr[a, b]) * v_r[b]
        tau_d[a] = acc
    return tau_d, z3, v_ind, v_full, h, P_L, V1, V2


@kernel(refcounts=True)
def arc_after_allocation(
    P_Ld, P_Ld_prev, have_prev, P_L, z3, B, h, V1, V2, v_full, P1, P2, delta4, K4, dt, hp,
):  # fmt: skip
    """Eqs. 43 and 45: valve voltages u (6,). hp: the packed hydraulic parameters."""
    k = z3.shape[0]
    u = np.empty(6)
    Ps = hp[ROW_SCALARS, COL_P_SUPPLY]
    Pr = hp[ROW_SCALARS, COL_P_RETURN]
    beta = hp[ROW_SCALARS, COL_BETA]
    limit = hp[ROW_SCALARS, COL_U_LIMIT]
    for j in range(6):
        z4 = P_L[j] - P_Ld[j]
        Pdot = (P_Ld[j] - P_Ld_prev[j]) / dt if have_prev else 0.0
        Bz3 = 0.0
        for a in range(k):
            Bz3 += B[a, j] * z3[a]
        q_v = _kh.lumped_displacement(hp, j, V1[j], V2[j], h[j])  # Eq. 35
        leak = _kh.lumped_null_leakage(hp, j, V1[j], V2[j], P1[j], P2[j])  # the valve's null leakage
        Q = (Pdot + beta * q_v * v_full[3 + j] - delta4[j] - leak - h[j] * Bz3 - K4 * z4) / beta  # Eq. 43
        dP1, dP2 = _kh.pressure_drops(Q >= 0.0, P1[j], P2[j], Ps, Pr)  # Eq. 27
        K_q = _kh.lumped_flow_gain(hp, j, V1[j], V2[j], dP1, dP2)  # Eq. 35
        uj = Q / max(K_q, 1e-12)  # Eq. 45
        u[j] = min(max(uj, -limit), limit)
    return u


# ----------------------------------------------------------------------------- one fused tick
# Integer layout of C2's fused tick (``pi``): mode, n_contacts, n_interaction, m, k, the five
# double-support geometry frames (back, l_sole, r_sole, left ankle, right ankle), then the
# contact ids, interaction ids, flat_rows (m), dep (m), ind (k).
MODE_SQUARE, MODE_RATIO = 0, 1
P_MODE, P_NC, P_NH, P_M, P_K, P_GEO = 0, 1, 2, 3, 4, 5
P_IDS = P_GEO + 5
# Float layout (``pf``): K2, K3, K4, L1, L2, dt, J_dep condition limit, allocation condition
# limit, even-split distance.
F_K2, F_K3, F_K4, F_L1, F_L2, F_DT, F_COND_DEP, F_COND_ALLOC, F_EVEN = range(9)
# Status codes of c2_tick.
TICK_OK, TICK_SINGULAR_DEP, TICK_SINGULAR_LEFT, TICK_SINGULAR_RIGHT, TICK_SINGULAR_ALLOC = range(5)


@kernel
def _project(theta, gains, term, lower, upper, dt):
    """ProjectedEstimate.update: theta += dt Proj(gains term), clipped into the bounds."""
    for i in range(theta.shape[0]):
        theta[i] += (gains[i] * term[i]) * dt
        if theta[i] < lower[i]:
            theta[i] = lower[i]
        if theta[i] > upper[i]:
            theta[i] = upper[i]


@kernel(refcounts=True)
def _double_support_rows(JI, FT, FP, KS, geo, nv, even):
    """The ratio rows R (3, 6) of Eq. 40 from the kinematic state (as
    exo_pin.control.allocation.double_support_ratio_rows); (R, cond_L, cond_R)."""
    Jb = np.empty((3, nv))
    Jl = np.empty((3, nv))
    Jr = np.empty((3, nv))
    pose = np.empty(5)
    _kpl.frame_jacobian(JI, FT, FP, KS, geo[0], Jb)
    _kpl.frame_jacobian(JI, FT, FP, KS, geo[1], Jl)
    _kpl.frame_jacobian(JI, FT, FP, KS, geo[2], Jr)
    _kpl.frame_pose(FT, FP, KS, geo[0], pose)
    bx = pose[0]
    by = pose[1]
    J_L = np.empty((3, 3))
    J_R = np.empty((3, 3))
    for side in range(2):
        Js = Jl if side == 0 else Jr
        J = J_L if side == 0 else J_R
        _kpl.frame_pose(FT, FP, KS, geo[1 + side], pose)
        rx = bx - pose[0]
        ry = by - pose[1]
        first = 3 if side == 0 else 6
        for j in range(3):  # v_rel = v_b - v_s - w_s x (p_b - p_s), w_rel = w_b - w_s
            c = first + j
            w_s = Js[2, c]
            J[0, j] = Jb[0, c] - Js[0, c] + ry * w_s
            J[1, j] = Jb[1, c] - Js[1, c] - rx * w_s
            J[2, j] = Jb[2, c] - w_s
    _kpl.frame_pose(FT, FP, KS, geo[3], pose)
    x_TL = abs(bx - pose[0])
    _kpl.frame_pose(FT, FP, KS, geo[4], pose)
    x_TR = abs(bx - pose[0])
    total = x_TL + x_TR
    if total > even:
        w_L = x_TL / total
        w_R = x_TR / total
    else:
        w_L = 0.5
        w_R = 0.5
    return ratio_rows(J_L, J_R, w_L, w_R)  # Eq. 40, division-free


@kernel(refcounts=True)
def c2_tick(
    JT, JI, FT, FP, KS, pi, pf, B_a, hp, J6, Jd6, H6, q, v_hat, P1, P2, F, q_d, v_d, a_d, y, w,
    v_true, use_true, th3, g3, lo3, up3, th4, g4, lo4, up4, P_prev, have_prev, out,
):  # fmt: skip
    """One C2 sample (Eqs. 39-45) in one call: the phase's reduced model on the planar kernel
    (exo_pin._kernels.reduction.reduce_phase_planar), the observer and tau_d
    (:func:`arc_before_allocation`), the allocation (square, or the ratio rule of Eq. 40 with
    the double-support geometry from the same kinematics), the projected updates of Delta3
    and Delta4, and the valve voltages (:func:`arc_after_allocation`).

    y, w (k,), th3 (k,), th4 (6,) are updated in place; out (22 + k) receives u (6), the full
    velocity estimate (9), P_Ld (6), tau_d (k) and |tau_d| (1); P_prev (6) is the previous
    P_Ld (used when have_prev). hp is the packed hydraulics (HydraulicParameters.packed).
    Returns TICK_OK, or a TICK_SINGULAR_* status (nothing updated for TICK_SINGULAR_DEP; the
    observer and Delta3 are, as on the reference path, for the allocation failures).
    """
    mode = pi[P_MODE]
    nc = pi[P_NC]
    nh = pi[P_NH]
    m = pi[P_M]
    k = pi[P_K]
    o = P_IDS
    cids = pi[o : o + nc]
    hids = pi[o + nc : o + nc + nh]
    flat_rows = pi[o + nc + nh : o + nc + nh + m]
    dep = pi[o + nc + nh + m : o + nc + nh + 2 * m]
    ind = pi[o + nc + nh + 2 * m : o + nc + nh + 2 * m + k]
    nv = q.shape[0]
    planar = np.array([0, 1, 5])
    M_r, C_r, G_r, B_r, J_hm, S, _Sdot, ok = _kred.reduce_phase_planar(
        JT,
        JI,
        FT,
        FP,
        KS,
        q,
        v_hat,
        cids,
        hids,
        B_a,
        flat_rows,
        dep,
        ind,
        planar,
        pf[F_COND_DEP],
        J6,
        Jd6,
        H6,
    )
    if not ok:
        return TICK_SINGULAR_DEP
    q_ind = np.empty(k)
    qd = np.empty(k)
    vd = np.empty(k)
    ad = np.empty(k)
    vt = np.empty(k)
    for a in range(k):
        q_ind[a] = q[ind[a]]
        qd[a] = q_d[ind[a]]
        vd[a] = v_d[ind[a]]
        ad[a] = a_d[ind[a]]
        vt[a] = v_true[ind[a]] if use_true else 0.0
    dt = pf[F_DT]
    tau_d, z3, _v_ind, v_full, h, P_L, V1, V2 = arc_before_allocation(
        M_r, C_r, G_r, B_r, J_hm, S, q_ind, q[nv - 6 :], P1, P2, F, qd, vd, ad, y, w, vt, use_true,
        th3, pf[F_K2], pf[F_K3], pf[F_L1], pf[F_L2], dt, hp,
    )  # fmt: skip
    _project(th3, g3, z3, lo3, up3, dt)
    for a in range(k):
        out[21 + a] = tau_d[a]
    acc = 0.0
    for a in range(k):
        acc += tau_d[a] * tau_d[a]
    out[21 + k] = math.sqrt(acc)
    # Eq. 40: allocation
    if mode == MODE_RATIO:
        R, cond_L, cond_R = _double_support_rows(JI, FT, FP, KS, pi[P_GEO : P_GEO + 5], nv, pf[F_EVEN])
        if not cond_L <= pf[F_COND_ALLOC]:
            return TICK_SINGULAR_LEFT
        if not cond_R <= pf[F_COND_ALLOC]:
            return TICK_SINGULAR_RIGHT
    else:
        R = np.zeros((0, 6))
    P_Ld, cond = solve_stacked(B_r, R, h, tau_d)
    if not cond <= pf[F_COND_ALLOC]:
        return TICK_SINGULAR_ALLOC
    delta4 = th4.copy()
    z4 = np.empty(6)
    for j in range(6):
        z4[j] = P_L[j] - P_Ld[j]
    _project(th4, g4, z4, lo4, up4, dt)
    u = arc_after_allocation(
        P_Ld, P_prev if have_prev else P_Ld, have_prev, P_L, z3, B_r, h, V1, V2, v_full, P1, P2, delta4,
        pf[F_K4], dt, hp,
    )  # fmt: skip
    for j in range(6):
        out[j] = u[j]
        out[15 + j] = P_Ld[j]
    for i in range(nv):
        out[6 + i] = v_full[i]
    return TICK_OK
