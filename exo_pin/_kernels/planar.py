"""A compiled planar rigid-body kernel: kinematics and dynamics of a sagittal tree.

For a model whose joints are all planar about +z (1-DoF prismatic joints along an in-plane
axis and revolute joints about z, every joint and frame placement a rotation about z, gravity
in the plane), the whole of what the simulator and the controllers ask of Pinocchio reduces to
2-D arithmetic that a compiled loop does in about a microsecond:

- forward kinematics: each joint's world pose, angular rate ``w``, origin velocity and
  classical origin acceleration at zero joint acceleration (:func:`forward`);
- frames: pose, planar Jacobian (rows vx, vy, wz of Pinocchio's LOCAL_WORLD_ALIGNED frame
  Jacobian), its time derivative, and the classical drift ``J' v`` (:func:`frame_pose`,
  :func:`frame_jacobian`, :func:`frame_jacobian_dot`, :func:`frame_drift`);
- dynamics (:func:`mass_matrix`, :func:`bias_terms`, :func:`coriolis_matrix`): with ``J_c,b`` the (2, nv) Jacobian of
  body b's centre of mass and ``J_w`` its angular row (1 in revolute columns),

      M = sum_b m_b J_c,b^T J_c,b + I_zz,b J_w,b^T J_w,b          (Eq. 2, M; computed
                                                                   by composite bodies)
      G = -sum_b m_b J_c,b^T g                                    (Eq. 2, G)
      nle = sum_b m_b J_c,b^T (a_c,b - g)                         (RNEA at q'' = 0)
      C = sum_b m_b J_c,b^T J_c,b'                                (Christoffel-consistent)

  so ``C v + G = nle`` and ``M' = C + C^T`` (``M' - 2C`` skew). In the plane the rotational
  inertia adds nothing to ``C``: ``J_w`` is constant and ``w x (I w)`` has no z part.

The tree is the arrays of :class:`exo_pin.model.PlanarTree` (built once per model by
:func:`exo_pin.model.planar_tree`): ``JT`` (nj, 12) float per joint
``[tx, ty, tz, theta, ax, ay, m, cx, cy, Izz, cos theta, sin theta]`` (placement in the parent
joint frame, in-plane prismatic axis in the joint frame, body mass, centre of mass in the joint
frame, rotational inertia about the centre of mass), row 0 (the universe) holding gravity
``(gx, gy)`` in columns 0, 1; ``JI`` (nj, 3) int ``[parent, kind, idx_v]`` (kind FIXED,
PRISMATIC, REVOLUTE); ``FT`` (nf, 6) float frame placements
``[tx, ty, tz, theta, cos theta, sin theta]`` in their parent joint frames;
``FP`` (nf,) int the frames' parent joints. The kinematic state ``KS`` (nj, 12) holds per
joint the columns named below (``C_COS`` ...).

The reference is Pinocchio (``crba``, ``nonLinearEffects``, ``computeCoriolisMatrix``,
``getFrameJacobian``, ``getFrameJacobianTimeVariation``, ``getFrameClassicalAcceleration``,
``oMf``); tests/test_planar_kernel.py holds them together to ~1e-12.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jit import kernel

# Joint kinds (JI column 1).
FIXED, PRISMATIC, REVOLUTE = 0, 1, 2
# JT columns (T_COS, T_SIN: the placement rotation's R00, R10, i.e. cos and sin of T_TH).
T_X, T_Y, T_Z, T_TH, AX_X, AX_Y, MASS, COM_X, COM_Y, IZZ, T_COS, T_SIN = range(12)
JT_COLUMNS = 12
# FT columns: translation, angle, its cos and sin (R00, R10).
F_X, F_Y, F_Z, F_TH, F_COS, F_SIN = range(6)
FT_COLUMNS = 6
# JI columns.
PARENT, KIND, IDX_V = range(3)
# KS columns: world rotation (cos, sin), origin (x, y, z), angular rate, origin velocity,
# classical origin acceleration at zero q'', prismatic axis in the world.
C_COS, C_SIN, C_PX, C_PY, C_PZ, C_W, C_VX, C_VY, C_AX, C_AY, C_EX, C_EY = range(12)
KS_COLUMNS = 12


@kernel
def forward(JT, JI, q, v, KS):
    """Forward kinematics with velocities (and drifts at q'' = 0) of every joint into KS (nj, 12).

    q, v: (nv,) [m or rad, m/s or rad/s]. Velocity columns are zero when v is.
    """
    nj = JT.shape[0]
    for c in range(KS_COLUMNS):
        KS[0, c] = 0.0
    KS[0, C_COS] = 1.0
    for i in range(1, nj):
        lam = JI[i, PARENT]
        cl = KS[lam, C_COS]
        sl = KS[lam, C_SIN]
        wl = KS[lam, C_W]
        tx = JT[i, T_X]
        ty = JT[i, T_Y]
        rx = cl * tx - sl * ty  # R_lambda t (world)
        ry = sl * tx + cl * ty
        ct = JT[i, T_COS]
        st = JT[i, T_SIN]
        c = cl * ct - sl * st  # R_lambda Rz(theta)
        s = sl * ct + cl * st
        kind = JI[i, KIND]
        ex = 0.0
        ey = 0.0
        w = wl
        vx_rel = 0.0
        vy_rel = 0.0
        ax_cor = 0.0
        ay_cor = 0.0
        if kind == PRISMATIC:
            k = JI[i, IDX_V]
            ex = c * JT[i, AX_X] - s * JT[i, AX_Y]
            ey = s * JT[i, AX_X] + c * JT[i, AX_Y]
            rx += ex * q[k]
            ry += ey * q[k]
            vx_rel = ex * v[k]
            vy_rel = ey * v[k]
            ax_cor = -2.0 * wl * vy_rel  # 2 w x (e q')
            ay_cor = 2.0 * wl * vx_rel
        elif kind == REVOLUTE:
            k = JI[i, IDX_V]
            cq = math.cos(q[k])
            sq = math.sin(q[k])
            c, s = c * cq - s * sq, s * cq + c * sq
            w = wl + v[k]
        KS[i, C_COS] = c
        KS[i, C_SIN] = s
        KS[i, C_PX] = KS[lam, C_PX] + rx
        KS[i, C_PY] = KS[lam, C_PY] + ry
        KS[i, C_PZ] = KS[lam, C_PZ] + JT[i, T_Z]
        KS[i, C_W] = w
        KS[i, C_VX] = KS[lam, C_VX] - wl * ry + vx_rel  # v + w x r
        KS[i, C_VY] = KS[lam, C_VY] + wl * rx + vy_rel
        w2 = wl * wl
        KS[i, C_AX] = KS[lam, C_AX] - w2 * rx + ax_cor  # a - w^2 r (+ Coriolis)
        KS[i, C_AY] = KS[lam, C_AY] - w2 * ry + ay_cor
        KS[i, C_EX] = ex
        KS[i, C_EY] = ey


@kernel
def frame_pose(FT, FP, KS, f, out):
    """World pose of frame f into out (5,): x, y, z [m], cos, sin of its angle."""
    i = FP[f]
    c = KS[i, C_COS]
    s = KS[i, C_SIN]
    tx = FT[f, 0]
    ty = FT[f, 1]
    out[0] = KS[i, C_PX] + c * tx - s * ty
    out[1] = KS[i, C_PY] + s * tx + c * ty
    out[2] = KS[i, C_PZ] + FT[f, 2]
    if FT[f, F_TH] == 0.0:
        out[3] = c
        out[4] = s
    else:
        ct = FT[f, F_COS]
        st = FT[f, F_SIN]
        out[3] = c * ct - s * st
        out[4] = s * ct + c * st


@kernel
def _point(FT, FP, KS, f):
    i = FP[f]
    c = KS[i, C_COS]
    s = KS[i, C_SIN]
    tx = FT[f, 0]
    ty = FT[f, 1]
    return KS[i, C_PX] + c * tx - s * ty, KS[i, C_PY] + s * tx + c * ty


@kernel
def point_jacobian(JI, KS, i, px, py, Jp):
    """Planar Jacobian (vx, vy, wz) of the world point (px, py) carried by joint i into Jp (3, nv)."""
    nv = Jp.shape[1]
    for r in range(3):
        for k in range(nv):
            Jp[r, k] = 0.0
    j = i
    while j > 0:
        kind = JI[j, KIND]
        k = JI[j, IDX_V]
        if kind == REVOLUTE:
            Jp[0, k] = -(py - KS[j, C_PY])
            Jp[1, k] = px - KS[j, C_PX]
            Jp[2, k] = 1.0
        elif kind == PRISMATIC:
            Jp[0, k] = KS[j, C_EX]
            Jp[1, k] = KS[j, C_EY]
        j = JI[j, PARENT]


@kernel
def frame_jacobian(JI, FT, FP, KS, f, Jp):
    """Planar Jacobian of frame f (rows 0, 1, 5 of the LWA frame Jacobian) into Jp (3, nv)."""
    px, py = _point(FT, FP, KS, f)
    point_jacobian(JI, KS, FP[f], px, py, Jp)


@kernel
def _point_velocity(KS, i, px, py):
    w = KS[i, C_W]
    return KS[i, C_VX] - w * (py - KS[i, C_PY]), KS[i, C_VY] + w * (px - KS[i, C_PX])


@kernel
def frame_jacobian_dot(JI, FT, FP, KS, f, Jd):
    """Time derivative of frame f's planar LWA Jacobian along v into Jd (3, nv)."""
    nv = Jd.shape[1]
    for r in range(3):
        for k in range(nv):
            Jd[r, k] = 0.0
    i = FP[f]
    px, py = _point(FT, FP, KS, f)
    vx, vy = _point_velocity(KS, i, px, py)
    j = i
    while j > 0:
        kind = JI[j, KIND]
        k = JI[j, IDX_V]
        if kind == REVOLUTE:
            Jd[0, k] = -(vy - KS[j, C_VY])
            Jd[1, k] = vx - KS[j, C_VX]
        elif kind == PRISMATIC:
            wl = KS[JI[j, PARENT], C_W]
            Jd[0, k] = -wl * KS[j, C_EY]
            Jd[1, k] = wl * KS[j, C_EX]
        j = JI[j, PARENT]


