"""Kernels of the plant's right-hand side: the fast path of :class:`exo_pin.sim.Plant`.

One RK4 stage of the plant needs, besides a handful of Pinocchio calls, only small
arithmetic: the six cylinders (geometry, chamber volumes, Eq. 27 valve flows with the
signed square root, pressure rates, joint torques with viscous friction), the interface
springs (Eq. 28) and the KKT solve of the phase's forward dynamics. Each is a plain-loop
kernel here; :func:`plant_stage` strings them together and also forms the next RK4 stage
state, so that a stage costs one compiled call (with few arguments: see :func:`pack`).

The references these kernels must match (to round-off; a test holds them to 1e-9):
:func:`exo_pin.hydraulics.pressure_derivatives`, :func:`~exo_pin.hydraulics.joint_torques`,
:func:`~exo_pin.hydraulics.friction_torques`, :func:`~exo_pin.hydraulics.valve_derivatives`,
:func:`exo_pin.interface.exo_interaction_state` with
:func:`~exo_pin.interface.interaction_wrench`, and :func:`exo_pin.constrained.forward_dynamics`.
Operations are written in the references' order, so most results agree bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import planar as _kpl

# Rows of the packed hydraulic parameters, see exo_pin.hydraulics._packed_parameters.
AB2, TWO_AB, SAB, PHI0, SIGN, CAP_AREA, ROD_AREA, V01, V02, XMIN, STROKE, LEAK, VISC, KQ, SCALARS = range(15)
# Columns of the SCALARS row.
P_SUPPLY, P_RETURN, BETA, U_LIMIT, OMEGA_V, ZETA_V = range(6)
N_HYD_ROWS = 15

# Status codes of plant_stage.
OK, NON_FINITE, NOT_PD, SINGULAR = 0, 1, 2, 3

_PI = math.pi
_TWO_PI = 2.0 * math.pi

# ----------------------------------------------------------------------------- packing
# The plant's constant data travel in two arrays (fewer arguments: a compiled call costs
# about 0.1 us per argument). W (float64): hydraulic parameters (15 x 6), actuation B
# (nv x 6), interface gains (2 x 9), then the outputs tau (6), F_hm (9), x_e (9), 3 spare,
# lambda (up to 12). si (int64): valve dynamics, human, damping flags, m, then crow (m),
# cidx (m) and the interaction frames' support columns (3 x nv).
W_HYD = 0
W_B = W_HYD + N_HYD_ROWS * 6
I_VALVE, I_HUMAN, I_DAMPED, I_M, I_ROWS = range(5)
AUX_TAU, AUX_F, AUX_POSE, AUX_LAM = 0, 6, 15, 27
AUX_SIZE = AUX_LAM + 12


def scratch_size(nv: int) -> int:
    """Length of the scratch block after W's aux part (planar_stage's work arrays)."""
    return 8 * nv * nv + 64 * nv + 512


def pack(hp, B, gains, valve_dynamics, human, damped, crow, cidx, support):
    """(W, si, aux) for :func:`plant_stage`; aux is the view of W that receives the outputs."""
    nv = B.shape[0]
    w_gains = W_B + nv * 6
    w_aux = w_gains + 18
    W = np.zeros(w_aux + AUX_SIZE + scratch_size(nv))
    W[W_HYD:W_B] = np.asarray(hp, dtype=float).ravel()
    W[W_B:w_gains] = np.asarray(B, dtype=float).ravel()
    W[w_gains:w_aux] = np.asarray(gains, dtype=float).ravel()
    m = len(crow)
    si = np.concatenate(
        (
            np.array([int(valve_dynamics), int(human), int(damped), m], dtype=np.int64),
            np.asarray(crow, dtype=np.int64),
            np.asarray(cidx, dtype=np.int64),
            np.asarray(support, dtype=np.int64).ravel(),
        )
    )
    return W, si, W[w_aux:]


# ----------------------------------------------------------------------------- hydraulics
@njit(cache=True)
def hydraulic_rhs(hp, q, v, P1, P2, x_v, tau, P1_dot, P2_dot):
    """Cylinder torques and chamber pressure rates of the six joints (Eq. 27, Eq. 30).

    Args:
        hp: packed parameters (15, 6) (``exo_pin.hydraulics._packed_parameters``).
        q, v: joint angles [rad] and rates [rad/s], (6,). P1, P2: chamber pressures [Pa], (6,).
        x_v: valve opening [V], (6,), clipped to the voltage limit here.
    Writes:
        tau (6,): ``(A1 P1 - A2 P2) h - b_v h^2 q'`` [N m]; P1_dot, P2_dot (6,) [Pa/s].
    """
    Ps = hp[SCALARS, P_SUPPLY]
    Pr = hp[SCALARS, P_RETURN]
    beta = hp[SCALARS, BETA]
    lim = hp[SCALARS, U_LIMIT]
    for j in range(6):
        phi = hp[PHI0, j] + hp[SIGN, j] * q[j]
        x_L = math.sqrt(hp[AB2, j] - hp[TWO_AB, j] * math.cos(phi))
        h = hp[SAB, j] * math.sin(phi) / x_L  # moment arm dx_L/dq
        y = x_L - hp[XMIN, j]
        A1 = hp[CAP_AREA, j]
        A2 = hp[ROD_AREA, j]
        V1 = hp[V01, j] + A1 * y
        V2 = hp[V02, j] + A2 * (hp[STROKE, j] - y)
        p1 = P1[j]
        p2 = P2[j]
        qd = v[j]
        tau[j] = (A1 * p1 - A2 * p2) * h + ((-hp[VISC, j] * h) * h) * qd
        xv = x_v[j]  # sat(u); NaN stays NaN as with np.minimum/np.maximum
        if xv > lim:
            xv = lim
        elif xv < -lim:
            xv = -lim
        if xv >= 0.0:
            dP1 = Ps - p1
            dP2 = p2 - Pr
        else:
            dP1 = p1 - Pr
            dP2 = Ps - p2
        kx = hp[KQ, j] * xv
        Q1 = kx * math.copysign(math.sqrt(abs(dP1)), dP1)
        Q2 = kx * math.copysign(math.sqrt(abs(dP2)), dP2)
        xdot_L = h * qd
        Q_leak = hp[LEAK, j] * (p1 - p2)
        P1_dot[j] = beta / V1 * (Q1 - A1 * xdot_L - Q_leak)
        P2_dot[j] = beta / V2 * (A2 * xdot_L - Q2 + Q_leak)


@njit(cache=True, nogil=True)
def moment_arms(phi0, sign, ab2, two_ab, sab, q, out):
    """exo_pin.hydraulics.moment_arm's arithmetic: ``s a b sin(phi0 + s q) / x_L`` into out (6,)."""
    for j in range(out.shape[0]):
        phi = phi0[j] + sign[j] * q[j]
        x_L = math.sqrt(ab2[j] - two_ab[j] * math.cos(phi))
        out[j] = sab[j] * math.sin(phi) / x_L


