"""Kernels of the hydraulic cylinders (Eq. 27, 30, 34-35): each formula once, for every compiled path.

The plant's stage (:mod:`exo_pin._kernels.plant`), C2's tick (:mod:`exo_pin._kernels.arc`) and
:func:`exo_pin.hydraulics.moment_arm` call these; nothing else in the kernels re-derives a
cylinder formula. The per-joint functions take the packed parameters ``hp``
(:attr:`exo_pin.hydraulics.HydraulicParameters.packed`, read here by the layout's names
``ROW_*``, ``COL_*`` of :mod:`exo_pin.hydraulics.parameters` only), the joint index ``j`` and
scalars, and return scalars (no allocation). They are kernels of their own, and LLVM inlines
them into every caller: the module passes run over the whole call tree at the entry on top
(:mod:`exo_pin._kernels.jit`), where no call to one of them is left in the compiled loop's
code. (They were numba-level ``inline="always"`` before, which copies and retypes the
function's IR at each call site: the plant's step took 10.6-12.7 s of CPU to compile, against
10.3-11.2 s now, four interleaved runs each, for the same results and a closed-loop step the
same within the noise.) The operations stay the same, so inlining changes no result.

Their reference is the numpy of :mod:`exo_pin.hydraulics.cylinder`; operations are written in
its order, so that the results agree bit for bit, and ``tests/test_hydraulics.py`` holds each
kernel to it (the map: :data:`exo_pin._kernels.KERNELS`). One exception, kept from the fused C2
tick: :func:`reduced_friction` forms ``S_a b_v h h S_b`` left to right, where the numpy
reference multiplies ``S^T diag(b_v h^2)`` by S; they agree to round-off (1e-12), not bit for bit.
"""

from __future__ import annotations

import math

from ..hydraulics.parameters import (
    COL_BETA,
    COL_CAVITATION_ON,
    COL_OMEGA_V,
    COL_P_RETURN,
    COL_P_SUPPLY,
    COL_P_VAPOUR,
    COL_U_LIMIT,
    COL_ZETA_V,
    ROW_AB2,
    ROW_CAP_AREA,
    ROW_CAVITATION,
    ROW_KC,
    ROW_KQ,
    ROW_LEAK,
    ROW_PHI0,
    ROW_ROD_AREA,
    ROW_SAB,
    ROW_SCALARS,
    ROW_SIGN,
    ROW_STROKE,
    ROW_TWO_AB,
    ROW_V01,
    ROW_V02,
    ROW_VISC,
    ROW_XMIN,
)
from .jit import entry, kernel


# ----------------------------------------------------------------------------- geometry
@kernel
def length_and_arm(hp, j, q):
    """(x_L [m], dx_L/dq [m/rad]) of joint j at angle q [rad]:
    ``x_L = sqrt(a^2 + b^2 - 2 a b cos phi)``, ``h = s a b sin(phi) / x_L``, ``phi = phi0 + s q``."""
    phi = hp[ROW_PHI0, j] + hp[ROW_SIGN, j] * q
    x_L = math.sqrt(hp[ROW_AB2, j] - hp[ROW_TWO_AB, j] * math.cos(phi))
    return x_L, hp[ROW_SAB, j] * math.sin(phi) / x_L


@kernel
def chamber_volumes(hp, j, x_L):
    """(V1, V2) [m^3] of joint j at cylinder length x_L [m]: ``V1 = V01 + A1 y``,
    ``V2 = V02 + A2 (stroke - y)``, ``y = x_L - x_L,min``."""
    y = x_L - hp[ROW_XMIN, j]  # piston travel [m]
    return hp[ROW_V01, j] + hp[ROW_CAP_AREA, j] * y, hp[ROW_V02, j] + hp[ROW_ROD_AREA, j] * (
        hp[ROW_STROKE, j] - y
    )


