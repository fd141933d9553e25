"""The cylinder and valve formulas (Eq. 27, 30, 34-35): the numpy reference of the hydraulics.

Every function is vectorised over the six joints in chain order: array arguments and results
have shape (6,) (:func:`pivot_length_and_arm` broadcasts). The model is DESIGN.md section 5,
summarised in :mod:`exo_pin.hydraulics`. The compiled kernels
(:mod:`exo_pin._kernels.hydraulics`) repeat these formulas operation for operation; this module
stays their independent reference (it computes ``a^2 + b^2`` and the like from the fields,
never from :attr:`~exo_pin.hydraulics.HydraulicParameters.packed`), and
``tests/test_hydraulics.py`` holds each kernel to it. :func:`moment_arm` alone takes a
compiled path for a float64 (6,) input (bit for bit this formula; the controllers call it
every sample).

The hot-path functions do not check their arguments: they are called at 10 kHz. Parameters
are checked once, when a :class:`~exo_pin.hydraulics.HydraulicParameters` is built.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:  # cylinder.py imports nothing of parameters.py at run time (no cycle)
    from .parameters import HydraulicParameters


_N = 6


# ---------------------------------------------------------------------------- results
class ChamberVolumes(NamedTuple):
    """Chamber volumes [m^3], each shape (6,): V1 cap side, V2 rod side."""

    V1: np.ndarray
    V2: np.ndarray


class ChamberPressures(NamedTuple):
    """Chamber pressures [Pa], each shape (6,): P1 cap side, P2 rod side."""

    P1: np.ndarray
    P2: np.ndarray


class ValveFlows(NamedTuple):
    """Valve flows [m^3/s], each shape (6,): Q1 into the cap chamber, Q2 out of the rod chamber."""

    Q1: np.ndarray
    Q2: np.ndarray


class PressureRates(NamedTuple):
    """Time derivatives of the chamber pressures [Pa/s], each shape (6,)."""

    P1_dot: np.ndarray
    P2_dot: np.ndarray


class ChamberRates(NamedTuple):
    """Rates of the chambers' states with cavitation, each shape (6,): P1', P2' [Pa/s] and
    the void volumes' rates V1c', V2c' [m^3/s]."""

    P1_dot: np.ndarray
    P2_dot: np.ndarray
    void1_dot: np.ndarray
    void2_dot: np.ndarray


class CavitationState(NamedTuple):
    """The chambers' states after :func:`cavitation_split`, each shape (6,): pressures P1, P2
    [Pa] (>= P_v) and void volumes void1, void2 [m^3] (>= 0; zero unless P = P_v)."""

    P1: np.ndarray
    P2: np.ndarray
    void1: np.ndarray
    void2: np.ndarray


class ValveRates(NamedTuple):
    """Time derivatives of the valve spool state: x_v' [V/s] and x_v'' [V/s^2], shape (6,)."""

    xdot_v: np.ndarray
    xddot_v: np.ndarray


class LumpedTerms(NamedTuple):
    """The lumped pressure dynamics of Eqs. 34-35, ``P_L' = beta (K_q u - q_v q') + leakage``.

    Attributes:
        K_q: diagonal of the flow gain matrix K_q [m^2/(s V)] (Eq. 35), shape (6,):
            ``k_q A1/V1 sqrt|dP1| + k_q A2/V2 sqrt|dP2|``, dP chosen by the valve sign.
        q_v: diagonal of q_v [m^3/rad] (Eq. 35), shape (6,): ``(A1^2/V1 + A2^2/V2) dx_L/dq``.
        h: diagonal of h, the moment arms dx_L/dq [m/rad] (Eq. 34), shape (6,).
        leakage: the leakage part of P_L' [N/s], shape (6,): the cylinder's
            ``-beta C_t (P1 - P2) (A1/V1 + A2/V2)`` (part of the paper's Delta_4) plus the
            valve's null leakage, :attr:`null_leakage`.
        null_leakage: the valve's null-leakage part of P_L' [N/s], shape (6,):
            ``beta K_c (A1/V1 ((P_s - P1) - (P1 - P_r)) - A2/V2 ((P_s - P2) - (P2 - P_r)))``
            (the valve law C2 inverts, with k_q).
    """

    K_q: np.ndarray
    q_v: np.ndarray
    h: np.ndarray
    leakage: np.ndarray
    null_leakage: np.ndarray


