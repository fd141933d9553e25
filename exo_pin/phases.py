"""Walking phases as data (paper section 2.1.2, DESIGN.md section 4).

A :class:`Phase` says which contact rows are locked (holonomic constraints, Eqs. 4, 9, 15,
20), which generalized coordinates are independent, and which interaction-force
components the controller regulates. Nothing in the numerics branches on a phase's name:
a new phase is a new value.

Rows index the 6-D spatial vector of Pinocchio's LOCAL_WORLD_ALIGNED frame quantities:
0, 1, 2 linear x, y, z; 3, 4, 5 angular x, y, z. The sagittal model uses x = 0, y = 1 and
theta = 5 (:data:`FLAT` locks all three, :data:`POINT` only x and y); a 3-D robot uses
``tuple(range(6))`` for a flat foot or ``(0, 1, 2)`` for a point foot.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from .exceptions import ParameterError, UnknownNameError

__all__ = [
    "ALL_PHASES",
    "DSP",
    "DSP_LEFT_HEEL_OFF",
    "DSP_RIGHT_HEEL_OFF",
    "DSP_RIGHT_JOINTS",
    "FLAT",
    "GAIT_SEQUENCE",
    "LEFT_TOE_OFF",
    "LHS",
    "LSP",
    "LTO",
    "POINT",
    "RHS",
    "RIGHT_TOE_OFF",
    "RSP",
    "RTO",
    "UNILATERAL_WALKING_SEQUENCE",
    "WALKING_SEQUENCE",
    "Contact",
    "InteractionComponents",
    "Phase",
    "phase_by_name",
    "phase_from_foot_switches",
]

#: Planar rows locked by a flat foot: x, y, theta.
FLAT: tuple[int, ...] = (0, 1, 5)
#: Planar rows locked by a point contact (heel or toe): x, y.
POINT: tuple[int, ...] = (0, 1)
_ROW_NAMES = {0: "x", 1: "y", 2: "z", 3: "rx", 4: "ry", 5: "theta"}


@dataclass(frozen=True)
class Contact:
    """A locked contact: a frame whose listed spatial rows cannot move.

    Attributes:
        frame: frame name (e.g. ``"l_sole"``, ``"r_heel"``).
        rows: locked rows of the LOCAL_WORLD_ALIGNED spatial vector (0..5).
        foot: which foot carries it (``"left"``/``"right"``; free text for other robots).
        friction: a sliding contact's tangential force as a multiple of its normal force:
            the ground pushes ``F_x = friction * F_y`` along x (world axes), so a contact
            sliding towards ``s = +-1`` with Coulomb coefficient mu has ``friction = -mu s``.
            Nonzero only for a contact whose rows hold the normal row 1 and not the tangential
            row 0 (the KKT system then has a force Jacobian apart from J_c, see
            :func:`exo_pin.constrained.forward_dynamics`). Default 0: no tangential force, or
            the tangential row is locked (sticking).
    """

    frame: str
    rows: tuple[int, ...]
    foot: str = ""
    friction: float = 0.0

    def __post_init__(self):
        if (
            not self.rows
            or any(r not in _ROW_NAMES for r in self.rows)
            or len(set(self.rows)) != len(self.rows)
        ):
            raise ParameterError(
                f"Contact {self.frame!r}: rows must be distinct values in 0..5, got {self.rows}"
            )
        if not math.isfinite(self.friction):
            raise ParameterError(f"Contact {self.frame!r}: friction must be finite, got {self.friction!r}")
        if self.friction and (1 not in self.rows or 0 in self.rows):
            raise ParameterError(
                f"Contact {self.frame!r}: a sliding contact (friction {self.friction:g}) locks the "
                f"normal row 1 and not the tangential row 0, got rows {self.rows}"
            )

    @property
    def row_names(self) -> tuple[str, ...]:
        return tuple(_ROW_NAMES[r] for r in self.rows)


@dataclass(frozen=True)
class InteractionComponents:
    """Interaction-force components regulated at one interaction frame.

    Attributes:
        frame: interaction frame (``"back"``, ``"l_cuff"``, ``"r_cuff"``).
        rows: components of the planar wrench [Fx, Fy, Tz] as indices 0, 1, 2.
    """

    frame: str
    rows: tuple[int, ...] = (0, 1, 2)


@dataclass(frozen=True)
class Phase:
    """One walking phase: locked contacts, independent coordinates, controlled components.

    Attributes:
        name: short name (``"LSP"``).
        description: one line for people.
        contacts: the locked contacts; their rows stack into the constraint Jacobian J_c.
        independent: indices (into v, 0..nv-1) of the independent coordinates.
        controlled: interaction components the controller regulates (as many as DoF).
        foot_switches: (left heel, left toe, right heel, right toe) pressed in this phase.
        unloading: beyond the paper, for feet that can lift: ground points (``"l_heel"``, ...)
            of the locked contacts that the controller unloads in this phase, so that the plant
            lifts them (a heel off on the unilateral contact, :data:`UNILATERAL_WALKING_SEQUENCE`);
            () for the paper's phases.
    """

    name: str
    description: str
    contacts: tuple[Contact, ...]
    independent: tuple[int, ...]
    controlled: tuple[InteractionComponents, ...] = ()
    foot_switches: tuple[bool, bool, bool, bool] | None = None
    unloading: tuple[str, ...] = ()

    def __post_init__(self):
        if len(set(self.independent)) != len(self.independent):
            raise ParameterError(f"Phase {self.name}: independent coordinates repeat: {self.independent}")
        frames = [c.frame for c in self.contacts]
        if len(set(frames)) != len(frames):
            raise ParameterError(f"Phase {self.name}: a contact frame appears twice: {frames}")

    @property
    def n_constraints(self) -> int:
        """Number of locked rows m (rows of J_c)."""
        return sum(len(c.rows) for c in self.contacts)

    @property
    def n_controlled(self) -> int:
        """Number of regulated interaction components."""
        return sum(len(c.rows) for c in self.controlled)

    @property
    def dof(self) -> int:
        """Degrees of freedom = number of independent coordinates."""
        return len(self.independent)

    def dependent(self, nv: int) -> tuple[int, ...]:
        """Indices of the dependent coordinates for a model with ``nv`` velocities."""
        ind = set(self.independent)
        return tuple(i for i in range(nv) if i not in ind)

    def contact(self, frame: str) -> Contact:
        """The contact at ``frame``; UnknownNameError if the phase has none there."""
        for c in self.contacts:
            if c.frame == frame:
                return c
        raise UnknownNameError(f"contact frame of phase {self.name}", frame, [c.frame for c in self.contacts])

    @property
    def sliding(self) -> bool:
        """Whether a contact slides (a tangential force that follows its normal force)."""
        return any(c.friction for c in self.contacts)

    def __str__(self) -> str:
        locked = ", ".join(f"{c.frame} {'/'.join(c.row_names)}" for c in self.contacts)
        return f"{self.name} ({self.description}): locked {locked}; {self.dof} DoF"


def _joints(first: int, last: int) -> tuple[int, ...]:
    """Indices in v of the paper's joints q_first..q_last (q1 is v[3])."""
    return tuple(range(2 + first, 3 + last))