@entry
def moment_arms(hp, q, out):
    """:func:`exo_pin.hydraulics.moment_arm`: dx_L/dq [m/rad] at joint angles q [rad] (6,) into out (6,)."""
    for j in range(out.shape[0]):
        out[j] = length_and_arm(hp, j, q[j])[1]


# ----------------------------------------------------------------------------- forces
@kernel
def load_force(hp, j, P1, P2):
    """``P_L = A1 P1 - A2 P2`` [N] of joint j at chamber pressures P1, P2 [Pa] (Eq. 34)."""
    return hp[ROW_CAP_AREA, j] * P1 - hp[ROW_ROD_AREA, j] * P2


@kernel
def joint_damping(hp, j, h):
    """``B = b_v h^2`` [N m s/rad] of joint j at moment arm h [m/rad] (Eq. 30)."""
    return hp[ROW_VISC, j] * h * h


@kernel
def reduced_friction(hp, h, S, Fr):
    """``Fr = S_j^T diag(b_v h^2) S_j`` [N m s/rad] into Fr (k, k); h (6,) moment arms [m/rad],
    S (nv, k) a phase's velocity map, S_j its last six (joint) rows. Each term is formed
    ``S_a b_v h h S_b`` left to right (see the module docstring)."""
    k = Fr.shape[0]
    first = S.shape[0] - 6
    for a in range(k):
        for b in range(k):
            acc = 0.0
            for j in range(6):
                acc += S[first + j, a] * hp[ROW_VISC, j] * h[j] * h[j] * S[first + j, b]
            Fr[a, b] = acc


# ----------------------------------------------------------------------------- valve
@kernel
def saturate(x, limit):
    """``sat(x)`` into [-limit, limit] (limit > 0); NaN stays NaN, as with np.minimum/np.maximum."""
    if x > limit:
        return limit
    if x < -limit:
        return -limit
    return x


@kernel
def pressure_drops(opening, P1, P2, Ps, Pr):
    """Eq. 27's (dP1, dP2) [Pa]: ``(Ps - P1, P2 - Pr)`` when ``opening`` (x_v >= 0), else
    ``(P1 - Pr, Ps - P2)``."""
    if opening:
        return Ps - P1, P2 - Pr
    return P1 - Pr, Ps - P2


@kernel
def signed_sqrt(x):
    """``sign(x) sqrt(|x|)``."""
    return math.copysign(math.sqrt(abs(x)), x)


@kernel
def valve_flows(hp, j, x_v, P1, P2):
    """(Q1, Q2) [m^3/s] of joint j's valve at opening x_v [V] (clipped to the voltage limit) and
    pressures P1, P2 [Pa]: Eq. 27 with a signed square root, ``Q = k_q x_v sign(dP) sqrt|dP|``,
    plus the null leakage ``+-K_c ((P_s - P) - (P - P_r))``."""
    xv = saturate(x_v, hp[ROW_SCALARS, COL_U_LIMIT])  # x_v = sat(u)
    Ps = hp[ROW_SCALARS, COL_P_SUPPLY]
    Pr = hp[ROW_SCALARS, COL_P_RETURN]
    dP1, dP2 = pressure_drops(xv >= 0.0, P1, P2, Ps, Pr)
    kx = hp[ROW_KQ, j] * xv
    K_c = hp[ROW_KC, j]
    return (
        kx * signed_sqrt(dP1) + K_c * ((Ps - P1) - (P1 - Pr)),
        kx * signed_sqrt(dP2) - K_c * ((Ps - P2) - (P2 - Pr)),
    )


@kernel
def lumped_flow_gain(hp, j, V1, V2, dP1, dP2):
    """Eq. 35's K_q [m^2/(s V)] of joint j: ``k_q (A1/V1 sqrt|dP1| + A2/V2 sqrt|dP2|)``."""
    return hp[ROW_KQ, j] * (
        hp[ROW_CAP_AREA, j] / V1 * math.sqrt(abs(dP1)) + hp[ROW_ROD_AREA, j] / V2 * math.sqrt(abs(dP2))
    )


