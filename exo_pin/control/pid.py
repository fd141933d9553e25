"""C1: decentralised PID with velocity feed-forward on all six valves (paper Eq. 50).

``u = s ⊙ (-K_p z2 - K_I ∫ z2 dt - K_d z2' + V_f q_d')`` with ``z2 = q - q_d`` on the six
joints. ``z2'`` uses a filtered difference of the measured joints (velocities are not
measured; DESIGN.md section 7) unless the simulation feeds the true velocity. The desired
values of dependent joints come from closure (the desired motion carries all nine
coordinates).

``s`` is each cylinder's direction: the sign of its moment arm ``dx_L/dq``. A positive
valve voltage extends the cylinder; whether that increases or decreases the joint angle
depends on how the cylinder is mounted, which the paper leaves implicit (its Eq. 50 assumes
a positive voltage moves the joint positively).

Default gains are the paper's (§4.1): left support K_p = 10, K_I = 10,
K_d = (30, 30, 20, 20, 15, 15), V_f = 0.1; double support the same but K_d = (30, 30, 20,
20, 30, 30) [V/rad, V/(rad s), V s/rad, V s/rad].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .. import _validate
from ..hydraulics import moment_arm
from .controller import ControllerContext, DesiredMotion, Measurement
from .differentiator import FilteredDifference

__all__ = ["PIDGains", "PIDLowLevel"]


@dataclass(frozen=True)
class PIDGains:
    """C1 gains per joint (6,): kp [V/rad], ki [V/(rad s)], kd [V s/rad], vf [V s/rad]."""

    kp: tuple[float, ...] = (10.0,) * 6
    ki: tuple[float, ...] = (10.0,) * 6
    kd: tuple[float, ...] = (30.0, 30.0, 20.0, 20.0, 15.0, 15.0)
    vf: tuple[float, ...] = (0.1,) * 6
    velocity_filter_hz: float = 50.0

    def __post_init__(self):
        _validate.gains("PIDGains", "kp", self.kp, size=6, allow_zero=False)
        for name in ("ki", "kd", "vf"):
            _validate.gains("PIDGains", name, getattr(self, name), size=6)
        _validate.gains("PIDGains", "velocity_filter_hz", self.velocity_filter_hz, allow_zero=False)

    @classmethod
    def paper(cls, phase_name: str) -> PIDGains:
        """The paper's C1 gains for ``"LSP"`` (single support) or ``"DSP"`` (double support)."""
        if phase_name.upper() == "DSP":
            return cls(kd=(30.0, 30.0, 20.0, 20.0, 30.0, 30.0))
        return cls()


class PIDLowLevel:
    """C1 (Eq. 50) as a low-level controller of :class:`~exo_pin.control.controller.CascadeController`."""

    name = "C1"

    def __init__(self, gains: PIDGains | None = None):
        self.gains = gains or PIDGains()
        g = self.gains
        self.kp, self.ki, self.kd, self.vf = (np.array(x, dtype=float) for x in (g.kp, g.ki, g.kd, g.vf))
        self._u = np.zeros(6)
        self._z2 = np.zeros(6)

    def reset(self, context: ControllerContext) -> None:
        self.params = context.hydraulics
        self.dt = context.dt
        q = context.measurement.q[3:]
        self._diff = FilteredDifference(6, self.dt, 2 * np.pi * self.gains.velocity_filter_hz)
        self._diff.reset(q)
        self._integral = np.zeros(6)
        self.limit = self.params.voltage_limit

    def command(self, t: float, measurement: Measurement, desired: DesiredMotion) -> np.ndarray:
        q = measurement.q[3:]
        qd = self._diff.update(q) if measurement.v is None else measurement.v[3:]
        z2 = q - desired.q[3:]
        z2_dot = qd - desired.v[3:]
        self._integral += self.dt * z2
        s = np.sign(moment_arm(self.params, q))  # a positive voltage extends the cylinder
        u = s * (
            -self.kp * z2 - self.ki * self._integral - self.kd * z2_dot + self.vf * desired.v[3:]
        )  # Eq. 50
        np.clip(u, -self.limit, self.limit, out=self._u)
        self._z2 = z2
        return self._u

    def signals(self) -> Mapping[str, np.ndarray]:
        return {"tracking_error": self._z2}
