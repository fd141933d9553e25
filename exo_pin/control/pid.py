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

Two options beyond the paper's constant gains (both off by default, see :class:`PIDGains`):
a cylinder-based velocity feed-forward (the voltage whose nominal flow moves each cylinder at
the desired speed), and flow-normalised gains (Eq. 50 with each joint's gains scheduled by
its cylinder's inverse velocity gain). The second matters in double support: there six
PIDs act on a 3-DoF closed chain, and unless they ask their cylinders for compatible piston
speeds the chain's internal load builds until a chamber empties.

Default gains are the paper's (§4.1): left support K_p = 10, K_I = 10,
K_d = (30, 30, 20, 20, 15, 15), V_f = 0.1; double support the same but K_d = (30, 30, 20,
20, 30, 30) [V/rad, V/(rad s), V s/rad, V s/rad]. The gains may be one set or a mapping
phase name -> set (``"default"`` for the phases not named), as the paper's own C1 gains
differ between single and double support.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .. import _validate
from ..exceptions import ParameterError
from ..hydraulics import moment_arm
from .controller import ControllerContext, DesiredMotion, Measurement
from .differentiator import FilteredDifference

__all__ = ["PIDGains", "PIDLowLevel"]


@dataclass(frozen=True)
class PIDGains:
    """C1 gains per joint (6,): kp [V/rad], ki [V/(rad s)], kd [V s/rad], vf [V s/rad].

    Attributes:
        kp, ki, kd, vf: Eq. 50's gains, one value or six.
        velocity_filter_hz: bandwidth of the filtered difference that estimates the joint
            velocities [Hz].
        flow_feedforward: [-] scales a cylinder-based velocity feed-forward added to Eq. 50:
            ``u_ff = A x_d' / (k_q sqrt((P_s - P_r) / 2))`` with ``x_d' = (dx_L/dq) q_d'`` the
            desired piston speed and ``A`` the cap area when extending, the rod-side area when
            retracting (0: off, as in the paper; 1: the nominal inverse of the valve's flow gain).
        flow_normalized: when True, Eq. 50's bracket is a joint-velocity command
            ``w = -kp z2 - ki int z2 - kd z2' + vf q_d'`` [rad/s] (so kp [1/s], ki [1/s^2],
            kd [-], vf [-]) and each valve gets the voltage whose nominal flow moves its
            cylinder at ``(dx_L/dq) w`` (the same conversion as the feed-forward): Eq. 50 with
            diagonal gains scheduled by each cylinder's inverse velocity gain. Excludes
            ``flow_feedforward`` (``vf`` plays its part).
    """

    kp: tuple[float, ...] = (10.0,) * 6
    ki: tuple[float, ...] = (10.0,) * 6
    kd: tuple[float, ...] = (30.0, 30.0, 20.0, 20.0, 15.0, 15.0)
    vf: tuple[float, ...] = (0.1,) * 6
    velocity_filter_hz: float = 50.0
    flow_feedforward: float = 0.0
    flow_normalized: bool = False

    def __post_init__(self):
        _validate.gains("PIDGains", "kp", self.kp, size=6, allow_zero=False)
        for name in ("ki", "kd", "vf"):
            _validate.gains("PIDGains", name, getattr(self, name), size=6)
        _validate.gains("PIDGains", "velocity_filter_hz", self.velocity_filter_hz, allow_zero=False)
        _validate.gains("PIDGains", "flow_feedforward", self.flow_feedforward)
        if not isinstance(self.flow_normalized, bool):
            raise ParameterError(
                f"PIDGains.flow_normalized: expected true or false, got {self.flow_normalized!r}"
            )
        if self.flow_normalized and self.flow_feedforward:
            raise ParameterError(
                "PIDGains.flow_feedforward: expected 0 with flow_normalized (vf is the feed-forward then), "
                f"got {self.flow_feedforward!r}"
            )

    @classmethod
    def paper(cls, phase_name: str) -> PIDGains:
        """The paper's C1 gains for ``"LSP"`` (single support) or ``"DSP"`` (double support)."""
        if phase_name.upper() == "DSP":
            return cls(kd=(30.0, 30.0, 20.0, 20.0, 30.0, 30.0))
        return cls()


class PIDLowLevel:
    """C1 (Eq. 50) as a low-level controller of :class:`~exo_pin.control.controller.CascadeController`.

    Args:
        gains: one :class:`PIDGains`, or a mapping phase name -> gains with ``"default"``
            for the phases not named (default: the paper's left-support set everywhere).
    """

    name = "C1"

    def __init__(self, gains: PIDGains | Mapping[str, PIDGains] | None = None):
        table = gains if isinstance(gains, Mapping) else {"default": gains or PIDGains()}
        if "default" not in table:
            table = {**table, "default": PIDGains()}
        self._gain_table = dict(table)
        self._u = np.zeros(6)
        self._z2 = np.zeros(6)
        self._phase_name = None

    @property
    def gains(self) -> PIDGains:
        """The gains in use (the current phase's)."""
        return self._gain_table.get(self._phase_name, self._gain_table["default"])

    def _use(self, phase_name: str | None) -> None:
        self._phase_name = phase_name
        g = self.gains
        self.kp, self.ki, self.kd, self.vf = (np.array(x, dtype=float) for x in (g.kp, g.ki, g.kd, g.vf))

    def reset(self, context: ControllerContext) -> None:
        self.params = p = context.hydraulics
        self.dt = context.dt
        self._use(context.phase.name)
        q = context.measurement.q[3:]
        self._diff = FilteredDifference(6, self.dt, 2 * np.pi * self.gains.velocity_filter_hz)
        v0 = context.initial_velocity
        self._diff.reset(q, None if v0 is None else np.asarray(v0, dtype=float)[3:])
        self._integral = np.zeros(6)
        self.limit = p.voltage_limit
        # Volts per (m/s) of piston speed at the nominal valve pressure drop (P_s - P_r) / 2.
        nominal = p.flow_gain * np.sqrt(0.5 * (p.supply_pressure - p.return_pressure))
        self._v_extend = p.cap_area / nominal
        self._v_retract = p.rod_side_area / nominal

    def _volts_for_speed(self, xL_dot: np.ndarray) -> np.ndarray:
        """Voltages whose nominal flows move the cylinders at xL_dot [m/s] (6,)."""
        return np.where(xL_dot > 0.0, self._v_extend, self._v_retract) * xL_dot

    def command(self, t: float, measurement: Measurement, desired: DesiredMotion) -> np.ndarray:
        phase_name = measurement.phase.name if measurement.phase is not None else None
        if phase_name != self._phase_name and phase_name is not None:
            self._use(phase_name)  # the integrator and the filter carry over (bumpless)
        g = self.gains
        q = measurement.q[3:]
        qd = self._diff.update(q) if measurement.v is None else measurement.v[3:]
        z2 = q - desired.q[3:]
        z2_dot = qd - desired.v[3:]
        self._integral += self.dt * z2
        arm = moment_arm(self.params, q)
        w = -self.kp * z2 - self.ki * self._integral - self.kd * z2_dot + self.vf * desired.v[3:]  # Eq. 50
        if g.flow_normalized:
            u = self._volts_for_speed(arm * w)
        else:
            u = np.sign(arm) * w  # a positive voltage extends the cylinder
            if g.flow_feedforward:
                u += g.flow_feedforward * self._volts_for_speed(arm * desired.v[3:])
        np.clip(u, -self.limit, self.limit, out=self._u)
        self._z2 = z2
        return self._u

    def kernel_state(self):
        """C1's gains and states for :func:`exo_pin._kernels.loop.cascade_tick` (the compiled
        loop, :mod:`exo_pin.compiled_loop`): (gains (4, 6) kp, ki, kd, vf; the packed
        hydraulics; the filtered difference's rate and previous sample, the integral (updated
        in place); a tracking-error buffer; [a, (1 - a) / dt, dt, voltage limit, flow
        feed-forward, flow-normalised]; the volts per piston speed extending and retracting),
        or None before reset."""
        if getattr(self, "_diff", None) is None:
            return None
        g = self.gains
        a = self._diff.alpha
        consts = np.array(
            [a, (1.0 - a) / self.dt, self.dt, self.limit, g.flow_feedforward, float(g.flow_normalized)]
        )
        ext = np.broadcast_to(np.asarray(self._v_extend, dtype=float), (6,)).copy()
        ret = np.broadcast_to(np.asarray(self._v_retract, dtype=float), (6,)).copy()
        gains = np.ascontiguousarray(np.stack([self.kp, self.ki, self.kd, self.vf]))
        return (
            gains, self.params.packed, self._diff.v, self._diff.x_prev, self._integral, self._z2.copy(),
            consts, ext, ret,
        )  # fmt: skip

    def kernel_synced(self, state, u: np.ndarray) -> None:
        """Take back the tracking error and the command after the compiled loop ran."""
        self._z2 = state[5].copy()
        self._u[:] = u

    def signals(self) -> Mapping[str, np.ndarray]:
        return {"tracking_error": self._z2}