@njit(cache=True)
def valve_rhs(hp, x_v, xdot_v, u, xdot_out, xddot_out):
    """Second-order valve: ``x_v'' = w^2 (sat(u) - x_v) - 2 zeta w x_v'`` (all (6,))."""
    lim = hp[SCALARS, U_LIMIT]
    w = hp[SCALARS, OMEGA_V]
    z = hp[SCALARS, ZETA_V]
    for j in range(6):
        us = u[j]
        if us < -lim:
            us = -lim
        if us > lim:
            us = lim
        xdot_out[j] = xdot_v[j]
        xddot_out[j] = w * w * (us - x_v[j]) - 2.0 * z * w * xdot_v[j]


# ----------------------------------------------------------------------------- interface
@njit(cache=True)
def _frame_pose(H, out, k):
    out[3 * k] = H[0, 3]
    out[3 * k + 1] = H[1, 3]
    out[3 * k + 2] = math.atan2(H[1, 0], H[0, 0])


@njit(cache=True)
def _planar_jacobian(Jw, H, support, Jp):
    """Planar rows (vx, vy, wz) of a frame's LOCAL_WORLD_ALIGNED Jacobian, into Jp (3, nv).

    Jw: Pinocchio's joint Jacobians ``data.J`` (6, nv, world frame, at the world origin);
    H: the frame's placement (4 x 4); support (nv,): the columns that move the frame. As
    ``pinocchio.getFrameJacobian``: ``linear = v - p x w`` per supporting column, else 0.
    """
    px = H[0, 3]
    py = H[1, 3]
    pz = H[2, 3]
    for j in range(Jw.shape[1]):
        if support[j]:
            w0 = Jw[3, j]
            w1 = Jw[4, j]
            w2 = Jw[5, j]
            Jp[0, j] = Jw[0, j] - (py * w2 - pz * w1)
            Jp[1, j] = Jw[1, j] - (pz * w0 - px * w2)
            Jp[2, j] = w2
        else:
            Jp[0, j] = 0.0
            Jp[1, j] = 0.0
            Jp[2, j] = 0.0