_BACK = InteractionComponents("back")
_L_SOLE, _R_SOLE = Contact("l_sole", FLAT, "left"), Contact("r_sole", FLAT, "right")

LSP = Phase(
    "LSP",
    "left support",
    (_L_SOLE,),
    _joints(1, 6),
    (_BACK, InteractionComponents("r_cuff")),
    (True, True, False, False),
)
RHS = Phase(
    "RHS",
    "right heel strike",
    (_L_SOLE, Contact("r_heel", POINT, "right")),
    _joints(1, 4),
    (_BACK, InteractionComponents("r_cuff", (2,))),
    (True, True, True, False),
)
DSP = Phase("DSP", "double support", (_L_SOLE, _R_SOLE), _joints(1, 3), (_BACK,), (True, True, True, True))
LTO = Phase(
    "LTO",
    "left toe off",
    (_R_SOLE, Contact("l_toe", POINT, "left")),
    _joints(3, 6),
    (_BACK, InteractionComponents("l_cuff", (2,))),
    (False, True, True, True),
)
RSP = Phase(
    "RSP",
    "right support",
    (_R_SOLE,),
    _joints(1, 6),
    (_BACK, InteractionComponents("l_cuff")),
    (False, False, True, True),
)
LHS = Phase(
    "LHS",
    "left heel strike",
    (_R_SOLE, Contact("l_heel", POINT, "left")),
    _joints(3, 6),
    (_BACK, InteractionComponents("l_cuff", (2,))),
    (True, False, True, True),
)
RTO = Phase(
    "RTO",
    "right toe off",
    (_L_SOLE, Contact("r_toe", POINT, "right")),
    _joints(1, 4),
    (_BACK, InteractionComponents("r_cuff", (2,))),
    (True, True, False, True),
)