# ---------------------------------------------------------------------------- geometry
def pivot_length_and_arm(a, b, s, phi) -> tuple[np.ndarray, np.ndarray]:
    """Length x_L [m] and moment arm dx_L/dq [m/rad] of a cylinder between two pivots.

    Args:
        a, b: pivot distances from the joint axis on the parent and child link [m].
        s: direction sign (-1 or +1). phi: pivot angle ``phi0 + s q`` [rad].
        Any shapes that broadcast together.

    ``x_L = sqrt(a^2 + b^2 - 2 a b cos phi)``, ``dx_L/dq = s a b sin(phi) / x_L``
    (DESIGN.md section 5; the paper's h, Eq. 34).
    """
    x_L = np.sqrt((a * a + b * b) - (2.0 * a * b) * np.cos(phi))
    return x_L, (s * a * b) * np.sin(phi) / x_L


def length_and_moment_arm(params: HydraulicParameters, q_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x_L [m], dx_L/dq [m/rad]), each shape (6,), at joint angles q_joints [rad] (6,):
    :func:`pivot_length_and_arm` at ``phi = phi0 + s q``."""
    p = params
    phi = p.pivot_angle_offset + p.direction_sign * q_joints
    return pivot_length_and_arm(p.parent_pivot, p.child_pivot, p.direction_sign, phi)


def cylinder_length(params: HydraulicParameters, q_joints: np.ndarray) -> np.ndarray:
    """Pivot-to-pivot cylinder length x_L [m], shape (6,), at joint angles q_joints [rad] (6,).

    ``x_L = sqrt(a^2 + b^2 - 2 a b cos(phi0 + s q))`` (DESIGN.md section 5).
    """
    return length_and_moment_arm(params, q_joints)[0]


def moment_arm(params: HydraulicParameters, q_joints: np.ndarray) -> np.ndarray:
    """Moment arm dx_L/dq [m/rad], shape (6,), at joint angles q_joints [rad] (6,).

    ``dx_L/dq = s a b sin(phi0 + s q) / x_L`` (the paper's h, Eq. 34). Positive when
    increasing q extends the cylinder. A float64 (6,) input takes a compiled path with the
    same operations (:func:`exo_pin._kernels.hydraulics.moment_arms`, bit for bit
    :func:`length_and_moment_arm`; the controllers call this every sample).
    """
    q = q_joints
    if type(q) is np.ndarray and q.shape == (_N,) and q.dtype == np.float64:
        from .._kernels.hydraulics import moment_arms

        if not q.flags.writeable:  # a read-only array is another numba type: compile once
            q = q.copy()
        out = np.empty(_N)
        moment_arms(params.packed, q, out)
        return out
    return length_and_moment_arm(params, q_joints)[1]


def _volumes(p: HydraulicParameters, x_L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = x_L - p.retracted_length  # piston travel [m]
    return p.cap_dead_volume + p.cap_area * y, p.rod_dead_volume + p.rod_side_area * (p.stroke - y)


def chamber_volumes(params: HydraulicParameters, q_joints: np.ndarray) -> ChamberVolumes:
    """Chamber volumes [m^3] at joint angles q_joints [rad] (6,); each result shape (6,).

    ``V1 = V01 + A1 y``, ``V2 = V02 + A2 (stroke - y)`` with ``y = x_L - x_L,min``.
    """
    return ChamberVolumes(*_volumes(params, cylinder_length(params, q_joints)))


# ---------------------------------------------------------------------------- valve
def _signed_sqrt(x: np.ndarray) -> np.ndarray:
    return np.copysign(np.sqrt(np.abs(x)), x)


def pressure_drops(
    params: HydraulicParameters, opening: np.ndarray, P1: np.ndarray, P2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The valve's pressure drops (dP1, dP2) [Pa] of Eq. 27, each shape (6,).

    Args:
        opening: boolean (6,), True where the valve connects the cap chamber to supply (x_v >= 0).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (6,).

    ``dP1 = Ps - P1, dP2 = P2 - Pr`` where ``opening``; ``dP1 = P1 - Pr, dP2 = Ps - P2`` elsewhere.
    """
    p = params
    dP1 = np.where(opening, p.supply_pressure - P1, P1 - p.return_pressure)
    dP2 = np.where(opening, P2 - p.return_pressure, p.supply_pressure - P2)
    return dP1, dP2


def valve_flows(params: HydraulicParameters, x_v: np.ndarray, P1: np.ndarray, P2: np.ndarray) -> ValveFlows:
    """Valve flows Q1 (into the cap chamber) and Q2 (out of the rod chamber) [m^3/s], (6,).

    Args:
        params: the parameters.
        x_v: valve opening [V], shape (6,): the command u when the valve dynamics are off,
            else the spool state; clipped to ``[-voltage_limit, voltage_limit]`` either way.
        P1: cap-side chamber pressure [Pa], shape (6,).
        P2: rod-side chamber pressure [Pa], shape (6,).

    Eq. 27 with a signed square root, ``Q = k_q x_v sign(dP) sqrt(|dP|)``: a pressure beyond
    the port it is connected to reverses the flow. Plus the spool's null leakage (DESIGN.md
    section 5), at any opening: each chamber gains ``K_c (P_s - P) - K_c (P - P_r)`` from the
    supply and return lands (K_c: ``null_flow_pressure_coefficient``), so Q1 gets
    ``+K_c ((P_s - P1) - (P1 - P_r))`` and Q2 (an outflow) ``-K_c ((P_s - P2) - (P2 - P_r))``;
    the load flow ``(Q1 + Q2)/2`` then has ``dQ_L/dP_L = -K_c``.
    """
    p = params
    x_v = np.minimum(np.maximum(x_v, -p.voltage_limit), p.voltage_limit)  # x_v = sat(u)
    dP1, dP2 = pressure_drops(p, x_v >= 0.0, P1, P2)  # Eq. 27
    kx = p.flow_gain * x_v
    Ps, Pr, K_c = p.supply_pressure, p.return_pressure, p.null_flow_pressure_coefficient
    return ValveFlows(
        kx * _signed_sqrt(dP1)
        + K_c * ((Ps - P1) - (P1 - Pr)),  # Eq. 27: Q = k_q x_v sqrt(dP), + null leakage
        kx * _signed_sqrt(dP2) - K_c * ((Ps - P2) - (P2 - Pr)),
    )


def supply_flow(params: HydraulicParameters, x_v: np.ndarray, P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """The flow drawn from the supply line by each valve [m^3/s], shape of ``x_v`` (..., 6).

    Args:
        x_v: valve opening [V], shape (..., 6) (as :func:`valve_flows`; clipped the same way).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (..., 6).

    The supply port feeds the cap chamber where ``x_v >= 0`` (its share of :func:`valve_flows`'s
    Q1) and the rod chamber elsewhere (its share of -Q2), through the same orifice law (Eq. 27),
    plus the null leakage of both supply lands, ``K_c ((P_s - P1) + (P_s - P2))``. Negative where
    a chamber above P_s pushes oil back into the supply. The pump's hydraulic power is
    ``P_s`` times the sum over the valves.
    """
    p = params
    x_v = np.minimum(np.maximum(x_v, -p.voltage_limit), p.voltage_limit)
    opening = x_v >= 0.0
    dP1, dP2 = pressure_drops(p, opening, P1, P2)  # Eq. 27's drops
    dP_supply = np.where(opening, dP1, dP2)  # supply -> the chamber the valve connects to it
    Ps, K_c = p.supply_pressure, p.null_flow_pressure_coefficient
    return np.abs(p.flow_gain * x_v) * _signed_sqrt(dP_supply) + K_c * ((Ps - P1) + (Ps - P2))


def valve_derivatives(
    params: HydraulicParameters, x_v: np.ndarray, xdot_v: np.ndarray, u: np.ndarray
) -> ValveRates:
    """Optional second-order valve: ``x_v'' = omega^2 (sat(u) - x_v) - 2 zeta omega x_v'``.

    Args:
        x_v: spool state [V], shape (6,); xdot_v: its rate [V/s], shape (6,).
        u: valve command [V], shape (6,), saturated at ``voltage_limit``.
    Returns:
        :class:`ValveRates` (x_v' [V/s], x_v'' [V/s^2]).
    """
    p = params
    w = p.valve_natural_frequency
    u_sat = np.minimum(np.maximum(u, -p.voltage_limit), p.voltage_limit)
    return ValveRates(
        np.asarray(xdot_v, dtype=float), w * w * (u_sat - x_v) - 2.0 * p.valve_damping_ratio * w * xdot_v
    )


# ---------------------------------------------------------------------------- pressures
def pressure_derivatives(
    params: HydraulicParameters,
    q_joints: np.ndarray,
    qdot_joints: np.ndarray,
    P1: np.ndarray,
    P2: np.ndarray,
    x_v: np.ndarray,
) -> PressureRates:
    """Chamber pressure rates P1', P2' [Pa/s], each shape (6,) (Eq. 27).

    Args:
        q_joints: joint angles [rad], shape (6,); qdot_joints: joint rates [rad/s], (6,).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (6,).
        x_v: valve opening [V], shape (6,) (see :func:`valve_flows`).

    ``(V1/beta) P1' = -A1 x_L' + Q1 - C_t (P1 - P2)``,
    ``(V2/beta) P2' = A2 x_L' - Q2 + C_t (P1 - P2)``, ``x_L' = (dx_L/dq) q'``.
    Without cavitation (every void empty): :func:`chamber_derivatives` gives the same.
    """
    V1, V2, Qn1, Qn2 = _net_inflows(params, q_joints, qdot_joints, P1, P2, x_v)
    beta = params.bulk_modulus
    return PressureRates(beta / V1 * Qn1, beta / V2 * Qn2)  # Eq. 27, first and second line


def _net_inflows(p: HydraulicParameters, q_joints, qdot_joints, P1, P2, x_v):
    """(V1, V2, net inflow into the cap chamber, net inflow into the rod chamber) [m^3, m^3/s]:
    the brackets of Eq. 27, ``Q1 - A1 x_L' - C_t (P1 - P2)`` and ``A2 x_L' - Q2 + C_t (P1 - P2)``."""
    x_L, h = length_and_moment_arm(p, q_joints)
    V1, V2 = _volumes(p, x_L)
    Q1, Q2 = valve_flows(p, x_v, P1, P2)
    xdot_L = h * qdot_joints  # piston speed [m/s]
    Q_leak = p.leakage_coefficient * (P1 - P2)  # internal leakage, cap -> rod [m^3/s]
    return V1, V2, Q1 - p.cap_area * xdot_L - Q_leak, p.rod_side_area * xdot_L - Q2 + Q_leak


def chamber_derivatives(
    params: HydraulicParameters,
    q_joints: np.ndarray,
    qdot_joints: np.ndarray,
    P1: np.ndarray,
    P2: np.ndarray,
    x_v: np.ndarray,
    void1: np.ndarray,
    void2: np.ndarray,
) -> ChamberRates:
    """Rates of the chamber states with cavitation (DESIGN.md section 5), each shape (6,).

    Args:
        q_joints, qdot_joints, P1, P2, x_v: as :func:`pressure_derivatives`.
        void1, void2: void volumes of the cap and rod chambers [m^3], shape (6,).

    A chamber with an open void (``void > 0``) holds its pressure at P_v and the void absorbs
    the net inflow Q_n of Eq. 27's bracket: ``P' = 0``, ``void' = -Q_n`` (oil flowing in at
    the vapour-pressure density fills it). A chamber without one follows Eq. 27,
    ``P' = beta Q_n / V``, ``void' = 0``. The state stays consistent through
    :func:`cavitation_split` after each integration step.
    """
    V1, V2, Qn1, Qn2 = _net_inflows(params, q_joints, qdot_joints, P1, P2, x_v)
    beta = params.bulk_modulus
    open1, open2 = void1 > 0.0, void2 > 0.0
    return ChamberRates(
        np.where(open1, 0.0, beta / V1 * Qn1),
        np.where(open2, 0.0, beta / V2 * Qn2),
        np.where(open1, -Qn1, 0.0),
        np.where(open2, -Qn2, 0.0),
    )


def oil_content(params: HydraulicParameters, V: np.ndarray, P: np.ndarray, void: np.ndarray) -> np.ndarray:
    """The oil in chambers of volume V [m^3] at pressure P [Pa] with void ``void`` [m^3], as
    the volume it fills at the vapour pressure P_v [m^3] (its mass over the density at P_v).

    With a constant bulk modulus (``beta = rho dP/drho``) the density is
    ``rho_v exp((P - P_v)/beta)``, so the content is ``V exp((P - P_v)/beta) - void``. Eq. 27
    conserves it exactly: ``content' = exp((P - P_v)/beta) Q_in`` (the inflow at the chamber's
    density), and so does a void, ``content' = Q_in`` at P_v.
    """
    return V * np.exp((P - params.vapour_pressure) / params.bulk_modulus) - void


def cavitation_split(
    params: HydraulicParameters,
    q_joints: np.ndarray,
    P1: np.ndarray,
    P2: np.ndarray,
    void1: np.ndarray,
    void2: np.ndarray,
) -> CavitationState:
    """The chambers' consistent state (pressure >= P_v, void >= 0, a void only at P_v) holding
    the same oil (:func:`oil_content`), each shape (6,).

    After an integration step a pressure may have crossed below P_v or a void below zero;
    this maps the oil content ``c`` of each chamber of volume V back: ``c >= V`` is liquid at
    ``P = P_v + beta ln(c / V)`` with no void, ``c < V`` a void ``V - c`` at ``P = P_v``. A
    chamber at or above P_v without a void is returned unchanged (no rounding).
    """
    p = params
    V1, V2 = chamber_volumes(p, q_joints)
    Pv, beta = p.vapour_pressure, p.bulk_modulus
    out = []
    for V, P, void in ((V1, P1, void1), (V2, P2, void2)):
        touched = (P < Pv) | (void != 0.0)
        c = oil_content(p, V, P, void)
        liquid = c >= V
        ratio = np.where(liquid, c / V, 1.0)
        out.append(np.where(touched, np.where(liquid, Pv + beta * np.log(ratio), Pv), P))
        out.append(np.where(touched, np.where(liquid, 0.0, V - c), void))
    return CavitationState(out[0], out[2], out[1], out[3])


def load_force(params: HydraulicParameters, P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """Cylinder load force ``P_L = A1 P1 - A2 P2`` [N], shape (6,), from pressures [Pa] (6,)."""
    return params.cap_area * P1 - params.rod_side_area * P2  # Eq. 34: P_L = A1 x4 - A2 x5


def joint_torques(
    params: HydraulicParameters, q_joints: np.ndarray, P1: np.ndarray, P2: np.ndarray
) -> np.ndarray:
    """Joint torques ``tau = (P1 A1 - P2 A2) dx_L/dq`` [N m], shape (6,) (Eq. 30).

    Args:
        q_joints: joint angles [rad], shape (6,).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (6,).
    """
    return load_force(params, P1, P2) * moment_arm(params, q_joints)  # tau = h P_L


def friction_torques(
    params: HydraulicParameters, q_joints: np.ndarray, qdot_joints: np.ndarray
) -> np.ndarray:
    """Joint torques of the pistons' viscous friction ``-b_v h^2 q'`` [N m], shape (6,).

    The piston force ``-b_v x_L'`` with ``x_L' = h q'`` acts on the joint through the
    moment arm h; it is the paper's ``B q'`` term (Eq. 30) with ``B = b_v h^2``.
    """
    return -joint_damping(params, moment_arm(params, q_joints)) * qdot_joints


def joint_damping(params: HydraulicParameters, h: np.ndarray) -> np.ndarray:
    """Joint damping of the pistons' viscous friction ``B = b_v h^2`` [N m s/rad], shape (6,),
    at moment arms h [m/rad] (6,): the diagonal of the paper's B (Eq. 30)."""
    return params.viscous_friction * h * h


def reduced_friction_matrix(params: HydraulicParameters, h: np.ndarray, S: np.ndarray) -> np.ndarray:
    """The pistons' viscous friction in a phase's reduced coordinates, ``S_j^T diag(b_v h^2) S_j``
    [N m s/rad], shape (k, k).

    Args:
        h: moment arms [m/rad], shape (6,).
        S: the phase's velocity map ``q' = S q'_ind``, shape (nv, k); its last six rows S_j
            are the joints'. C2's ``B q'_r`` term (Eq. 39) is this matrix times ``q'_r``.
    """
    S_j = S[-_N:]
    return (S_j.T * joint_damping(params, h)) @ S_j


def pressures_in_range(params: HydraulicParameters, P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """Boolean mask (6,): both chamber pressures [Pa] within ``[0, P_s + pressure_margin]``.

    A False entry is a fault for the simulator to report (DESIGN.md section 5). With
    cavitation on, the pressures never fall below P_v >= 0 (:func:`cavitation_split`):
    only a pressure above P_s + margin, a true divergence, is a fault then.
    """
    hi = params.supply_pressure + params.pressure_margin
    return (P1 >= 0.0) & (P1 <= hi) & (P2 >= 0.0) & (P2 <= hi)


def equilibrium_pressures(
    params: HydraulicParameters,
    q_joints: np.ndarray,
    tau: np.ndarray,
    mean_pressure: float | None = None,
) -> ChamberPressures:
    """Chamber pressures [Pa] (6,) that produce the joint torques tau [N m] (6,) at q_joints.

    Solves ``A1 P1 - A2 P2 = tau / (dx_L/dq)`` with ``(P1 + P2) / 2 = mean_pressure``
    (default ``(P_s + P_r) / 2``, equal headroom to both ports). Where that pair leaves
    [P_r, P_s], P1 is moved to the nearest value for which both pressures lie in
    [P_r, P_s] and the torque is still met; if the torque needs more than the cylinder
    can give there, both pressures are clipped into [P_r, P_s] and the torque is not met
    (check with :func:`joint_torques`).
    """
    p = params
    Ps, Pr = p.supply_pressure, p.return_pressure
    Pm = 0.5 * (Ps + Pr) if mean_pressure is None else float(mean_pressure)
    A1, A2 = p.cap_area, p.rod_side_area
    F = np.asarray(tau, dtype=float) / moment_arm(p, q_joints)  # required load force P_L [N]
    P1 = (F + 2.0 * A2 * Pm) / (A1 + A2)  # A1 P1 - A2 (2 Pm - P1) = F
    # P2 = (A1 P1 - F) / A2 in [Pr, Ps]  <=>  P1 in [(F + A2 Pr)/A1, (F + A2 Ps)/A1].
    lo = np.maximum(Pr, (F + A2 * Pr) / A1)
    hi = np.minimum(Ps, (F + A2 * Ps) / A1)
    P1 = np.clip(np.minimum(np.maximum(P1, lo), hi), Pr, Ps)
    P2 = np.clip((A1 * P1 - F) / A2, Pr, Ps)
    return ChamberPressures(P1, P2)


def effective_piston_mass(
    params: HydraulicParameters, q_joints: np.ndarray, inertia: np.ndarray
) -> np.ndarray:
    """Mass at the piston [kg] (6,) equivalent to a joint inertia [kg m^2] (6,): ``I / h^2``."""
    h = moment_arm(params, q_joints)
    return np.asarray(inertia, dtype=float) / (h * h)


def hydraulic_natural_frequency(
    params: HydraulicParameters, q_joints: np.ndarray, m_eff: np.ndarray
) -> np.ndarray:
    """Hydraulic natural frequency [rad/s], shape (6,), of a closed-valve cylinder.

    ``omega_h = sqrt(beta (A1^2/V1 + A2^2/V2) / m_eff)`` (DESIGN.md section 5), the oil
    columns acting as springs on the effective mass at the piston ``m_eff`` [kg] (6,);
    for a joint inertia I [kg m^2], ``m_eff = I / (dx_L/dq)^2``
    (:func:`effective_piston_mass`). Valid about a state with ``P_L = 0``.
    """
    p = params
    V1, V2 = _volumes(p, cylinder_length(p, q_joints))
    k_h = p.bulk_modulus * (p.cap_area**2 / V1 + p.rod_side_area**2 / V2)  # oil stiffness [N/m]
    return np.sqrt(k_h / np.asarray(m_eff, dtype=float))


def lumped_terms(
    params: HydraulicParameters,
    q_joints: np.ndarray,
    P1: np.ndarray,
    P2: np.ndarray,
    x_v_sign: np.ndarray,
) -> LumpedTerms:
    """The lumped terms of Eqs. 34-35 at (q, P1, P2) for a valve opening of sign x_v_sign.

    Args:
        q_joints: joint angles [rad], shape (6,).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (6,).
        x_v_sign: shape (6,); only its sign matters (>= 0: supply to the cap chamber), it
            picks the pressure drops of Eq. 27 (the controller passes the sign of Q_Ld).

    With these, ``P_L' = beta (K_q u - q_v q') + leakage`` holds exactly (u within the
    saturation, pressures within [P_r, P_s]); ``leakage`` includes the valve's null leakage
    (K_c, :func:`valve_flows`).
    """
    p = params
    x_L, h = length_and_moment_arm(p, q_joints)
    V1, V2 = _volumes(p, x_L)
    A1, A2 = p.cap_area, p.rod_side_area
    dP1, dP2 = pressure_drops(p, np.asarray(x_v_sign) >= 0.0, P1, P2)  # Eq. 27
    K_q = p.flow_gain * (A1 / V1 * np.sqrt(np.abs(dP1)) + A2 / V2 * np.sqrt(np.abs(dP2)))  # Eq. 35
    q_v = (A1 * A1 / V1 + A2 * A2 / V2) * h  # Eq. 35
    leakage = -p.bulk_modulus * p.leakage_coefficient * (P1 - P2) * (A1 / V1 + A2 / V2)
    Ps, Pr, K_c = p.supply_pressure, p.return_pressure, p.null_flow_pressure_coefficient
    null = p.bulk_modulus * (K_c * (A1 / V1 * ((Ps - P1) - (P1 - Pr)) - A2 / V2 * ((Ps - P2) - (P2 - Pr))))
    return LumpedTerms(K_q, q_v, h, leakage + null, null)
