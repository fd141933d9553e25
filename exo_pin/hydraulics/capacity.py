"""What a motion asks of the cylinders and valves: piston forces, valve openings, chamber pressures.

For sizing a cylinder and a valve (docs/walk.md, "What the cylinders and valves would need";
``scripts/walk_balance_need.py --actuators``). Given the joint torques tau a motion needs and
its joint angles and speeds, each cylinder must make the piston force

    P_L = tau / h + b_v x_L',   x_L' = h q'

(h = dx_L/dq the moment arm, Eq. 34; b_v the seal friction, whose torque ``-b_v h^2 q'`` the
pressure must overcome, Eq. 30). In steady flow through a valve opened to u (the orifice law
of Eq. 27 on both lands, without the null leakage), extending (x_L' > 0: supply to the cap
chamber, Q1 = A1 x_L'; the rod chamber to return, Q2 = A2 x_L'),

    P1 = P_s - (A1 x_L' / (k_q u))^2,   P2 = P_r + (A2 x_L' / (k_q u))^2,
    P_L = A1 P1 - A2 P2 = A1 P_s - A2 P_r - (x_L' / (k_q u))^2 (A1^3 + A2^3),

so the opening that force needs at that speed is

    |u| = |x_L'| / k_q sqrt((A1^3 + A2^3) / (A1 P_s - A2 P_r - P_L));

retracting (supply to the rod chamber) the same with ``P_L + A2 P_s - A1 P_r`` below the root.
Where that head is <= 0 the force is beyond the stall force in that direction
(``A1 P_s - A2 P_r`` pushing, ``A2 P_s - A1 P_r`` pulling) and no opening makes it. Where the
load pulls the piston faster than the supply land feeds it (an overrunning load), that
chamber's pressure would fall below the vapour pressure P_v: with cavitation on (the plant's
model) it holds at P_v while a void absorbs the deficit, the other chamber makes the force,
``P2 = (A1 P_v - P_L) / A2`` extending, and the return land alone sets the opening,
``|u| = A2 |x_L'| / (k_q sqrt(P2 - P_r))`` (:attr:`CylinderNeed.cavitates`). A sample is within
the actuator where |u| <= the command limit and both pressures stay at most
``P_s + pressure_margin`` (above it the simulator faults, DESIGN.md section 5: a braking
cylinder, pushed in while it pushes out, raises its cap pressure above P_s).

Manufacturers size the same way (Moog's servovalve selection guide: "size the actuator area to
produce a stall force 30% greater than the desired force", then the valve's flow from the
loaded velocity "+10% for margin"): :attr:`CylinderNeed.stall_share` and
:attr:`CylinderNeed.valve_opening` are those two ratios.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .cylinder import moment_arm
from .parameters import HydraulicParameters

__all__ = ["CylinderNeed", "cylinder_need", "stall_forces"]


class CylinderNeed(NamedTuple):
    """What one sample of a motion needs of the six cylinders, each (6,) (:func:`cylinder_need`).

    Attributes:
        piston_force: P_L = A1 P1 - A2 P2 [N] (positive pushes the piston out).
        piston_speed: x_L' [m/s] (positive extends).
        stall_share: P_L over the stall force in its direction [-] (> 1: beyond the cylinder).
        valve_opening: the |u| that force needs at that speed over the command limit [-]
            (> 1: beyond the valve; inf where the force is beyond the stall force).
        cap_pressure, rod_pressure: P1, P2 in that steady flow [Pa] (nan where no opening makes it).
        cavitates: the supply side's chamber would fall below P_v (held there; module docstring).
        within: the valve opening <= 1 and both pressures <= P_s + pressure_margin.
    """

    piston_force: np.ndarray
    piston_speed: np.ndarray
    stall_share: np.ndarray
    valve_opening: np.ndarray
    cap_pressure: np.ndarray
    rod_pressure: np.ndarray
    cavitates: np.ndarray
    within: np.ndarray


def stall_forces(params: HydraulicParameters) -> tuple[np.ndarray, np.ndarray]:
    """(push, pull) [N], each (6,): the largest piston force outwards, ``A1 P_s - A2 P_r``, and
    inwards, ``A2 P_s - A1 P_r`` (a closed-off cylinder fed at P_s on one side, P_r on the other)."""
    A1, A2 = params.cap_area, params.rod_side_area
    Ps, Pr = params.supply_pressure, params.return_pressure
    return A1 * Ps - A2 * Pr, A2 * Ps - A1 * Pr


def cylinder_need(
    params: HydraulicParameters, q_joints: np.ndarray, qdot_joints: np.ndarray, tau: np.ndarray
) -> CylinderNeed:
    """The piston forces, valve openings and chamber pressures of one sample (module docstring).

    Args:
        params: the cylinders and valves.
        q_joints: joint angles [rad], shape (6,).
        qdot_joints: joint speeds [rad/s], shape (6,).
        tau: the joint torques the motion needs [N m], shape (6,).
    Returns:
        :class:`CylinderNeed`.
    """
    p = params
    h = moment_arm(p, np.ascontiguousarray(q_joints, dtype=float))
    x_dot = h * np.asarray(qdot_joints, dtype=float)
    force = np.asarray(tau, dtype=float) / h + p.viscous_friction * x_dot  # Eq. 30: tau = h P_L - b_v h^2 q'
    A1, A2, Ps, Pr = p.cap_area, p.rod_side_area, p.supply_pressure, p.return_pressure
    push, pull = stall_forces(p)
    extend = x_dot >= 0.0
    head = np.where(extend, push - force, force + pull)  # [N]: > 0 where an opening makes it
    ok = head > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        rate2 = np.where(ok, head / (A1**3 + A2**3), np.nan)  # (x_L' / (k_q u))^2 [Pa / m^4]
        opening = np.where(ok, np.abs(x_dot) / p.flow_gain / np.sqrt(rate2), np.inf) / p.voltage_limit
    drop1, drop2 = A1 * A1 * rate2, A2 * A2 * rate2  # the two lands' pressure drops [Pa]
    P1 = np.where(extend, Ps - drop1, Pr + drop1)
    P2 = np.where(extend, Pr + drop2, Ps - drop2)
    low = p.vapour_pressure if p.cavitation else 0.0
    cav1, cav2 = ok & extend & (P1 < low), ok & ~extend & (P2 < low)
    if cav1.any() or cav2.any():  # the supply side's chamber holds at P_v, the other makes the force
        P1, P2 = np.where(cav1, low, P1), np.where(cav2, low, P2)
        P2 = np.where(cav1, (A1 * low - force) / A2, P2)
        P1 = np.where(cav2, (force + A2 * low) / A1, P1)
        with np.errstate(divide="ignore", invalid="ignore"):
            meter_out = np.where(
                cav1, A2 * np.abs(x_dot) / np.sqrt(P2 - Pr), A1 * np.abs(x_dot) / np.sqrt(P1 - Pr)
            )
        opening = np.where(cav1 | cav2, meter_out / p.flow_gain / p.voltage_limit, opening)
    high = Ps + p.pressure_margin
    within = ok & (opening <= 1.0) & (P1 <= high) & (P2 <= high)
    share = np.where(force >= 0.0, force / push, -force / pull)
    return CylinderNeed(force, x_dot, share, opening, P1, P2, cav1 | cav2, within)