#: Double support with the right-leg joints q4..q6 independent: the walk's DSP after a left
#: heel strike, so that the independent coordinates stay the trailing (stance) leg's, as in
#: the heel strike before it (LHS: q3..q6) and as DSP's q1..q3 after a right heel strike
#: (RHS: q1..q4). Same contacts, controlled components and name as DSP.
DSP_RIGHT_JOINTS = Phase(
    "DSP",
    "double support, right leg's joints independent",
    (_L_SOLE, _R_SOLE),
    _joints(4, 6),
    (_BACK,),
    (True, True, True, True),
)

#: The seven phases of DESIGN.md section 4.
ALL_PHASES: tuple[Phase, ...] = (LSP, RHS, DSP, LTO, RSP, LHS, RTO)
#: One stride: LSP -> RHS -> DSP -> LTO -> RSP -> LHS -> DSP -> RTO (then LSP again).
GAIT_SEQUENCE: tuple[Phase, ...] = (LSP, RHS, DSP, LTO, RSP, LHS, DSP, RTO)
#: The walk's stride: GAIT_SEQUENCE with the trailing leg's joints independent in double support.
WALKING_SEQUENCE: tuple[Phase, ...] = (LSP, RHS, DSP, LTO, RSP, LHS, DSP_RIGHT_JOINTS, RTO)

#: Double support unloading the trailing heel (the heel off of feet that can lift): DSP's model
#: and name, with the left (right) heel in :attr:`Phase.unloading`.
DSP_LEFT_HEEL_OFF = replace(DSP, description="double support, unloading the left heel", unloading=("l_heel",))
DSP_RIGHT_HEEL_OFF = replace(
    DSP_RIGHT_JOINTS, description="double support, unloading the right heel", unloading=("r_heel",)
)
#: Toe off unloading the trailing toe: LTO's (RTO's) model and name with its toe unloading.
LEFT_TOE_OFF = replace(LTO, description="left toe off, unloading the left toe", unloading=("l_toe",))
RIGHT_TOE_OFF = replace(RTO, description="right toe off, unloading the right toe", unloading=("r_toe",))
#: The unilateral walk's stride: WALKING_SEQUENCE with a heel off in each double support and
#: the toe unloaded at the end of each toe off: when the wearer's trailing heel (toe) rises the
#: controller unloads the exoskeleton's, and the next phase starts when the plant lifts it
#: (:class:`~exo_pin.control.supervisor.ContactSwitchSupervisor`).
UNILATERAL_WALKING_SEQUENCE: tuple[Phase, ...] = (
    LSP, RHS, DSP, DSP_LEFT_HEEL_OFF, LTO, LEFT_TOE_OFF,
    RSP, LHS, DSP_RIGHT_JOINTS, DSP_RIGHT_HEEL_OFF, RTO, RIGHT_TOE_OFF,
)  # fmt: skip


def phase_by_name(name: str, phases: Sequence[Phase] = ALL_PHASES) -> Phase:
    """The phase called ``name`` (case-insensitive); UnknownNameError lists the known ones."""
    for p in phases:
        if p.name.lower() == str(name).lower():
            return p
    raise UnknownNameError("phase", name, [p.name for p in phases])


def phase_from_foot_switches(switches: Sequence[bool], phases: Sequence[Phase] = ALL_PHASES) -> Phase | None:
    """The phase whose foot-switch pattern (l_heel, l_toe, r_heel, r_toe) matches, or None."""
    key = tuple(bool(s) for s in switches)
    for p in phases:
        if p.foot_switches == key:
            return p
    return None