@njit(cache=True)
def _interface_kinematics(Hb, Hl, Hr, Jw, support, v, Jh, e_pose, e_vel):
    """Poses x_e, velocities x_e' = J_hm v (9,) and planar Jacobians Jh (3, 3, nv) of the
    interaction frames back, l_cuff, r_cuff."""
    nv = v.shape[0]
    for k in range(3):
        H = Hb if k == 0 else (Hl if k == 1 else Hr)
        _frame_pose(H, e_pose, k)
        _planar_jacobian(Jw, H, support[k], Jh[k])
        for r in range(3):
            acc = 0.0
            for i in range(nv):
                acc += Jh[k, r, i] * v[i]
            e_vel[3 * k + r] = acc


@njit(cache=True)
def spring_wrench(h_pose, h_vel, e_pose, e_vel, gains, has_damping, F):
    """Eq. 28: ``F = K (x_h - x_e) + B (x_h' - x_e')`` with angle differences wrapped to (-pi, pi].

    ``gains`` (2, 9): stiffness and damping rows. Writes F (9,).
    """
    for i in range(9):
        e = h_pose[i] - e_pose[i]
        if i % 3 == 2:
            e = _PI - (_PI - e) % _TWO_PI  # Python's float %, as numpy.remainder
        F[i] = gains[0, i] * e
    if has_damping:
        for i in range(9):
            F[i] += gains[1, i] * (h_vel[i] - e_vel[i])


@njit(cache=True)
def interface_wrench(Hb, Hl, Hr, Jw, v, h_pose, h_vel, W, si, out):
    """The interface wrench at the current kinematics (Plant.interaction).

    Hb, Hl, Hr: placements (4 x 4) of back, l_cuff, r_cuff; Jw: Pinocchio's ``data.J``;
    v (nv,); W, si: the packed work arrays (:func:`pack`).
    Writes ``out`` (27,): F_hm (9), x_e (9), x_e' (9).
    """
    nv = v.shape[0]
    m = si[I_M]
    support = si[I_ROWS + 2 * m : I_ROWS + 2 * m + 3 * nv].reshape((3, nv))
    Jh = np.empty((3, 3, nv))
    _interface_kinematics(Hb, Hl, Hr, Jw, support, v, Jh, out[9:18], out[18:27])
    w_gains = W_B + nv * 6
    gains = W[w_gains : w_gains + 18].reshape((2, 9))
    spring_wrench(h_pose, h_vel, out[9:18], out[18:27], gains, si[I_DAMPED] != 0, out[0:9])


@njit(cache=True)
def interaction_state(Hb, Hl, Hr, wb, wl, wr, poses, velocities):
    """exo_pin.interface.exo_interaction_state's arithmetic: poses (x, y, atan2(R10, R00)) of
    back, l_cuff, r_cuff from their placements (4 x 4) into poses (9,), and the (vx, vy, wz)
    rows of their LOCAL_WORLD_ALIGNED spatial velocities (6,) into velocities (9,)."""
    _frame_pose(Hb, poses, 0)
    _frame_pose(Hl, poses, 1)
    _frame_pose(Hr, poses, 2)
    for k in range(3):
        w = wb if k == 0 else (wl if k == 1 else wr)
        velocities[3 * k] = w[0]
        velocities[3 * k + 1] = w[1]
        velocities[3 * k + 2] = w[5]


# ----------------------------------------------------------------------------- KKT
@njit(cache=True)
def kkt_solve(M, rhs, Jc, gamma, qdd, lam):
    """:func:`kkt_solve_ws` with its scratch allocated here."""
    n = M.shape[0]
    m = Jc.shape[0]
    return kkt_solve_ws(
        M,
        rhs,
        Jc,
        gamma,
        qdd,
        lam,
        np.empty((n, n)),
        np.empty((n, m + 1)),
        np.empty(n),
        np.empty((m, m)),
        np.empty(m),
    )


