"""The controller protocol and what a controller sees.

Measured (DESIGN.md section 7): joint angles, chamber pressures, interaction wrenches, foot
switches; the stance-foot pose follows from kinematics, so the measurement carries the full
configuration. Velocities are not measured: ``Measurement.v`` is None unless the simulation
is run with ``true_velocity=True`` (an ablation).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..hydraulics import HydraulicParameters
from ..model import ExoModel
from ..phases import Phase


class Measurement(NamedTuple):
    """What the controller measures at one sampling instant.

    Attributes:
        t: time [s].
        q: configuration [m, m, rad, rad x 6], shape (9,) (joint encoders plus the
            stance-foot pose from kinematics).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (6,).
        F_hm: interaction wrenches back, l_cuff, r_cuff [N, N, N m] x 3, shape (9,).
        foot_switches: (left heel, left toe, right heel, right toe) pressed.
        phase: the walking phase the supervisor has recognised.
        v: true velocity, shape (9,), only when the simulation feeds it (ablation); else None.
    """

    t: float
    q: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    F_hm: np.ndarray
    foot_switches: tuple[bool, bool, bool, bool]
    phase: Phase
    v: np.ndarray | None = None


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is told when a run starts (its nominal models, not the plant's).

    Attributes:
        exo: the controller's (nominal) rigid-body model.
        hydraulics: the controller's (nominal) hydraulic parameters.
        phase: the initial walking phase.
        dt: the sampling period [s].
        measurement: the first measurement.
        contact_targets: the stance contacts' poses (pinocchio.SE3 per contact frame).
    """

    exo: ExoModel
    hydraulics: HydraulicParameters
    phase: Phase
    dt: float
    measurement: Measurement
    contact_targets: Mapping[str, Any]


@runtime_checkable
class Controller(Protocol):
    """Any controller: ``reset`` once per run, then ``step`` every sampling period."""

    name: str

    def reset(self, context: ControllerContext) -> None:
        """Prepare for a run (allocate buffers, seed integrators)."""

    def step(self, t: float, measurement: Measurement) -> np.ndarray:
        """Valve voltages u [V], shape (6,), held until the next sample (zero-order hold)."""

    def signals(self) -> Mapping[str, np.ndarray]:
        """Internal signals to log this sample (e.g. desired joints), name -> array."""
