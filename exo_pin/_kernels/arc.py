"""Kernels of C2's per-sample arithmetic (:class:`exo_pin.control.arc.AdaptiveRobustLowLevel`).

``arc_before_allocation``: cylinder geometry, the observer step and the virtual torque
(Eqs. 39, 41-42). ``arc_after_allocation``: the desired flow and the valve voltage
(Eqs. 43, 45). The reference is the numpy transcription in ``arc.py`` (``fast=False``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def arc_before_allocation(
    M, C, G, B, J_hm, S, q_ind, qj, P1, P2, F, q_d, v_d, a_d, y, w, v_true, use_true, delta3,
    K2, K3, L1, L2, dt, ab2, two_ab, sab, phi0, sign, retracted, stroke, V01, V02, A1, A2, b_v,
):  # fmt: skip
    """Observer update (y, w in place) and tau_d. Returns (tau_d, z3, v_ind, v_full, h, P_L, V1, V2)."""
    k = q_ind.shape[0]
    nv = S.shape[0]
    h = np.empty(6)
    P_L = np.empty(6)
    V1 = np.empty(6)
    V2 = np.empty(6)
    tau_P = np.empty(6)
    for j in range(6):
        phi = phi0[j] + sign[j] * qj[j]
        x_L = math.sqrt(ab2[j] - two_ab[j] * math.cos(phi))
        h[j] = sab[j] * math.sin(phi) / x_L
        yj = x_L - retracted[j]
        V1[j] = V01[j] + A1[j] * yj
        V2[j] = V02[j] + A2[j] * (stroke[j] - yj)
        P_L[j] = A1[j] * P1[j] - A2[j] * P2[j]
        tau_P[j] = h[j] * P_L[j]
    # friction in reduced coordinates: Fr = S_j^T diag(b_v h^2) S_j
    Fr = np.zeros((k, k))
    for a in range(k):
        for b in range(k):
            acc = 0.0
            for j in range(6):
                acc += S[3 + j, a] * b_v[j] * h[j] * h[j] * S[3 + j, b]
            Fr[a, b] = acc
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
    accel = np.linalg.solve(M, drive)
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


@njit(cache=True)
def arc_after_allocation(
    P_Ld, P_Ld_prev, have_prev, P_L, z3, B, h, V1, V2, v_full, P1, P2, delta4,
    K4, dt, A1, A2, k_q, Ps, Pr, beta, limit,
):  # fmt: skip
    """Eqs. 43 and 45: valve voltages u (6,)."""
    k = z3.shape[0]
    u = np.empty(6)
    for j in range(6):
        z4 = P_L[j] - P_Ld[j]
        Pdot = (P_Ld[j] - P_Ld_prev[j]) / dt if have_prev else 0.0
        Bz3 = 0.0
        for a in range(k):
            Bz3 += B[a, j] * z3[a]
        q_v = (A1[j] * A1[j] / V1[j] + A2[j] * A2[j] / V2[j]) * h[j]
        Q = (Pdot + beta * q_v * v_full[3 + j] - delta4[j] - h[j] * Bz3 - K4 * z4) / beta  # Eq. 43
        if Q >= 0.0:
            dP1 = Ps - P1[j]
            dP2 = P2[j] - Pr
        else:
            dP1 = P1[j] - Pr
            dP2 = Ps - P2[j]
        K_q = k_q[j] * (A1[j] / V1[j] * math.sqrt(abs(dP1)) + A2[j] / V2[j] * math.sqrt(abs(dP2)))  # Eq. 35
        uj = Q / max(K_q, 1e-12)  # Eq. 45
        u[j] = min(max(uj, -limit), limit)
    return u
