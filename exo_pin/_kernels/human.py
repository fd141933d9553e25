"""Kernels of the human: its motion on its time grid (:meth:`exo_pin.human.HumanMotion.at`
without Python, for the plant's compiled step :func:`exo_pin._kernels.plant.planar_sim_step`)
and the wearer's foot-plate loads at the cuffs (:func:`wearer_plate_force`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jit import kernel


def human_grid(human) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(poses (n, 9), velocities (n, 9), inverse spacing [1/s]) of a human sampled on a uniform
    time grid from t = 0 (:class:`exo_pin.human.GridMotion`), or None for any other human."""
    poses = getattr(human, "poses", None)
    velocities = getattr(human, "velocities", None)
    inv_spacing = getattr(human, "inv_spacing", None)
    if not (isinstance(poses, np.ndarray) and isinstance(velocities, np.ndarray) and inv_spacing is not None):
        return None
    if poses.ndim != 2 or poses.shape[1:] != (9,) or velocities.shape != poses.shape:
        return None
    if poses.dtype != np.float64 or velocities.dtype != np.float64:
        return None
    return poses, velocities, float(inv_spacing)


#: exo_pin.human's on-grid tolerance (|t / spacing - round(t / spacing)| [-]).
HUMAN_ON_GRID = 1e-6


@kernel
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


@njit(cache=True, nogil=True, inline="always")
def wearer_plate_force(wearer, hs, ep, Jh, rhs):
    """``rhs += J_cuff^T W`` for the wearer's foot-plate loads at stage time hs: each load F
    (downward) at cop along its sole is the wrench (0, -F, -F ((cop - c_x) cos th + c_y sin th))
    at its cuff (the reference: exo_pin.human.wearer.plate_wrenches). Returns 0.0, or NaN when
    a load is not finite."""
    finite = 0.0
    for k in range(2):
        F = wearer[5 + 4 * hs + 2 * k]
        cop = wearer[6 + 4 * hs + 2 * k]
        cx = wearer[1 + 2 * k]
        cy = wearer[2 + 2 * k]
        th = ep[3 * (k + 1) + 2]
        Fy = -F
        Tz = -F * ((cop - cx) * math.cos(th) + cy * math.sin(th))
        finite += Fy * 0.0 + Tz * 0.0
        for i in range(rhs.shape[0]):
            rhs[i] += Jh[k + 1, 1, i] * Fy + Jh[k + 1, 2, i] * Tz
    return finite
