"""The human's prescribed motion x_h(t) (paper section 4.2, DESIGN.md sections 6 and 9).

The wearer is not simulated dynamically: it prescribes the planar poses of the back and
the two foot cuffs, which load the exoskeleton through the interface springs
(:mod:`exo_pin.interface`, Eq. 28). The modules:

- :mod:`~exo_pin.human.reference` -- joint references: :class:`SinusoidReference` and
  :func:`paper_reference`, the paper's sinusoids for LSP and DSP;
- :mod:`~exo_pin.human.motion` -- :class:`HumanMotion`: a joint reference passed through the
  kinematics with the stance contacts fixed, on a uniform time grid (:class:`GridMotion`);
- :mod:`~exo_pin.human.gait` -- :class:`GaitReference`: the clinical walking gait from the
  Fourier series in ``exo_pin/data/gait_winter_fourier.csv``;
- :mod:`~exo_pin.human.pattern` -- :class:`WalkingPattern`: the walk's parameters (steps,
  pace, the gait's adaptations, the start ramp);
- :mod:`~exo_pin.human.walking` -- :class:`WalkingMotion`: N steps of that gait adapted to
  the exoskeleton's phases.
"""

from __future__ import annotations

from .gait import GAIT_JOINTS, GaitReference, foot_angle_from_gait_angles, joints_from_gait_angles
from .motion import DEFAULT_STANCE_TARGETS, GridMotion, HumanKnots, HumanMotion, HumanSample
from .pattern import WALK_RATIO, WalkingPattern
from .reference import PAPER_SINUSOIDS, JointReference, JointTrajectory, SinusoidReference, paper_reference
from .walking import (
    FLAT_FOOT,
    FOOT_STATE_NAMES,
    HEEL,
    SWING,
    TOE,
    LegGeometry,
    WalkingMotion,
)

__all__ = [
    "DEFAULT_STANCE_TARGETS",
    "FLAT_FOOT",
    "FOOT_STATE_NAMES",
    "GAIT_JOINTS",
    "HEEL",
    "PAPER_SINUSOIDS",
    "SWING",
    "TOE",
    "WALK_RATIO",
    "GaitReference",
    "GridMotion",
    "HumanKnots",
    "HumanMotion",
    "HumanSample",
    "JointReference",
    "JointTrajectory",
    "LegGeometry",
    "SinusoidReference",
    "WalkingMotion",
    "WalkingPattern",
    "foot_angle_from_gait_angles",
    "joints_from_gait_angles",
    "paper_reference",
]
