"""Constraint-consistent test states for every walking phase (test data, not numerics)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import exo_pin
from exo_pin import constrained
from exo_pin.phases import Phase

#: The paper's Set 1 left-support stance, our joint zero.
STANCE = exo_pin.joints_from_paper([-2.0, 0.5, -0.3, 0.3, -0.5, 2.0])
#: Per phase: changes to q (index -> delta) that put the free foot near its contact,
#: and the horizontal shift [m] of each contact target from where the frame starts.
_TWEAKS: dict[str, dict[int, float]] = {
    "RHS": {8: -0.2},  # right foot turned so heel, ankle and knee are far from collinear (J_dep singular)
    "RTO": {8: -0.3},  # right foot toe down: the toe touches
    "LTO": {3: 0.3},  # left foot toe down
    "LHS": {3: 0.4},  # likewise for the left heel
}
_SHIFTS: dict[tuple[str, str], float] = {("DSP", "r_sole"): 0.10}  # right ankle 0.10 m ahead


def consistent_state(exo, phase: Phase, rng: np.random.Generator, spread: float = 0.03):
    """(q, v, targets): q closes the phase's contacts on the ground (y = 0, flat feet level),
    v is a random velocity projected onto the constraints."""
    joints = STANCE.copy()
    for i, d in _TWEAKS.get(phase.name, {}).items():
        joints[i - 3] += d
    joints += rng.normal(scale=spread, size=6)
    right_stance = "l_sole" not in [c.frame for c in phase.contacts]
    q = exo.standing_on("r_sole", (0.0, 0.0, 0.0), joints) if right_stance else exo.configuration(joints)
    pin.framesForwardKinematics(exo.model, exo.data, q)
    targets = {}
    for c in phase.contacts:  # flat feet level on y = 0; points where they are
        p = exo.data.oMf[exo.frame_id(c.frame)].translation
        x = p[0] + _SHIFTS.get((phase.name, c.frame), 0.0)
        targets[c.frame] = constrained.planar_target(x, 0.0 if 5 in c.rows else p[1], 0.0)
    q = constrained.solve_closure(exo, phase, q, targets).q
    v = constrained.project_velocity(exo, phase, q, rng.uniform(-1.0, 1.0, 9))
    return q, v, targets


class ConstantCommand:
    """Open-loop test controller: the same valve voltages [V] (6,) at every sample."""

    name = "constant"

    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)

    def reset(self, context):
        pass

    def step(self, t, measurement):
        return self.u

    def signals(self):
        return {}
