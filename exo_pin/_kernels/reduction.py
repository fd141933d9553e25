"""Kernel of :func:`exo_pin.constrained.reduced_model`: the reduced model from M, C, G and Jacobians.

Plain loops: the matrices are at most about 15 x 15, where a BLAS call costs more than the
arithmetic. The reference is :func:`exo_pin.constrained.reduced_model_reference`.
"""

from __future__ import annotations

import numpy as np

from . import planar as _kpl
from .jit import entry, kernel


@kernel(refcounts=True)
def invert_small(A):
    """Inverse of a small square matrix by Gauss-Jordan with partial pivoting.

    Returns (A^-1, ok); ok is False when a pivot vanishes (singular A).
    """
    n = A.shape[0]
    W = A.copy()
    X = np.eye(n)
    for col in range(n):
        p = col
        best = abs(W[col, col])
        for r in range(col + 1, n):
            if abs(W[r, col]) > best:
                best = abs(W[r, col])
                p = r
        if best == 0.0:
            return X, False
        if p != col:
            for j in range(n):
                W[col, j], W[p, j] = W[p, j], W[col, j]
                X[col, j], X[p, j] = X[p, j], X[col, j]
        inv_pivot = 1.0 / W[col, col]
        for j in range(n):
            W[col, j] *= inv_pivot
            X[col, j] *= inv_pivot
        for r in range(n):
            if r != col:
                f = W[r, col]
                if f != 0.0:
                    for j in range(n):
                        W[r, j] -= f * W[col, j]
                        X[r, j] -= f * X[col, j]
    return X, True


@kernel(refcounts=True)
def _transpose_times(S, X):
    """S^T X, shape (k, n), for S (nv, k) and X (nv, n), each entry summed over rows in order."""
    nv, k = S.shape
    n = X.shape[1]
    out = np.empty((k, n))
    for i in range(k):
        for j in range(n):
            acc = 0.0
            for l in range(nv):
                acc += S[l, i] * X[l, j]
            out[i, j] = acc
    return out


@entry(refcounts=True)
def reduce_phase(M, C, G, B, J6, Jd6, H6, flat_rows, dep, ind, planar, cond_limit):
    """Reduced model of a phase (DESIGN.md section 4).

    Args:
        M, C: (nv, nv). G: (nv,). B: (nv, nu).
        J6, Jd6: (n_contacts, 6, nv) spatial LWA Jacobians of the contacts and their rates.
        H6: (n_interaction, 6, nv) spatial LWA Jacobians of the interaction frames.
        flat_rows: (m,) locked rows into the (n_contacts * 6) stack. dep (m,), ind (k,).
        planar: (3,) rows kept of H6. cond_limit: largest accepted 1-norm condition of J_dep.
    Returns:
        (M_r, C_r, G_r, B_r, J_hm_r, S, Sdot, ok); ok is False when J_dep is singular.
    """
    nv = M.shape[0]
    m = flat_rows.shape[0]
    k = ind.shape[0]
    S = np.zeros((nv, k))
    Sdot = np.zeros((nv, k))
    for j in range(k):
        S[ind[j], j] = 1.0
    ok = True
    if m > 0:
        Jf = J6.reshape(-1, nv)
        Jdf = Jd6.reshape(-1, nv)
        J_dep = np.empty((m, m))
        for i in range(m):
            for j in range(m):
                J_dep[i, j] = Jf[flat_rows[i], dep[j]]
        J_inv, ok = invert_small(J_dep)
        norm_dep = 0.0
        norm_inv = 0.0
        for j in range(m):
            a = 0.0
            b = 0.0
            for i in range(m):
                a += abs(J_dep[i, j])
                b += abs(J_inv[i, j])
            norm_dep = max(norm_dep, a)
            norm_inv = max(norm_inv, b)
        if not (norm_dep * norm_inv < cond_limit):
            ok = False
        # S[dep] = -J_dep^-1 J_ind
        for i in range(m):
            for j in range(k):
                acc = 0.0
                for l in range(m):
                    acc += J_inv[i, l] * Jf[flat_rows[l], ind[j]]
                S[dep[i], j] = -acc
        # S'[dep] = -J_dep^-1 (J_c' S)
        JdS = np.zeros((m, k))
        for i in range(m):
            r = flat_rows[i]
            for j in range(k):
                acc = 0.0
                for l in range(nv):
                    acc += Jdf[r, l] * S[l, j]
                JdS[i, j] = acc
        for i in range(m):
            for j in range(k):
                acc = 0.0
                for l in range(m):
                    acc += J_inv[i, l] * JdS[l, j]
                Sdot[dep[i], j] = -acc
    # MS = M S, W = M S' + C S
    MS = np.zeros((nv, k))
    W = np.zeros((nv, k))
    for i in range(nv):
        for j in range(k):
            a = 0.0
            b = 0.0
            for l in range(nv):
                a += M[i, l] * S[l, j]
                b += M[i, l] * Sdot[l, j] + C[i, l] * S[l, j]
            MS[i, j] = a
            W[i, j] = b
    M_r = _transpose_times(S, MS)  # S^T M S
    C_r = _transpose_times(S, W)  # S^T (M S' + C S)
    B_r = _transpose_times(S, B)  # S^T B_a
    G_r = _transpose_times(S, G.reshape((nv, 1))).reshape(k)  # S^T G
    for i in range(k):  # symmetric to round-off already; make it exact
        for j in range(i + 1, k):
            s = 0.5 * (M_r[i, j] + M_r[j, i])
            M_r[i, j] = s
            M_r[j, i] = s
    nh = H6.shape[0]
    J_hm = np.zeros((3 * nh, k))
    for c in range(nh):
        for i in range(3):
            row = planar[i]
            for j in range(k):
                acc = 0.0
                for l in range(nv):
                    acc += H6[c, row, l] * S[l, j]
                J_hm[3 * c + i, j] = acc
    return M_r, C_r, G_r, B_r, J_hm, S, Sdot, ok


@entry(refcounts=True)
def reduce_phase_planar(
    JT, JI, FT, FP, KS, q, v, contact_ids, hm_ids, B, flat_rows, dep, ind, planar, cond_limit, J6, Jd6, H6
):
    """:func:`reduce_phase` with M, C, G and the Jacobians from the planar kernel
    (exo_pin._kernels.planar) at (q, v): one compiled call for the whole reduced model.

    contact_ids (n_contacts,), hm_ids (n_interaction,): frame ids; J6, Jd6, H6: work arrays
    (filled, as :func:`reduce_phase` takes them). Returns what :func:`reduce_phase` returns.
    """
    nv = q.shape[0]
    _kpl.forward(JT, JI, q, v, KS)
    M = np.empty((nv, nv))
    C = np.empty((nv, nv))
    G = np.empty(nv)
    nle = np.empty(nv)
    work = np.empty((JT.shape[0], 6))
    _kpl.mass_matrix(JT, JI, KS, M, work)
    _kpl.bias_terms(JT, JI, KS, nle, G, work)
    _kpl.coriolis_matrix(JT, JI, KS, C)
    for c in range(contact_ids.shape[0]):
        _kpl.spatial_rows(JI, FT, FP, KS, contact_ids[c], J6[c], Jd6[c], True)
    for c in range(hm_ids.shape[0]):
        _kpl.spatial_rows(JI, FT, FP, KS, hm_ids[c], H6[c], H6[c], False)
    return reduce_phase(M, C, G, B, J6, Jd6, H6, flat_rows, dep, ind, planar, cond_limit)
