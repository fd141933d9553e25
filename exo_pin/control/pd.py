"""A simple joint-space PD controller on the valve voltages, to exercise the simulator.

``u = Kp (q_d - q) + Kd (q_d' - q'_est) + Kff q_d'`` on the six joints [V], with q'_est a
filtered difference (or the true velocity when the simulation feeds it). Not one of the
paper's controllers; see :mod:`exo_pin.control.pid` (C1) and :mod:`exo_pin.control.arc` (C2).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from .controller import ControllerContext, Measurement
from .differentiator import FilteredDifference


class JointPDController:
    """PD on the six joints with velocity feed-forward.

    Args:
        reference: ``t -> (q_d (6,), qd_d (6,))`` desired joint angles [rad] and rates [rad/s];
            None holds the initial joint angles.
        kp: proportional gain [V/rad], scalar or (6,).
        kd: derivative gain [V s/rad], scalar or (6,).
        kff: velocity feed-forward [V s/rad], scalar or (6,).
    """

    name = "PD"

    def __init__(
        self,
        reference: Callable[[float], tuple[np.ndarray, np.ndarray]] | None = None,
        kp=20.0,
        kd=0.5,
        kff=0.0,
    ):
        self.reference = reference
        self.kp = np.broadcast_to(np.asarray(kp, dtype=float), (6,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=float), (6,)).copy()
        self.kff = np.broadcast_to(np.asarray(kff, dtype=float), (6,)).copy()
        self._q_hold = np.zeros(6)
        self._u = np.zeros(6)
        self._q_d = np.zeros(6)

    def reset(self, context: ControllerContext) -> None:
        q = context.measurement.q[3:]
        self._q_hold = q.copy()
        self._diff = FilteredDifference(6, context.dt)
        self._diff.reset(q)

    def step(self, t: float, measurement: Measurement) -> np.ndarray:
        q = measurement.q[3:]
        v_est = self._diff.update(q) if measurement.v is None else measurement.v[3:]
        if self.reference is None:
            q_d, qd_d = self._q_hold, 0.0
        else:
            q_d, qd_d = self.reference(t)
        self._q_d = q_d
        self._u[:] = self.kp * (q_d - q) + self.kd * (qd_d - v_est) + self.kff * qd_d
        return self._u

    def signals(self) -> Mapping[str, np.ndarray]:
        return {"q_desired": np.asarray(self._q_d, dtype=float)}
