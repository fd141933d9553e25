"""Why C1's derivative gain destabilises the plant: the closed loop's modes, linearised.

Left support at the Set 1 stance (no human), the plant of models/hydraulics.toml held at rest,
C1's proportional and derivative terms (Eq. 50) acting through its velocity estimate (the
filtered difference, here its continuous form ``v_hat' = w_c (q' - v_hat)``, w_c = 2 pi 50 Hz)
and the valve (x_v = u). For each K_d: the closed loop's least damped modes (frequency,
damping ratio, the joint that moves most). Prints a table; docs/tuning.md quotes it.

    PYTHONPATH=. python scripts/c1_derivative_modes.py
"""

from __future__ import annotations

import math

import numpy as np

import exo_pin
from exo_pin import hydraulics as hy
from exo_pin import phases, sim
from exo_pin.linearisation import linearise, resting_state

JOINTS = ("l_ankle", "l_knee", "l_hip", "r_hip", "r_knee", "r_ankle")


def closed_loop(A, B, sign, kp, kd, wc=2 * math.pi * 50.0):
    """[plant (24), v_hat (6)] with u = sign (-kp dq - kd v_hat)."""
    n = 30
    Acl = np.zeros((n, n))
    Acl[:24, :24] = A
    K = np.zeros((6, n))
    K[:, :6] = -np.diag(sign * kp)
    K[:, 24:] = -np.diag(sign * kd)
    Acl[:24] += B @ K
    Acl[24:, 6:12] = wc * np.eye(6)  # v_hat' = wc (q' - v_hat)
    Acl[24:, 24:] = -wc * np.eye(6)
    return Acl


def main() -> None:
    exo = exo_pin.ExoModel.from_urdf()
    hyd = hy.HydraulicParameters.from_toml()
    plant = sim.Plant(exo, hyd, phases.LSP, backend="reference")
    q = exo.configuration(exo_pin.joints_from_paper([-2.0, 0.5, -0.3, 0.3, -0.5, 2.0]))
    rest = resting_state(plant, q)
    lin = linearise(plant, rest.state, rest.command)
    A, B = lin.A, lin.B
    sign = np.sign(hy.moment_arm(hyd, q[3:]))
    kp = np.full(6, 40.0)
    print("K_d [V s/rad]           least damped modes: frequency [Hz], damping ratio, joint")
    for label, kd in (
        ("0", np.zeros(6)),
        ("0.1", np.full(6, 0.1)),
        ("0.3", np.full(6, 0.3)),
        ("1", np.full(6, 1.0)),
        ("paper (30,30,20,20,15,15)", np.array([30.0, 30.0, 20.0, 20.0, 15.0, 15.0])),
    ):
        lam, V = np.linalg.eig(closed_loop(A, B, sign, kp, kd))
        osc = [i for i in range(lam.size) if lam[i].imag > 1.0]
        osc.sort(key=lambda i: -lam[i].real / abs(lam[i]))
        parts = []
        for i in osc[:3]:
            j = int(np.argmax(np.abs(V[6:12, i])))  # the joint whose rate moves most
            parts.append(
                f"{abs(lam[i]) / (2 * math.pi):6.1f} Hz, {-lam[i].real / abs(lam[i]):+.3f}, {JOINTS[j]}"
            )
        print(f"{label:24s} " + " | ".join(parts))


def filter_role() -> None:
    """The same closed loop with the paper's K_d and the velocity filter at 50, 500, 5000 Hz."""
    exo = exo_pin.ExoModel.from_urdf()
    hyd = hy.HydraulicParameters.from_toml()
    plant = sim.Plant(exo, hyd, phases.LSP, backend="reference")
    q = exo.configuration(exo_pin.joints_from_paper([-2.0, 0.5, -0.3, 0.3, -0.5, 2.0]))
    rest = resting_state(plant, q)
    lin = linearise(plant, rest.state, rest.command)
    A, B = lin.A, lin.B
    sign = np.sign(hy.moment_arm(hyd, q[3:]))
    kd = np.array([30.0, 30.0, 20.0, 20.0, 15.0, 15.0])
    for f_c in (50.0, 500.0, 5000.0):
        lam = np.linalg.eigvals(closed_loop(A, B, sign, np.full(6, 40.0), kd, 2 * math.pi * f_c))
        worst = lam[int(np.argmax(lam.real))]
        print(
            f"paper K_d, velocity filter {f_c:6.0f} Hz: largest real part {worst.real:+9.1f} 1/s at {abs(worst.imag) / (2 * math.pi):.0f} Hz"
        )


if __name__ == "__main__":
    main()
    filter_role()