@njit(cache=True, nogil=True)
def kkt_solve_ws(M, rhs, Jc, gamma, qdd, lam, L, X, y, A, b):
    """``[M -J^T; J 0][qdd; lam] = [rhs; -gamma]`` by the range-space method.

    With ``M = L L^T``: ``V = L^-1 J^T``, ``w = L^-1 rhs``, the Delassus matrix
    ``A = J M^-1 J^T = V^T V``, ``A lam = -gamma - V^T w``, ``qdd = L^-T (w + V lam)``.
    M (n, n) SPD, rhs (n,), Jc (m, n), gamma (m,). Writes qdd (n,) and lam (m,).
    Returns OK, NOT_PD (M not positive definite) or SINGULAR (A exactly singular).
    Scratch: L (n, n), X (n, m + 1), y (n,), A (m, m), b (m,).
    """
    n = M.shape[0]
    m = Jc.shape[0]
    for j in range(n):  # Cholesky, lower
        d = M[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:  # also catches NaN
            return NOT_PD
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    # forward substitution of [rhs, J^T] at once: column 0 is w, columns 1.. are V
    for i in range(n):
        X[i, 0] = rhs[i]
        for r in range(m):
            X[i, r + 1] = Jc[r, i]
    for i in range(n):
        inv = 1.0 / L[i, i]
        for k in range(i):
            f = L[i, k]
            for c in range(m + 1):
                X[i, c] -= f * X[k, c]
        for c in range(m + 1):
            X[i, c] *= inv
    for i in range(n):
        y[i] = X[i, 0]
    if m > 0:
        for r in range(m):
            for c in range(r, m):
                acc = 0.0
                for i in range(n):
                    acc += X[i, r + 1] * X[i, c + 1]
                A[r, c] = acc
                A[c, r] = acc
            acc = 0.0
            for i in range(n):
                acc += X[i, r + 1] * X[i, 0]
            b[r] = -gamma[r] - acc
        # Gaussian elimination with partial pivoting (as LAPACK's dgesv: fails on a zero pivot)
        for col in range(m):
            p = col
            best = abs(A[col, col])
            for r in range(col + 1, m):
                if abs(A[r, col]) > best:
                    best = abs(A[r, col])
                    p = r
            if best == 0.0:
                return SINGULAR
            if p != col:
                for j in range(m):
                    A[col, j], A[p, j] = A[p, j], A[col, j]
                b[col], b[p] = b[p], b[col]
            piv = A[col, col]
            for r in range(col + 1, m):
                f = A[r, col] / piv
                for j in range(col + 1, m):
                    A[r, j] -= f * A[col, j]
                b[r] -= f * b[col]
        for i in range(m - 1, -1, -1):
            acc = b[i]
            for j in range(i + 1, m):
                acc -= A[i, j] * lam[j]
            lam[i] = acc / A[i, i]
        for i in range(n):
            acc = 0.0
            for r in range(m):
                acc += X[i, r + 1] * lam[r]
            y[i] += acc
    for i in range(n - 1, -1, -1):  # backward substitution L^T qdd = y
        acc = y[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * qdd[k]
        qdd[i] = acc / L[i, i]
    return OK


# ----------------------------------------------------------------------------- RK4
@njit(cache=True)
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


# ----------------------------------------------------------------------------- constraint residual
@njit(cache=True)
def _nan_max(best, a):
    if a != a or a > best:  # NaN sticks, as with numpy's max
        return a
    return best


@njit(cache=True)
def constraint_residual(H0, H1, T0, T1, J0, J1, v, si, out):
    """Position and velocity residual of the locked rows (exo_pin.sim.Plant.constraint_residual).

    H0, H1: placements (4 x 4) of the (up to two) contact frames; T0, T1: their targets;
    J0, J1: their 6 x nv LWA Jacobians; v (nv,); si: see :func:`pack` (crow, cidx).
    Rows 0..2 compare translations, rows 3..5 the rotation error ``log3(R R_T^T)``, here
    only for a rotation about z (a planar robot): ``(0, 0, atan2(E10, E00))``.
    Writes out = (max |r|, max |J_c v|). Returns False for a non-planar rotation error
    (the caller then takes the reference path, pinocchio.log3).
    """
    m = si[I_M]
    nv = v.shape[0]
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
        pos = _nan_max(pos, abs(e))
        acc = 0.0
        for i in range(nv):
            acc += J[row, i] * v[i]
        vel = _nan_max(vel, abs(acc))
    out[0] = pos
    out[1] = vel
    return True


# ----------------------------------------------------------------------------- stage parts
@njit(cache=True, nogil=True)
def _actuation(hp, xs, u, nv, valve_dynamics, tau, dx):
    """The cylinders' part of a stage at state xs (DESIGN.md section 8): chamber-pressure
    derivatives (and the valve's, with valve dynamics) into dx, joint torques [N m] into
    tau (6,). Returns 0.0, or NaN when a torque is not finite (to add to a finiteness sum)."""
    s = 2 * nv
    x_v = xs[s + 12 : s + 18] if valve_dynamics else u
    hydraulic_rhs(
        hp,
        xs[nv - 6 : nv],
        xs[s - 6 : s],
        xs[s : s + 6],
        xs[s + 6 : s + 12],
        x_v,
        tau,
        dx[s : s + 6],
        dx[s + 6 : s + 12],
    )
    if valve_dynamics:
        valve_rhs(hp, xs[s + 12 : s + 18], xs[s + 18 : s + 24], u, dx[s + 12 : s + 18], dx[s + 18 : s + 24])
    finite = 0.0
    for j in range(6):
        finite += tau[j] * 0.0
    return finite


@njit(cache=True, nogil=True)
def _actuated_force(B, tau, nle, rhs):
    """rhs (nv,) = B tau - nle: the actuators' generalized force less the bias terms."""
    for i in range(rhs.shape[0]):
        acc = 0.0
        for j in range(6):
            acc += B[i, j] * tau[j]
        rhs[i] = acc - nle[i]


@njit(cache=True, nogil=True)
def _add_interface_force(Jh, F, rhs):
    """rhs += J_hm^T F_hm, with Jh (3, 3, nv) the interaction frames' planar Jacobians."""
    for i in range(rhs.shape[0]):
        acc = 0.0
        for k in range(3):
            acc += Jh[k, 0, i] * F[3 * k] + Jh[k, 1, i] * F[3 * k + 1] + Jh[k, 2, i] * F[3 * k + 2]
        rhs[i] += acc


# ----------------------------------------------------------------------------- one stage
@njit(cache=True)
def plant_stage(
    xs, u, M, nle, Jc0, Jc1, ac0, ac1, Jw, Hb, Hl, Hr, h_pose, h_vel, W, si, K, row, stage, x0, dt, xs_out
):
    """The plant's state derivative at xs (DESIGN.md section 8) into ``K[row]``, and the next
    RK4 stage state into ``xs_out``.

    Args:
        xs: state [q (9), v (9), P1 (6), P2 (6), (x_v (6), x_v' (6))]. u: valve command (6,).
        M, nle: Pinocchio's mass matrix and nonlinear effects at xs.
        Jc0, Jc1: 6 x nv LWA Jacobians of the (up to two) contact frames; ac0, ac1 their
            classical accelerations (6,) at zero q'' (stand-ins when absent).
        Jw: Pinocchio's joint Jacobians ``data.J`` (6, nv, world frame).
        Hb, Hl, Hr: placements (4 x 4) of back, l_cuff, r_cuff; h_pose, h_vel (9,): the
            human's poses and velocities (stand-ins without a human).
        W, si: the packed constants and output slots (:func:`pack`); the outputs tau, F_hm,
            x_e and lambda land in W's aux part.
        K (rows, n): K[row] receives the derivative. stage, x0, dt, xs_out: see
            :func:`rk4_update` (stage < 0: no update).
    Returns:
        OK, or NON_FINITE (q, v, tau, the human's state or F_hm not finite), NOT_PD,
        SINGULAR: the caller redoes the evaluation on the reference path, which raises the
        matching error.
    """
    nv = M.shape[0]
    n_hyd = N_HYD_ROWS * 6
    w_gains = W_B + nv * 6
    w_aux = w_gains + 18
    hp = W[W_HYD:n_hyd].reshape((N_HYD_ROWS, 6))
    B = W[W_B:w_gains].reshape((nv, 6))
    gains = W[w_gains:w_aux].reshape((2, 9))
    aux = W[w_aux:]
    valve_dynamics = si[I_VALVE] != 0
    m = si[I_M]
    crow = si[I_ROWS : I_ROWS + m]
    cidx = si[I_ROWS + m : I_ROWS + 2 * m]
    dx = K[row]
    v = xs[nv : 2 * nv]
    tau = aux[AUX_TAU : AUX_TAU + 6]
    F = aux[AUX_F : AUX_F + 9]
    ep = aux[AUX_POSE : AUX_POSE + 9]
    lam = aux[AUX_LAM : AUX_LAM + m]
    finite = 0.0
    for i in range(2 * nv):
        finite += xs[i] * 0.0
    finite += _actuation(hp, xs, u, nv, valve_dynamics, tau, dx)
    # generalized force B tau - nle (+ J_hm^T F_hm)
    rhs = np.empty(nv)
    _actuated_force(B, tau, nle, rhs)
    if si[I_HUMAN] != 0:
        support = si[I_ROWS + 2 * m : I_ROWS + 2 * m + 3 * nv].reshape((3, nv))
        ev = np.empty(9)
        Jh = np.empty((3, 3, nv))
        _interface_kinematics(Hb, Hl, Hr, Jw, support, v, Jh, ep, ev)
        spring_wrench(h_pose, h_vel, ep, ev, gains, si[I_DAMPED] != 0, F)
        for i in range(9):
            finite += F[i] * 0.0 + h_vel[i] * 0.0
        _add_interface_force(Jh, F, rhs)
    else:
        for i in range(9):
            F[i] = 0.0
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
    return OK


# ----------------------------------------------------------------------------- planar path
# The same stage on the compiled planar rigid-body kernel (exo_pin._kernels.planar) instead
# of Pinocchio: one compiled call per RK4 step. ``fr`` (5,) holds the frame ids of the (up to
# two) contacts (-1 when absent) and of back, l_cuff, r_cuff; ``Hh`` (6, 9) the human's poses
# and velocities at t, t + dt/2 and t + dt (rows pose, velocity per time).


@njit(cache=True, nogil=True)
def _planar_row(r):
    if r == 0:
        return 0
    if r == 1:
        return 1
    if r == 5:
        return 2
    return -1


@njit(cache=True, nogil=True)
def planar_supported(si):
    """True when every locked row is in the plane (vx, vy, wz)."""
    m = si[I_M]
    for r in range(m):
        if _planar_row(si[I_ROWS + r]) < 0:
            return False
    return True


@njit(cache=True, nogil=True)
def _planar_interface(JT, JI, FT, FP, KS, fr, v, Jh, ep, ev, pose):
    """x_e (9,), x_e' = J_hm v (9,) and the planar Jacobians Jh (3, 3, nv) of back, l_cuff,
    r_cuff from the kinematic state KS (pose: scratch (5,))."""
    nv = v.shape[0]
    for k in range(3):
        f = fr[2 + k]
        _kpl.frame_pose(FT, FP, KS, f, pose)
        ep[3 * k] = pose[0]
        ep[3 * k + 1] = pose[1]
        ep[3 * k + 2] = math.atan2(pose[4], pose[3])
        _kpl.frame_jacobian(JI, FT, FP, KS, f, Jh[k])
        for r in range(3):
            acc = 0.0
            for i in range(nv):
                acc += Jh[k, r, i] * v[i]
            ev[3 * k + r] = acc


@njit(cache=True, nogil=True)
def _carve(W, si, nv, nj):
    """Views of W's blocks for :func:`_stage_core`: (hp, B, gains, aux) and the work arrays
    (M, nle, G, rhs, ev, Jh, Jc, gamma, Jf, af, pose, work, L, X, y, A, b) in its scratch block.
    Made once per call of the compiled entry points (a reshape costs ~20 ns)."""
    m = si[I_M]
    n_hyd = N_HYD_ROWS * 6
    w_gains = W_B + nv * 6
    w_aux = w_gains + 18
    hp = W[W_HYD:n_hyd].reshape((N_HYD_ROWS, 6))
    B = W[W_B:w_gains].reshape((nv, 6))
    gains = W[w_gains:w_aux].reshape((2, 9))
    aux = W[w_aux : w_aux + AUX_SIZE]
    o = w_aux + AUX_SIZE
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
    return (hp, B, gains, aux), (M, nle, G, rhs, ev, Jh, Jc, gamma, Jf, af, pose, work, L, X, y, A, b)


@njit(cache=True, nogil=True)
def planar_stage(xs, u, JT, JI, FT, FP, KS, fr, h_pose, h_vel, W, si, K, row):
    """The plant's state derivative at xs into K[row] on the planar kernel (as
    :func:`plant_stage`, without the RK4 update). Returns OK, NON_FINITE, NOT_PD or SINGULAR."""
    nv = xs.shape[0] // 2 - (6 if si[I_VALVE] != 0 else 0) - 6
    consts, ws = _carve(W, si, nv, JT.shape[0])
    return _stage_core(xs, u, JT, JI, FT, FP, KS, fr, h_pose, h_vel, consts, ws, si, K[row])


@njit(cache=True, nogil=True)
def _stage_core(xs, u, JT, JI, FT, FP, KS, fr, h_pose, h_vel, consts, ws, si, dx):
    """:func:`planar_stage` with W's views made (:func:`_carve`); the derivative into dx."""
    nv = xs.shape[0] // 2 - (6 if si[I_VALVE] != 0 else 0) - 6
    hp, B, gains, aux = consts
    M, nle, G, rhs, ev, Jh, Jc, gamma, Jf, af, pose, work, L, X, y, A, b = ws
    valve_dynamics = si[I_VALVE] != 0
    m = si[I_M]
    q = xs[0:nv]
    v = xs[nv : 2 * nv]
    tau = aux[AUX_TAU : AUX_TAU + 6]
    F = aux[AUX_F : AUX_F + 9]
    ep = aux[AUX_POSE : AUX_POSE + 9]
    lam = aux[AUX_LAM : AUX_LAM + m]
    finite = 0.0
    for i in range(2 * nv):
        finite += xs[i] * 0.0
    if finite != 0.0:
        return NON_FINITE
    _kpl.forward(JT, JI, q, v, KS)
    finite += _actuation(hp, xs, u, nv, valve_dynamics, tau, dx)
    _kpl.mass_matrix(JT, JI, KS, M, work)
    _kpl.bias_terms(JT, JI, KS, nle, G, work)
    _actuated_force(B, tau, nle, rhs)
    if si[I_HUMAN] != 0:
        _planar_interface(JT, JI, FT, FP, KS, fr, v, Jh, ep, ev, pose)
        spring_wrench(h_pose, h_vel, ep, ev, gains, si[I_DAMPED] != 0, F)
        for i in range(9):
            finite += F[i] * 0.0 + h_vel[i] * 0.0
        _add_interface_force(Jh, F, rhs)
    else:
        for i in range(9):
            F[i] = 0.0
    if finite != 0.0:  # NaN: something above was not finite
        return NON_FINITE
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
    status = kkt_solve_ws(M, rhs, Jc, gamma, dx[nv : 2 * nv], lam, L, X, y, A, b)
    if status != OK:
        return status
    for i in range(nv):
        dx[i] = v[i]
    return OK


@njit(cache=True, nogil=True)
def planar_rk4(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0):
    """One RK4 step of the plant on the planar kernel: ``out`` = the state after dt [s].

    Stage 0's outputs (tau, F_hm, x_e, lambda: W's aux block) are copied to aux0. Returns
    (OK, -1), or (status, stage) of the first failing evaluation (the caller then redoes the
    step on the reference path, which raises the documented error).
    """
    nv = xs.shape[0] // 2 - (6 if si[I_VALVE] != 0 else 0) - 6
    w_aux = W_B + nv * 6 + 18
    consts, ws = _carve(W, si, nv, JT.shape[0])
    for stage in range(4):
        hs = 0 if stage == 0 else (1 if stage < 3 else 2)
        src = x if stage == 0 else xs
        status = _stage_core(
            src, u, JT, JI, FT, FP, KS, fr, Hh[2 * hs], Hh[2 * hs + 1], consts, ws, si, K[stage]
        )
        if status != OK:
            return status, stage
        if stage == 0:
            for i in range(AUX_SIZE):
                aux0[i] = W[w_aux + i]
        rk4_update(x, K, stage, dt, out if stage == 3 else xs)
    return OK, -1


@njit(cache=True, nogil=True)
def planar_interaction(q, v, h_pose, h_vel, JT, JI, FT, FP, KS, fr, W, si, out):
    """The interface wrench at (q, v) on the planar kernel (Plant.interaction): out (27,) =
    F_hm (9), x_e (9), x_e' (9)."""
    nv = q.shape[0]
    _kpl.forward(JT, JI, q, v, KS)
    Jh = np.empty((3, 3, nv))
    _planar_interface(JT, JI, FT, FP, KS, fr, v, Jh, out[9:18], out[18:27], np.empty(5))
    w_gains = W_B + nv * 6
    gains = W[w_gains : w_gains + 18].reshape((2, 9))
    spring_wrench(h_pose, h_vel, out[9:18], out[18:27], gains, si[I_DAMPED] != 0, out[0:9])


@njit(cache=True, nogil=True)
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
    for r in range(m):
        row = si[I_ROWS + r]
        k = si[I_ROWS + m + r]
        f = fr[k]
        T = T0 if k == 0 else T1
        _kpl.frame_pose(FT, FP, KS, f, pose)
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
        pos = _nan_max(pos, abs(e))
        pr = _planar_row(row)
        acc = 0.0
        if pr >= 0:
            _kpl.frame_jacobian(JI, FT, FP, KS, f, Jp)
            for i in range(nv):
                acc += Jp[pr, i] * v[i]
        vel = _nan_max(vel, abs(acc))
    out[0] = pos
    out[1] = vel
    return True


#: exo_pin.human's on-grid tolerance (|t / spacing - round(t / spacing)| [-]).
HUMAN_ON_GRID = 1e-6
HUMAN_OUT_OF_RANGE = 4  # status: a time outside the human's grid


@njit(cache=True, nogil=True)
def human_sample(HP, HV, inv_spacing, t, pose, vel):
    """exo_pin.human.HumanMotion.at(t) on its grid (HP, HV: poses and velocities (n, 9)), into
    pose, vel (9,): the stored row on the grid, else the same linear interpolation. Returns
    False for t outside the grid (HumanMotion.at raises there)."""
    n = HP.shape[0]
    x = t * inv_spacing
    i = int(x + 0.5) if x >= 0.0 else -1
    if 0 <= i < n and abs(x - i) <= HUMAN_ON_GRID:
        for k in range(9):
            pose[k] = HP[i, k]
            vel[k] = HV[i, k]
        return True
    if not (math.isfinite(x) and -HUMAN_ON_GRID <= x <= n - 1 + HUMAN_ON_GRID):
        return False
    i = min(max(int(x), 0), n - 2)
    w = min(max(x - i, 0.0), 1.0)
    u = 1.0 - w
    for k in range(9):
        pose[k] = u * HP[i, k] + w * HP[i + 1, k]
        vel[k] = u * HV[i, k] + w * HV[i + 1, k]
    return True


@njit(cache=True, nogil=True)
def planar_sim_step(
    x, u, t, t_next, dt, Hh, grid, HP, HV, inv_spacing, T0, T1, out, JT, JI, FT, FP, KS, fr, W, si, K, xs,
    aux0, info, F27,
):  # fmt: skip
    """What the simulator does per plant step, in one call: :func:`planar_rk4` into ``out``,
    then at the new state the invariants and the next measurement's interface wrench.

    The human's samples at t, t + dt/2, t + dt (rows 0..5 of Hh (8, 9)) and at t_next (rows
    6, 7) are sampled here from the grid HP, HV (:func:`human_sample`) when ``grid``, else
    given in Hh (rows 6, 7 only used when t_next != t + dt).
    info (6,) receives: finite (1.0 when every entry of out is finite, else 0.0), the smallest
    and largest chamber pressure [Pa], the position and velocity constraint residuals
    (:func:`planar_constraint_residual` against T0, T1), and 1.0 when that residual was
    computable (targets rotating about z). F27 (27,) receives :func:`planar_interaction` at
    (t_next, out) (without a human: 0).
    Returns (status, stage) as :func:`planar_rk4`, or (HUMAN_OUT_OF_RANGE, -1).
    """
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
    status, stage = planar_rk4(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0)
    if status != OK:
        return status, stage
    n = out.shape[0]
    nv = n // 2 - (6 if si[I_VALVE] != 0 else 0) - 6
    fin = 0.0
    for i in range(n):
        fin += out[i] * 0.0
    info[0] = 1.0 if fin == 0.0 else 0.0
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
        planar_interaction(q, v, Hh[hrow], Hh[hrow + 1], JT, JI, FT, FP, KS, fr, W, si, F27)
        finite = 0.0
        for i in range(9):
            finite += Hh[hrow + 1, i] * 0.0 + F27[i] * 0.0
        if finite != 0.0:
            info[5] = info[5] + 2.0  # flag: the next wrench is not finite
    else:
        for i in range(27):
            F27[i] = 0.0
    return OK, -1


@njit(cache=True, nogil=True)
def planar_rk4_sampled(x, u, t, dt, Hh, HP, HV, inv_spacing, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0):
    """:func:`planar_rk4` with the human's samples at t, t + dt/2, t + dt taken from its grid
    (:func:`human_sample`) into Hh rows 0..5. Returns (HUMAN_OUT_OF_RANGE, -1) outside it."""
    ok = human_sample(HP, HV, inv_spacing, t, Hh[0], Hh[1])
    ok = ok and human_sample(HP, HV, inv_spacing, t + 0.5 * dt, Hh[2], Hh[3])
    ok = ok and human_sample(HP, HV, inv_spacing, t + dt, Hh[4], Hh[5])
    if not ok:
        return HUMAN_OUT_OF_RANGE, -1
    return planar_rk4(x, u, dt, Hh, JT, JI, FT, FP, KS, fr, W, si, K, xs, out, aux0)
