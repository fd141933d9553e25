"""Hydraulic actuation: six double-acting cylinders driven by four-way servo valves (Eq. 27).

Everything is vectorised over the six joints in chain order (:data:`JOINT_NAMES`): every
array argument and result has shape (6,). DESIGN.md section 5 fixes the model:

* geometry -- a cylinder spans two pivots at distances ``a`` (on the parent link) and ``b``
  (on the child link) from the joint axis, the URDF's pivot frames; its length and moment arm are
  ``x_L = sqrt(a^2 + b^2 - 2 a b cos(phi0 + s q))`` and
  ``dx_L/dq = s a b sin(phi0 + s q) / x_L``;
* chambers -- piston travel ``y = x_L - x_L,min``, volumes ``V1 = V01 + A1 y`` (cap side)
  and ``V2 = V02 + A2 (stroke - y)`` (rod side);
* pressures (Eq. 27) -- ``(V1/beta) P1' = -A1 x_L' + Q1 - C_t (P1 - P2)`` and
  ``(V2/beta) P2' = A2 x_L' - Q2 + C_t (P1 - P2)``, the internal leakage ``C_t`` being the
  paper's disturbance terms D31, D32 made explicit;
* valve (Eq. 27) -- ``Q1 = k_q x_v sqrt(dP1)``, ``Q2 = k_q x_v sqrt(dP2)``, ``dP`` chosen
  by the sign of ``x_v``; ``x_v = sat(u)``, or optionally the state of a second-order spool
  (:func:`valve_derivatives`); plus the spool's null leakage, each chamber gaining
  ``K_c (P_s - P) - K_c (P - P_r)`` (the flow-pressure coefficient at null, from a datasheet);
* cavitation (optional, on in the packaged file) -- a chamber whose pressure would fall below
  the vapour pressure P_v holds at P_v while a void volume absorbs the flow deficit
  (:func:`chamber_derivatives`, :func:`cavitation_split`; mass-conserving,
  :func:`oil_content`);
* torque -- ``tau = (P1 A1 - P2 A2) dx_L/dq`` and load force ``P_L = A1 P1 - A2 P2``;
* friction -- the pistons' viscous friction ``-b_v x_L'`` is the joint torque
  ``-b_v h^2 q'`` (the paper's ``B q'``, Eq. 30, with ``h = dx_L/dq``);
* the lumped form used by the controller (Eqs. 34-35): ``P_L' = beta (K_q u - q_v q')``
  plus the leakage term.

Choices the paper leaves open, written down here:

* The square root of Eq. 27 is *signed*, ``sign(dP) sqrt(|dP|)``: when a chamber pressure
  leaves [P_r, P_s] (P1 above P_s while the valve connects it to supply) the flow reverses
  instead of becoming NaN or pumping further. Inside [P_r, P_s] it equals the paper's
  ``sqrt(|dP|)``.
* One flow gain per valve: ``k_q1 = k_q2 = k_q``.
* The valve opening ``x_v`` is expressed in volts (the command it follows) and is always
  clipped to ``[-voltage_limit, voltage_limit]`` by :func:`valve_flows`: with the valve
  dynamics off (the paper, ``x_v = u``) this is the saturation ``sat(u)``; with them on
  (:func:`valve_derivatives`) it is the spool's end stop, so an overshooting spool state
  cannot pass more flow than the fully open valve.
* Pressure range: a chamber pressure outside ``[0, P_s + margin]`` is a fault
  (:func:`pressures_in_range`); the simulator raises it. With cavitation on the low end is
  never reached (the chamber cavitates at P_v instead).
* :func:`lumped_terms` uses the paper's ``sqrt(|dP|)`` in ``K_q`` (Eq. 35), so that ``K_q``
  never vanishes or changes sign for the controller's inversion; it agrees with
  :func:`pressure_derivatives` whenever the pressures lie in [P_r, P_s].

Where things live:

* :mod:`~exo_pin.hydraulics.parameters` -- :class:`HydraulicParameters` (checked once, on
  construction), :data:`JOINT_NAMES`, and the layout of :attr:`HydraulicParameters.packed`,
  the array the compiled kernels read;
* :mod:`~exo_pin.hydraulics.loading` -- :meth:`HydraulicParameters.from_toml` (the hydraulic
  values of ``models/hydraulics.toml``);
* :mod:`~exo_pin.hydraulics.pivots` -- :func:`pivot_geometry`: a, b, phi0, s from the URDF's
  ``<joint>_pivot_parent`` / ``<joint>_pivot_child`` frames;
* :mod:`~exo_pin.hydraulics.cylinder` -- the formulas above in numpy (the hot-path ones do
  not check their arguments: they are called at 10 kHz), the independent reference of their
  compiled copies in :mod:`exo_pin._kernels.hydraulics`.
"""

from __future__ import annotations

from .cylinder import (
    CavitationState,
    ChamberPressures,
    ChamberRates,
    ChamberVolumes,
    LumpedTerms,
    PressureRates,
    ValveFlows,
    ValveRates,
    cavitation_split,
    chamber_derivatives,
    chamber_volumes,
    cylinder_length,
    effective_piston_mass,
    equilibrium_pressures,
    friction_torques,
    hydraulic_natural_frequency,
    joint_damping,
    joint_torques,
    length_and_moment_arm,
    load_force,
    lumped_terms,
    moment_arm,
    oil_content,
    pivot_length_and_arm,
    pressure_derivatives,
    pressure_drops,
    pressures_in_range,
    reduced_friction_matrix,
    supply_flow,
    valve_derivatives,
    valve_flows,
)
from .parameters import JOINT_NAMES, MIN_MOMENT_ARM, HydraulicParameters
from .pivots import PivotGeometry, pivot_geometry

__all__ = [
    "JOINT_NAMES",
    "MIN_MOMENT_ARM",
    "CavitationState",
    "ChamberPressures",
    "ChamberRates",
    "ChamberVolumes",
    "HydraulicParameters",
    "LumpedTerms",
    "PivotGeometry",
    "PressureRates",
    "ValveFlows",
    "ValveRates",
    "cavitation_split",
    "chamber_derivatives",
    "chamber_volumes",
    "cylinder_length",
    "effective_piston_mass",
    "equilibrium_pressures",
    "friction_torques",
    "hydraulic_natural_frequency",
    "joint_damping",
    "joint_torques",
    "length_and_moment_arm",
    "load_force",
    "lumped_terms",
    "moment_arm",
    "oil_content",
    "pivot_geometry",
    "pivot_length_and_arm",
    "pressure_derivatives",
    "pressure_drops",
    "pressures_in_range",
    "reduced_friction_matrix",
    "supply_flow",
    "valve_derivatives",
    "valve_flows",
]
