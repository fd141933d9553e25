"""Phase supervision: the walking phase from the foot switches (paper §3.2, DESIGN.md section 7).

The exoskeleton's feet carry switches at the heel and the toe. :func:`foot_switches` reads
them from the plant's geometry (a switch is pressed when its point is within
``tolerance`` of the ground, y = 0); :class:`FootSwitchSupervisor` maps the pattern to a
phase with :func:`exo_pin.phases.phase_from_foot_switches` (patterns that match no phase
keep the current one), and :class:`ScheduleSupervisor` switches at given times (for
scripted studies and tests).

Controller switching is bumpless by construction: the controllers re-seed their
integrators and observers from the current measurement when ``Measurement.phase`` changes
and keep their adaptation states per component (see FARC and C2).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..phases import ALL_PHASES, Phase, phase_from_foot_switches

__all__ = ["FootSwitchSupervisor", "ScheduleSupervisor", "foot_switches"]

SWITCH_FRAMES = ("l_heel", "l_toe", "r_heel", "r_toe")


def foot_switches(exo, q: np.ndarray, tolerance: float = 1e-3) -> tuple[bool, bool, bool, bool]:
    """(left heel, left toe, right heel, right toe) pressed at configuration q (9,).

    A switch is pressed when its frame is at most ``tolerance`` [m] above the ground (y = 0).
    """
    pin.framesForwardKinematics(exo.model, exo.data, q)
    return tuple(bool(exo.data.oMf[exo.frame_id(f)].translation[1] <= tolerance) for f in SWITCH_FRAMES)  # type: ignore[return-value]


class FootSwitchSupervisor:
    """Phase from the foot switches of the plant's state; unknown patterns keep the phase."""

    def __init__(self, phases: Sequence[Phase] = ALL_PHASES, tolerance: float = 1e-3):
        self.phases = tuple(phases)
        self.tolerance = tolerance

    def phase(self, t: float, plant, x: np.ndarray) -> Phase:
        switches = foot_switches(plant.exo, x[plant.layout.q], self.tolerance)
        found = phase_from_foot_switches(switches, self.phases)
        return plant.phase if found is None else found


class ScheduleSupervisor:
    """Switch to ``phases[i]`` at ``times[i]`` [s] (ascending)."""

    def __init__(self, times: Sequence[float], phases: Sequence[Phase]):
        if len(times) != len(phases):
            from ..exceptions import ParameterError

            raise ParameterError(f"ScheduleSupervisor: {len(times)} times but {len(phases)} phases")
        self.times = np.asarray(times, dtype=float)
        self.phases = tuple(phases)

    def phase(self, t: float, plant, x: np.ndarray) -> Phase:
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return plant.phase if k < 0 else self.phases[k]