@kernel
def frame_drift(FT, FP, KS, f, out):
    """Classical drift J' v of frame f (vx', vy', wz' at q'' = 0) into out (3,)."""
    i = FP[f]
    px, py = _point(FT, FP, KS, f)
    w = KS[i, C_W]
    w2 = w * w
    out[0] = KS[i, C_AX] - w2 * (px - KS[i, C_PX])
    out[1] = KS[i, C_AY] - w2 * (py - KS[i, C_PY])
    out[2] = 0.0


@kernel
def _com(JT, KS, i):
    c = KS[i, C_COS]
    s = KS[i, C_SIN]
    cx = JT[i, COM_X]
    cy = JT[i, COM_Y]
    return KS[i, C_PX] + c * cx - s * cy, KS[i, C_PY] + s * cx + c * cy


@kernel
def _motion(JI, KS, j, ox, oy):
    """Motion subspace (vx, vy, w) of joint j about the point (ox, oy): the velocity of the
    body point at o and the angular rate per unit joint rate."""
    if JI[j, KIND] == REVOLUTE:
        return KS[j, C_PY] - oy, -(KS[j, C_PX] - ox), 1.0
    return KS[j, C_EX], KS[j, C_EY], 0.0


@kernel
def mass_matrix(JT, JI, KS, M, work):
    """Joint-space inertia M (nv, nv), both triangles (Eq. 2), by the composite-rigid-body
    algorithm in the plane: with each subtree's composite inertia I_c about a point o (the
    first joint's origin) in (vx, vy, w) coordinates, ``M[i, j] = S_i^T I_c,j S_j`` for i an
    ancestor of j (or j itself). work: scratch, shape (nj, 6)."""
    nv = M.shape[0]
    nj = JT.shape[0]
    for a in range(nv):
        for b in range(nv):
            M[a, b] = 0.0
    ox = KS[1, C_PX] if nj > 1 else 0.0
    oy = KS[1, C_PY] if nj > 1 else 0.0
    # composite (m, m cx, m cy, I_o) per joint, cx, cy relative to o
    comp = work
    for i in range(nj):
        for c in range(4):
            comp[i, c] = 0.0
    for i in range(nj - 1, 0, -1):
        m = JT[i, MASS]
        if m != 0.0 or JT[i, IZZ] != 0.0:
            px, py = _com(JT, KS, i)
            rx = px - ox
            ry = py - oy
            comp[i, 0] += m
            comp[i, 1] += m * rx
            comp[i, 2] += m * ry
            comp[i, 3] += JT[i, IZZ] + m * (rx * rx + ry * ry)
        lam = JI[i, PARENT]
        if lam > 0:
            for c in range(4):
                comp[lam, c] += comp[i, c]
    for j in range(1, nj):
        if JI[j, KIND] == FIXED:
            continue
        sx, sy, sw = _motion(JI, KS, j, ox, oy)
        m = comp[j, 0]
        hx = comp[j, 1]
        hy = comp[j, 2]
        # F = I_c S with I_c = [[m, 0, -hy], [0, m, hx], [-hy, hx, I_o]]
        fx = m * sx - hy * sw
        fy = m * sy + hx * sw
        fw = -hy * sx + hx * sy + comp[j, 3] * sw
        cj = JI[j, IDX_V]
        i = j
        while i > 0:
            if JI[i, KIND] != FIXED:
                ax, ay, aw = _motion(JI, KS, i, ox, oy)
                val = ax * fx + ay * fy + aw * fw
                ci = JI[i, IDX_V]
                M[ci, cj] = val
                M[cj, ci] = val
            i = JI[i, PARENT]


