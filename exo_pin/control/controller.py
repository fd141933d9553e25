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
        foot_loads: the wearer's loads on the foot plates as their force sensors read them
            (:class:`exo_pin.human.wearer.FootPlateLoads`), or None without a wearer.
        ground_loads: the ground's force on the exoskeleton's heel and toe points as load cells
            under its soles read them (:class:`exo_pin.contact.PointLoads`, world axes), or
            None (the phase-locked contact: the phase's contact forces are the model's).
    """

    t: float
    q: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    F_hm: np.ndarray
    foot_switches: tuple[bool, bool, bool, bool]
    phase: Phase
    v: np.ndarray | None = None
    foot_loads: Any = None
    ground_loads: Any = None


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
        initial_velocity: the exoskeleton's velocity when the run starts [m/s, rad/s], shape
            (nv,), or None for at rest: a run may start in motion (the walk starts mid-stride
            at the wearer's velocity), and a controller whose estimators start from rest there
            would begin by braking the motion. Observers and differentiators are seeded with it.
    """

    exo: ExoModel
    hydraulics: HydraulicParameters
    phase: Phase
    dt: float
    measurement: Measurement
    contact_targets: Mapping[str, Any]
    initial_velocity: np.ndarray | None = None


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


# ----------------------------------------------------------------------------- cascade plumbing
class DesiredMotion(NamedTuple):
    """Desired motion of all coordinates at one sample.

    Attributes:
        q: configuration [m, rad], shape (9,) (dependent coordinates closed on the contacts).
        v: velocity, shape (9,). a: acceleration, shape (9,) (independent ones exact;
            dependent ones may be approximate). jerk: third derivative, shape (9,) or None.
    """

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    jerk: np.ndarray | None = None


class HighLevel(Protocol):
    """Produces the desired motion each sample (a trajectory, or FARC's inferred intent)."""

    def reset(self, context: ControllerContext) -> None: ...

    def desired(self, t: float, measurement: Measurement) -> DesiredMotion: ...

    def signals(self) -> Mapping[str, np.ndarray]: ...


class LowLevel(Protocol):
    """Tracks a desired motion with the six valve voltages."""

    def reset(self, context: ControllerContext) -> None: ...

    def command(self, t: float, measurement: Measurement, desired: DesiredMotion) -> np.ndarray: ...

    def signals(self) -> Mapping[str, np.ndarray]: ...


class CascadeController:
    """High level (desired motion) + low level (valve voltages): the paper's Fig. 3 structure.

    ``name`` defaults to ``"<high>+<low>"``, e.g. ``"FARC+C2"``.
    """

    def __init__(self, high: HighLevel, low: LowLevel, name: str | None = None):
        self.high, self.low = high, low
        self.name = name or f"{getattr(high, 'name', 'ref')}+{getattr(low, 'name', 'low')}"
        self._desired: DesiredMotion | None = None

    def reset(self, context: ControllerContext) -> None:
        self.high.reset(context)
        self.low.reset(context)

    def step(self, t: float, measurement: Measurement) -> np.ndarray:
        self._desired = self.high.desired(t, measurement)
        return self.low.command(t, measurement, self._desired)

    def desired_synced(self, X: np.ndarray, jerk: bool = True) -> None:
        """After the compiled loop (:mod:`exo_pin.compiled_loop`) ran: the last desired motion
        is rows 0..3 of X (4, 9) (q, v, a, jerk; ``jerk`` False: none), as after :meth:`step`."""
        self._desired = DesiredMotion(X[0].copy(), X[1].copy(), X[2].copy(), X[3].copy() if jerk else None)

    def signals(self) -> Mapping[str, np.ndarray]:
        out = {}
        if self._desired is not None:
            out["q_desired"] = self._desired.q
            out["v_desired"] = self._desired.v
        out.update(self.high.signals())
        out.update(self.low.signals())
        return out


class TrajectoryReference:
    """A prescribed desired motion (the paper's Set 1): ``motion(t) -> DesiredMotion``.

    Use :meth:`from_human` to track the human's joint trajectory (closure already done).
    """

    name = "ref"

    def __init__(self, motion):
        self.motion = motion
        self._grid = None  # (human, reference, independent) when made by from_human

    @classmethod
    def from_human(cls, human, reference=None) -> TrajectoryReference:
        """Desired = the human's configuration (``human.at(t).q, .v``); accelerations of the
        independent coordinates from ``reference.evaluate(t).qdd`` when given (else zero)."""
        independent = np.array(human.phase.independent) if hasattr(human, "phase") else None

        def motion(t):
            s = human.at(t)
            a = np.zeros(9)
            if reference is not None and independent is not None:
                a[independent] = reference.evaluate(t).qdd
            return DesiredMotion(s.q, s.v, a)

        out = cls(motion)
        if reference is not None and independent is not None and hasattr(human, "spacing"):
            out._grid = (human, reference, independent)
        return out

    def desired_rows(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The desired motion at the sampling times ``times`` (m,) [s] as (q, v, a) rows (m, 9)
        for the compiled loop (:mod:`exo_pin.compiled_loop`): the human's stored rows on its
        time grid (what ``human.at(t)`` returns there) and the reference's accelerations
        (``reference.evaluate`` on the array of times: the same formula). None when this
        reference was not made by :meth:`from_human` from a human on a grid with a reference,
        or a time is off the human's grid."""
        if self._grid is None:
            return None
        human, reference, independent = self._grid
        x = np.asarray(times, dtype=float) / float(human.spacing)
        i = np.floor(x + 0.5).astype(np.int64)
        if len(i) and (np.abs(x - i).max() > 1e-6 or i.min() < 0 or i.max() >= len(human.q)):
            return None
        a = np.zeros((len(i), 9))
        a[:, independent] = reference.evaluate(np.asarray(times, dtype=float)).qdd
        return np.ascontiguousarray(human.q[i]), np.ascontiguousarray(human.v[i]), a

    def reset(self, context: ControllerContext) -> None:
        pass

    def desired(self, t: float, measurement: Measurement) -> DesiredMotion:
        return self.motion(t)

    def signals(self) -> Mapping[str, np.ndarray]:
        return {}
