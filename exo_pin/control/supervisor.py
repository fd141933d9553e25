"""Phase supervision: the walking phase from the foot switches (paper §3.2, DESIGN.md section 7).

The exoskeleton's feet carry switches at the heel and the toe. :func:`foot_switches` reads
them from the plant's geometry (a switch is pressed when its point is within
``tolerance`` of the ground, y = 0); :class:`FootSwitchSupervisor` maps the pattern to a
phase with :func:`exo_pin.phases.phase_from_foot_switches` (patterns that match no phase
keep the current one), and :class:`ScheduleSupervisor` switches at given times (for
scripted studies and tests).

Walking (:mod:`exo_pin.walk`). A locked contact cannot lift off geometrically (the plant holds
it on the ground), so heel off and toe off must come from elsewhere: given ``human`` (an
object with ``foot_switches(t)``, e.g. :class:`exo_pin.human.WalkingMotion`), a switch whose
point the current phase holds on the ground reads the human's switch (it releases when the
wearer lifts that heel or toe), while a free point reads the plant's geometry (heel strike
and foot flat are contact events of the exoskeleton itself). Given ``sequence`` (e.g.
:data:`exo_pin.phases.GAIT_SEQUENCE`), the supervisor only moves forward along it, at most
``max_skip`` phases at once (a phase is skipped when its two events fall in one step, e.g.
the toe lands after the other heel has risen): a swing toe grazing the ground cannot send
the walk back to a toe-off phase.

Controller switching is bumpless by construction: the controllers re-seed their
integrators and observers from the current measurement when ``Measurement.phase`` changes
and keep their adaptation states per component (see FARC and C2).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from .. import _validate
from ..exceptions import ParameterError
from ..phases import ALL_PHASES, Phase, phase_from_foot_switches

__all__ = ["ContactSwitchSupervisor", "FootSwitchSupervisor", "ScheduleSupervisor", "foot_switches"]

SWITCH_FRAMES = ("l_heel", "l_toe", "r_heel", "r_toe")


def foot_switches(exo, q: np.ndarray, tolerance: float = 1e-3) -> tuple[bool, bool, bool, bool]:
    """(left heel, left toe, right heel, right toe) pressed at configuration q (9,).

    A switch is pressed when its frame is at most ``tolerance`` [m] above the ground (y = 0).
    """
    pin.framesForwardKinematics(exo.model, exo.data, q)
    return tuple(bool(exo.data.oMf[exo.frame_id(f)].translation[1] <= tolerance) for f in SWITCH_FRAMES)  # type: ignore[return-value]


class FootSwitchSupervisor:
    """Phase from the foot switches of the plant's state; unknown patterns keep the phase.

    Args:
        phases: the phases whose ``foot_switches`` patterns are recognised.
        tolerance: height [m] below which a free switch point counts as pressed.
        human: optional ``foot_switches(t) -> (4 bools)``; held switches release with it.
        sequence: optional cyclic phase order to follow (forward only).
        max_skip: with ``sequence``, how many phases one switch may skip.
        rearm_height: with ``human``, a switch released by the human stays open until its
            point has risen above this height [m] (hysteresis: a heel that has just been
            released is still within ``tolerance`` of the ground).

    Attributes:
        transitions: (t [s], phase name) of every switch made, in order.
    """

    def __init__(
        self,
        phases: Sequence[Phase] = ALL_PHASES,
        tolerance: float = 1e-3,
        *,
        human=None,
        sequence: Sequence[Phase] | None = None,
        max_skip: int = 2,
        rearm_height: float = 5e-3,
    ):
        self.phases = tuple(phases)
        self.tolerance = _validate.positive("FootSwitchSupervisor.tolerance", tolerance)
        self.human = human
        self.sequence = tuple(sequence) if sequence is not None else None
        if isinstance(max_skip, bool) or not isinstance(max_skip, int) or max_skip < 0:
            raise ParameterError(f"FootSwitchSupervisor.max_skip: expected an integer >= 0, got {max_skip!r}")
        self.max_skip = max_skip
        self.rearm_height = _validate.positive("FootSwitchSupervisor.rearm_height", rearm_height)
        self._armed = [True, True, True, True]
        self._position: int | None = None
        self.transitions: list[tuple[float, str]] = []

    def switches(self, t: float, plant, x: np.ndarray) -> tuple[bool, bool, bool, bool]:
        """The switch pattern (l_heel, l_toe, r_heel, r_toe) the supervisor acts on at t [s]."""
        q = x[plant.layout.q]
        geometric = foot_switches(plant.exo, q, self.tolerance)
        if self.human is None:
            return geometric
        held = plant.phase.foot_switches or (False, False, False, False)
        human = self.human.foot_switches(t)
        out = []
        for k, frame in enumerate(SWITCH_FRAMES):
            if held[k]:
                self._armed[k] = False  # once released, it re-arms at rearm_height
                out.append(human[k])
                continue
            height = plant.exo.data.oMf[plant.exo.frame_id(frame)].translation[1]
            if not self._armed[k]:
                self._armed[k] = bool(height > self.rearm_height)
            # a disarmed point still closes if it sinks into the ground
            out.append(geometric[k] and (self._armed[k] or height < -self.tolerance))
        return tuple(out)  # type: ignore[return-value]

    def phase(self, t: float, plant, x: np.ndarray) -> Phase:
        switches = self.switches(t, plant, x)
        if self.sequence is None:
            found = phase_from_foot_switches(switches, self.phases)
            if found is None or found is plant.phase:
                return plant.phase
        else:
            # the next phases along the sequence whose pattern matches (a sequence may hold
            # two variants of one phase, e.g. double support with another independent set)
            seq = self.sequence
            n = len(seq)
            if self._position is None or seq[self._position] is not plant.phase:
                matches = [k for k, p in enumerate(seq) if p is plant.phase]
                if not matches:
                    return plant.phase
                self._position = matches[0]
            key = tuple(bool(s) for s in switches)
            if seq[self._position].foot_switches == key:
                return plant.phase
            ahead = [(self._position + j) % n for j in range(1, self.max_skip + 2)]
            step = next((k for k in ahead if seq[k].foot_switches == key), None)
            if step is None:
                return plant.phase
            self._position = step
            found = seq[step]
        self.transitions.append((float(t), found.name))
        return found


class ContactSwitchSupervisor:
    """The controller's phase model from the exoskeleton's foot switches, for a plant that
    decides its own contacts (unilateral contact, :mod:`exo_pin.contact`).

    The switches are the plant's contact state as a sensor reads it
    (:meth:`exo_pin.plant.Plant.foot_switches`: a heel or toe point touching or not); the
    supervisor never reads the plant's internals. A pattern that is a paper phase's (LSP = left
    heel and toe, RHS = left flat + right heel, ...) selects that phase; any other pattern (a
    foot tipped onto its heel alone, both feet in the air) keeps the current phase model and is
    counted in :attr:`unmodelled`. Given ``sequence`` (e.g.
    :data:`exo_pin.phases.WALKING_SEQUENCE`) it moves forward along it, at most ``max_skip``
    phases at once, as :class:`FootSwitchSupervisor` does, or one phase back (a contact that
    bounced: the heel that struck lifts again).

    With ``wearer`` (an object with ``foot_switches(t)``, e.g.
    :class:`exo_pin.human.WalkingMotion`: the wearer's insole switches, another sensor) a
    point the current phase holds reads pressed only while both the exoskeleton's switch and
    the wearer's are (once the wearer's has pressed during the hold): the controller takes up a
    heel off or a toe off when the wearer lifts that heel or toe, and so lifts the
    exoskeleton's foot with the wearer's instead of waiting for the ground force to reverse
    (such a point stays released until the exoskeleton's point has left the ground); a free
    point reads the exoskeleton's switch alone (a heel strike or a foot flat is the
    exoskeleton's own contact, even when it comes before the wearer's).
    A sequence phase with :attr:`~exo_pin.phases.Phase.unloading` points and the current
    phase's switch pattern (:data:`exo_pin.phases.UNILATERAL_WALKING_SEQUENCE`'s heel offs)
    changes that for its points: when the wearer lifts them the supervisor moves to that phase
    (the controller unloads the exoskeleton's points) and leaves them pressed until the plant
    lifts them, which gives the next phase's pattern.

    With ``keep_swing_on_graze`` (and a ``wearer``) a swing that follows a toe's unloading
    phase does not step back into it when the exoskeleton's toe touches the ground again while
    the wearer's toe is up: the toe grazes the ground while the wearer's rises slowly, and
    the controller meets that touch as a measured force on a swing foot
    (:attr:`~exo_pin.control.arc.ARCGains.swing_ground_known`) instead of pinning the toe
    while the wearer's foot swings on (measured at 1 m/s with the pendulum hip and a leaning
    wearer: the pinned toe stayed put while the wearer's went 11 cm forward, and the cuff's
    force rose to 1 050 N). A heel off's step back (a heel that lifted and lands again) is kept.
    Off in the walk by default (``WalkParameters.swing_ground``, docs/walk.md).

    Args:
        phases: the phases whose patterns are recognised (without ``sequence``).
        sequence: optional cyclic phase order to follow (forward only).
        max_skip: with ``sequence``, how many phases one switch may skip.
        wearer: optional ``foot_switches(t) -> (4 bools)`` of the wearer.
        keep_swing_on_graze: see above (default False: every bounce steps back).

    Attributes:
        current: the phase model in use (None before the first call: then the plant's).
        transitions: (t [s], phase name) of every switch made.
        unmodelled: (t [s], switch pattern) where the pattern matched no phase (once per change).
    """

    def __init__(
        self,
        phases: Sequence[Phase] = ALL_PHASES,
        *,
        sequence: Sequence[Phase] | None = None,
        max_skip: int = 2,
        wearer=None,
        keep_swing_on_graze: bool = False,
    ):
        if not isinstance(keep_swing_on_graze, bool):
            raise ParameterError(
                f"ContactSwitchSupervisor.keep_swing_on_graze: expected True or False, got {keep_swing_on_graze!r}"
            )
        self.keep_swing_on_graze = keep_swing_on_graze
        if isinstance(max_skip, bool) or not isinstance(max_skip, int) or max_skip < 0:
            raise ParameterError(
                f"ContactSwitchSupervisor.max_skip: expected an integer >= 0, got {max_skip!r}"
            )
        self.phases = tuple(phases)
        self.sequence = tuple(sequence) if sequence is not None else None
        self.max_skip = max_skip
        self.wearer = wearer
        self._wearer_pressed: list[bool] | None = None
        self._released: list[bool] = []
        self.current: Phase | None = None
        self._position: int | None = None
        self._last_pattern: tuple[bool, ...] | None = None
        self.transitions: list[tuple[float, str]] = []
        self.unmodelled: list[tuple[float, tuple[bool, ...]]] = []

    def phase(self, t: float, plant, x: np.ndarray) -> Phase:
        if self.current is None:
            self.current = plant.phase
        key = tuple(bool(s) for s in plant.foot_switches())
        if self.wearer is not None:  # a held point also releases with the wearer's (once it pressed)
            held = self.current.foot_switches or (False,) * len(key)
            wearer = self.wearer.foot_switches(t)
            if self._wearer_pressed is None:
                self._wearer_pressed = [False] * len(key)
                self._released = [False] * len(key)
            out = []
            unloading = self._unloading_next()
            keep = {
                _POINT_INDEX[name]
                for name in self.current.unloading + (unloading.unloading if unloading else ())
            }
            for j, (a, w, h) in enumerate(zip(key, wearer, held, strict=True)):
                if not a:  # the exoskeleton's point is off the ground: a later contact is new
                    self._released[j] = False
                if h and w:
                    self._wearer_pressed[j] = True
                if (
                    h and self._wearer_pressed[j] and not w and j not in keep
                ):  # the wearer lifted a held point
                    self._released[j] = True
                if not h:
                    self._wearer_pressed[j] = False
                out.append(a and not self._released[j])
            key = tuple(out)
            if unloading is not None and all(
                self._wearer_pressed[_POINT_INDEX[name]] and not wearer[_POINT_INDEX[name]]
                for name in unloading.unloading
            ):  # the wearer lifted the points the next phase unloads: unload the exoskeleton's
                self._position = (self._position + 1) % len(self.sequence)
                self.current = unloading
                self.transitions.append((float(t), unloading.name))
                self._last_pattern = tuple(key)
                return unloading
        if key == self.current.foot_switches:
            self._last_pattern = key
            return self.current
        if self.sequence is None:
            found = phase_from_foot_switches(key, self.phases)
        else:
            seq, n = self.sequence, len(self.sequence)
            if self._position is None or seq[self._position] is not self.current:
                matches = [k for k, p in enumerate(seq) if p is self.current]
                self._position = matches[0] if matches else None
            found = None
            if self._position is not None:
                # forward along the sequence (a skipped phase: two events in one step), or one
                # phase back (a contact that bounced: a heel strike that lifted again)
                near = [(self._position + j) % n for j in range(1, self.max_skip + 2)]
                near.append((self._position - 1) % n)
                step = next((k for k in near if seq[k].foot_switches == key), None)
                if step is not None and self._grazing_toe(t, seq[step]):
                    self._last_pattern = key
                    return self.current
                if step is not None:
                    self._position = step
                    found = seq[step]
            else:
                found = phase_from_foot_switches(key, seq)
        if found is None:
            if key != self._last_pattern:
                self.unmodelled.append((float(t), key))
            self._last_pattern = key
            return self.current
        self._last_pattern = key
        self.current = found
        self.transitions.append((float(t), found.name))
        return found

    def _grazing_toe(self, t: float, back: Phase) -> bool:
        """Whether a step from the current phase to ``back`` is a toe touching the ground again
        on the foot the current phase swings, after ``back`` unloaded it, with the wearer's toe
        up: what ``keep_swing_on_graze`` ignores (class docstring)."""
        if not (self.keep_swing_on_graze and self.wearer is not None and back.unloading):
            return False
        if not all(name.endswith("_toe") for name in back.unloading):
            return False
        swinging = {c.foot for c in back.contacts} - {c.foot for c in self.current.contacts}
        feet = {c.foot for c in back.contacts if c.frame in back.unloading}
        if not feet or not feet <= swinging:
            return False
        wearer = self.wearer.foot_switches(t)
        return not any(wearer[_POINT_INDEX[name]] for name in back.unloading)

    def _unloading_next(self) -> Phase | None:
        """The sequence's next phase when it unloads points of the current pattern, else None."""
        if self.sequence is None:
            return None
        seq = self.sequence
        if self._position is None or seq[self._position] is not self.current:
            matches = [k for k, p in enumerate(seq) if p is self.current]
            if not matches:
                return None
            self._position = matches[0]
        nxt = seq[(self._position + 1) % len(seq)]
        if nxt.unloading and nxt.foot_switches == self.current.foot_switches:
            return nxt
        return None


#: Index of a ground point in the foot-switch tuple (left heel, left toe, right heel, right toe).
_POINT_INDEX = {"l_heel": 0, "l_toe": 1, "r_heel": 2, "r_toe": 3}


class ScheduleSupervisor:
    """Switch to ``phases[i]`` at ``times[i]`` [s] (ascending)."""

    def __init__(self, times: Sequence[float], phases: Sequence[Phase]):
        if len(times) != len(phases):
            raise ParameterError(f"ScheduleSupervisor: {len(times)} times but {len(phases)} phases")
        self.times = np.asarray(times, dtype=float)
        self.phases = tuple(phases)

    def phase(self, t: float, plant, x: np.ndarray) -> Phase:
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return plant.phase if k < 0 else self.phases[k]