@kernel
def bias_terms(JT, JI, KS, nle, G, work):
    """Nonlinear effects nle = C v + G (RNEA at q'' = 0) and gravity G (nv,), in O(nj): each
    body's force ``m (a_c - g)`` (resp. ``-m g``) at its centre of mass, summed over subtrees
    as a force and a moment about the world origin, projected on each joint's axis.
    work: scratch, shape (nj, 6)."""
    nv = nle.shape[0]
    nj = JT.shape[0]
    gx = JT[0, 0]
    gy = JT[0, 1]
    acc = work  # (Fx, Fy, Nz) of m (a_c - g) and of -m g per subtree
    for i in range(nj):
        for c in range(6):
            acc[i, c] = 0.0
    for i in range(nj - 1, 0, -1):
        m = JT[i, MASS]
        if m != 0.0:
            px, py = _com(JT, KS, i)
            w = KS[i, C_W]
            w2 = w * w
            fx = m * (KS[i, C_AX] - w2 * (px - KS[i, C_PX]) - gx)  # m (a_c - g)
            fy = m * (KS[i, C_AY] - w2 * (py - KS[i, C_PY]) - gy)
            acc[i, 0] += fx
            acc[i, 1] += fy
            acc[i, 2] += px * fy - py * fx
            gfx = -m * gx
            gfy = -m * gy
            acc[i, 3] += gfx
            acc[i, 4] += gfy
            acc[i, 5] += px * gfy - py * gfx
        lam = JI[i, PARENT]
        if lam > 0:
            for c in range(6):
                acc[lam, c] += acc[i, c]
    for a in range(nv):
        nle[a] = 0.0
        G[a] = 0.0
    for j in range(1, nj):
        kind = JI[j, KIND]
        k = JI[j, IDX_V]
        if kind == REVOLUTE:  # moment about the joint origin
            x = KS[j, C_PX]
            y = KS[j, C_PY]
            nle[k] = acc[j, 2] - (x * acc[j, 1] - y * acc[j, 0])
            G[k] = acc[j, 5] - (x * acc[j, 4] - y * acc[j, 3])
        elif kind == PRISMATIC:
            ex = KS[j, C_EX]
            ey = KS[j, C_EY]
            nle[k] = ex * acc[j, 0] + ey * acc[j, 1]
            G[k] = ex * acc[j, 3] + ey * acc[j, 4]


