"""Kernels of the human-machine interface (Eq. 28): the interaction frames' poses, velocities
and planar Jacobians, and the spring(-damper) wrench between them and the human.

References: :func:`exo_pin.interface.exo_interaction_state` and
:func:`exo_pin.interface.interaction_wrench` (tests/test_fast_paths.py holds them together).
"""

from __future__ import annotations

import math

from numba import njit

from . import planar as _kpl
from .jit import entry, kernel
from .linalg import row_dot

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@kernel
def _frame_pose(H, out, k):
    out[3 * k] = H[0, 3]
    out[3 * k + 1] = H[1, 3]
    out[3 * k + 2] = math.atan2(H[1, 0], H[0, 0])


@kernel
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


@njit(cache=True, nogil=True, inline="always")
def _frame_velocity(Jp, v, out, k):
    """out[3k : 3k + 3] = Jp v: frame k's planar velocity (vx, vy, wz) from its Jacobian Jp (3, nv)."""
    for r in range(3):
        out[3 * k + r] = row_dot(Jp, r, v)


@kernel
def interface_kinematics(Hb, Hl, Hr, Jw, support, v, Jh, e_pose, e_vel):
    """Poses x_e, velocities x_e' = J_hm v (9,) and planar Jacobians Jh (3, 3, nv) of the
    interaction frames back, l_cuff, r_cuff."""
    for k in range(3):
        H = Hb if k == 0 else (Hl if k == 1 else Hr)
        _frame_pose(H, e_pose, k)
        _planar_jacobian(Jw, H, support[k], Jh[k])
        _frame_velocity(Jh[k], v, e_vel, k)


@kernel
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


@kernel
def planar_interface_kinematics(JT, JI, FT, FP, KS, fr, v, Jh, ep, ev, pose):
    """x_e (9,), x_e' = J_hm v (9,) and the planar Jacobians Jh (3, 3, nv) of back, l_cuff,
    r_cuff from the kinematic state KS (pose: scratch (5,))."""
    for k in range(3):
        f = fr[2 + k]
        _kpl.frame_pose(FT, FP, KS, f, pose)
        ep[3 * k] = pose[0]
        ep[3 * k + 1] = pose[1]
        ep[3 * k + 2] = math.atan2(pose[4], pose[3])
        _kpl.frame_jacobian(JI, FT, FP, KS, f, Jh[k])
        _frame_velocity(Jh[k], v, ev, k)


@entry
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