@kernel
def lumped_displacement(hp, j, V1, V2, h):
    """Eq. 35's q_v [m^3/rad] of joint j: ``(A1^2/V1 + A2^2/V2) h``."""
    A1 = hp[ROW_CAP_AREA, j]
    A2 = hp[ROW_ROD_AREA, j]
    return (A1 * A1 / V1 + A2 * A2 / V2) * h


@kernel
def lumped_null_leakage(hp, j, V1, V2, P1, P2):
    """The valve's null-leakage part of P_L' [N/s] of joint j (``LumpedTerms.null_leakage``):
    ``beta K_c (A1/V1 ((P_s - P1) - (P1 - P_r)) - A2/V2 ((P_s - P2) - (P2 - P_r)))``."""
    Ps = hp[ROW_SCALARS, COL_P_SUPPLY]
    Pr = hp[ROW_SCALARS, COL_P_RETURN]
    a1 = hp[ROW_CAP_AREA, j] / V1
    a2 = hp[ROW_ROD_AREA, j] / V2
    return hp[ROW_SCALARS, COL_BETA] * (
        hp[ROW_KC, j] * (a1 * ((Ps - P1) - (P1 - Pr)) - a2 * ((Ps - P2) - (P2 - Pr)))
    )


# ----------------------------------------------------------------------------- rates
@kernel
def net_inflows(hp, j, Q1, Q2, xdot_L, P1, P2):
    """(cap, rod) net inflows [m^3/s] of joint j's chambers, Eq. 27's brackets:
    ``Q1 - A1 x_L' - C_t (P1 - P2)`` and ``A2 x_L' - Q2 + C_t (P1 - P2)``."""
    Q_leak = hp[ROW_LEAK, j] * (P1 - P2)  # internal leakage, cap -> rod [m^3/s]
    return Q1 - hp[ROW_CAP_AREA, j] * xdot_L - Q_leak, hp[ROW_ROD_AREA, j] * xdot_L - Q2 + Q_leak


@kernel
def pressure_rates(hp, j, V1, V2, Q1, Q2, xdot_L, P1, P2):
    """(P1', P2') [Pa/s] of joint j (Eq. 27): ``(V1/beta) P1' = Q1 - A1 x_L' - C_t (P1 - P2)``,
    ``(V2/beta) P2' = A2 x_L' - Q2 + C_t (P1 - P2)``; xdot_L the piston speed [m/s]."""
    beta = hp[ROW_SCALARS, COL_BETA]
    Qn1, Qn2 = net_inflows(hp, j, Q1, Q2, xdot_L, P1, P2)
    return beta / V1 * Qn1, beta / V2 * Qn2


@kernel
def chamber_rate(beta, V, Q_net, void):
    """(P' [Pa/s], void' [m^3/s]) of one chamber of volume V [m^3] with net inflow Q_net
    [m^3/s]: ``(0, -Q_net)`` with an open void (void > 0, the pressure held at P_v), else
    ``(beta Q_net / V, 0)`` (Eq. 27)."""
    if void > 0.0:
        return 0.0, -Q_net
    return beta / V * Q_net, 0.0


@kernel
def split_chamber(V, P, void, Pv, beta):
    """One chamber's consistent (P [Pa], void [m^3]) holding the same oil content
    ``V exp((P - P_v)/beta) - void`` (:func:`exo_pin.hydraulics.cavitation_split`)."""
    if not (P < Pv or void != 0.0):
        return P, void
    c = V * math.exp((P - Pv) / beta) - void
    if c >= V:
        return Pv + beta * math.log(c / V), 0.0
    return Pv, V - c