@kernel(refcounts=True)
def coriolis_matrix(JT, JI, KS, C):
    """The Christoffel-consistent Coriolis matrix ``C = sum_b m_b J_c,b^T J_c,b'`` (nv, nv)
    (``C v = nle - G``, ``M' = C + C^T``). KS from :func:`forward` at (q, v)."""
    nv = C.shape[0]
    for a in range(nv):
        for b in range(nv):
            C[a, b] = 0.0
    nj = JT.shape[0]
    cols = np.empty(nv, dtype=np.int64)
    jx = np.empty(nv)
    jy = np.empty(nv)
    dx = np.empty(nv)
    dy = np.empty(nv)
    for i in range(1, nj):
        m = JT[i, MASS]
        if m == 0.0:
            continue
        px, py = _com(JT, KS, i)
        w = KS[i, C_W]
        cvx = KS[i, C_VX] - w * (py - KS[i, C_PY])  # centre-of-mass velocity
        cvy = KS[i, C_VY] + w * (px - KS[i, C_PX])
        n = 0
        j = i
        while j > 0:
            kind = JI[j, KIND]
            if kind == REVOLUTE:
                cols[n] = JI[j, IDX_V]
                jx[n] = -(py - KS[j, C_PY])
                jy[n] = px - KS[j, C_PX]
                dx[n] = -(cvy - KS[j, C_VY])
                dy[n] = cvx - KS[j, C_VX]
                n += 1
            elif kind == PRISMATIC:
                cols[n] = JI[j, IDX_V]
                jx[n] = KS[j, C_EX]
                jy[n] = KS[j, C_EY]
                wl = KS[JI[j, PARENT], C_W]
                dx[n] = -wl * KS[j, C_EY]
                dy[n] = wl * KS[j, C_EX]
                n += 1
            j = JI[j, PARENT]
        for a in range(n):
            ca = cols[a]
            for b in range(n):
                C[ca, cols[b]] += m * (jx[a] * dx[b] + jy[a] * dy[b])


# ----------------------------------------------------------------------------- composites
@kernel(refcounts=True)
def spatial_rows(JI, FT, FP, KS, f, J6, Jd6, with_dot):
    """Frame f's 6 x nv LWA Jacobian (and its time variation) as Pinocchio lays them out:
    rows vx, vy, wz from the planar kernel, rows vz, wx, wy zero (planar motion)."""
    Jp = np.empty((3, J6.shape[1]))
    frame_jacobian(JI, FT, FP, KS, f, Jp)
    _spatial_layout(Jp, J6)
    if with_dot:
        frame_jacobian_dot(JI, FT, FP, KS, f, Jp)
        _spatial_layout(Jp, Jd6)


@njit(cache=True, nogil=True, inline="always")
def _spatial_layout(Jp, J6):
    """The planar rows Jp (3, nv) = (vx, vy, wz) into J6 (6, nv) at rows 0, 1, 5; rows 2..4 zero."""
    for k in range(J6.shape[1]):
        J6[0, k] = Jp[0, k]
        J6[1, k] = Jp[1, k]
        J6[2, k] = 0.0
        J6[3, k] = 0.0
        J6[4, k] = 0.0
        J6[5, k] = Jp[2, k]