@kernel
def hydraulic_rhs(hp, q, v, P1, P2, x_v, tau, P1_dot, P2_dot):
    """Cylinder torques and chamber pressure rates of the six joints (Eq. 27, Eq. 30).

    Args:
        hp: the packed parameters (15, 6). q, v: joint angles [rad] and rates [rad/s], (6,).
        P1, P2: chamber pressures [Pa], (6,). x_v: valve opening [V], (6,), clipped here.
    Writes:
        tau (6,): ``(A1 P1 - A2 P2) h - b_v h^2 q'`` [N m] (``joint_torques +
        friction_torques``); P1_dot, P2_dot (6,) [Pa/s] (``pressure_derivatives``).
    """
    for j in range(6):
        x_L, h = length_and_arm(hp, j, q[j])
        V1, V2 = chamber_volumes(hp, j, x_L)
        tau[j] = load_force(hp, j, P1[j], P2[j]) * h - joint_damping(hp, j, h) * v[j]
        Q1, Q2 = valve_flows(hp, j, x_v[j], P1[j], P2[j])
        P1_dot[j], P2_dot[j] = pressure_rates(hp, j, V1, V2, Q1, Q2, h * v[j], P1[j], P2[j])


@kernel
def cavitating_rhs(hp, q, v, P1, P2, x_v, void1, void2, tau, P1_dot, P2_dot, void1_dot, void2_dot):
    """:func:`hydraulic_rhs` with the chambers' void volumes void1, void2 [m^3] (6,): writes
    tau, P1_dot, P2_dot and the voids' rates void1_dot, void2_dot [m^3/s] (6,)
    (``chamber_derivatives``)."""
    beta = hp[ROW_SCALARS, COL_BETA]
    for j in range(6):
        x_L, h = length_and_arm(hp, j, q[j])
        V1, V2 = chamber_volumes(hp, j, x_L)
        tau[j] = load_force(hp, j, P1[j], P2[j]) * h - joint_damping(hp, j, h) * v[j]
        Q1, Q2 = valve_flows(hp, j, x_v[j], P1[j], P2[j])
        Qn1, Qn2 = net_inflows(hp, j, Q1, Q2, h * v[j], P1[j], P2[j])
        P1_dot[j], void1_dot[j] = chamber_rate(beta, V1, Qn1, void1[j])
        P2_dot[j], void2_dot[j] = chamber_rate(beta, V2, Qn2, void2[j])


@kernel
def cavitation_step(hp, q, P1, P2, void1, void2):
    """In place, after an integration step: each chamber's (P, void) made consistent at joint
    angles q [rad] (6,) (``cavitation_split``): pressures >= P_v, voids >= 0."""
    Pv = hp[ROW_CAVITATION, COL_P_VAPOUR]
    beta = hp[ROW_SCALARS, COL_BETA]
    for j in range(6):
        V1, V2 = chamber_volumes(hp, j, length_and_arm(hp, j, q[j])[0])
        P1[j], void1[j] = split_chamber(V1, P1[j], void1[j], Pv, beta)
        P2[j], void2[j] = split_chamber(V2, P2[j], void2[j], Pv, beta)


@kernel
def cavitation_on(hp):
    """Whether the chambers cavitate (the packed switch, ``HydraulicParameters.cavitation``)."""
    return hp[ROW_CAVITATION, COL_CAVITATION_ON] != 0.0


@kernel
def valve_rhs(hp, x_v, xdot_v, u, xdot_out, xddot_out):
    """Second-order valve (all (6,)): ``x_v'' = w^2 (sat(u) - x_v) - 2 zeta w x_v'`` [V/s^2]."""
    lim = hp[ROW_SCALARS, COL_U_LIMIT]
    w = hp[ROW_SCALARS, COL_OMEGA_V]
    z = hp[ROW_SCALARS, COL_ZETA_V]
    for j in range(6):
        xdot_out[j] = xdot_v[j]
        xddot_out[j] = w * w * (saturate(u[j], lim) - x_v[j]) - 2.0 * z * w * xdot_v[j]
