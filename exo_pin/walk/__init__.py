"""A continuous walk through the whole gait sequence (DESIGN.md sections 4, 6, 7 and 9).

The human walks N steps (:class:`exo_pin.human.WalkingMotion`, the clinical gait adapted to
the exoskeleton's phases); the exoskeleton, under FARC+C2
(:func:`exo_pin.control.presets.build_controller`), follows it through
LSP -> RHS -> DSP -> LTO -> RSP -> LHS -> DSP -> RTO -> ... :

- the plant starts at the human's initial configuration and velocity (left single support),
  its chamber pressures holding it (:func:`exo_pin.plant.static_initial_state`), so the
  interaction force starts at zero;
- a :class:`~exo_pin.control.supervisor.FootSwitchSupervisor` on the gait sequence switches
  phases: heel strike and foot flat when the exoskeleton's own heel / toe reaches the ground
  (geometric contact events, tolerance ``switch_tolerance``), heel off and toe off when the
  wearer's heel / toe leaves it (from the human's motion). On each switch the simulator locks
  the new contacts where they are, applies the plastic impact map and closes the state
  (:meth:`exo_pin.plant.Plant.switch_phase`); the controllers switch bumplessly;
- the supervisor follows :data:`exo_pin.phases.WALKING_SEQUENCE`, the gait sequence with the
  trailing leg's joints independent in each double support (``DSP_RIGHT_JOINTS``, q4..q6,
  after a left heel strike; DSP's q1..q3 after a right one), so that C2's independent
  coordinates -- observer, z2, z3 -- stay the stance leg's through heel strike, foot flat and
  double support instead of jumping to the leg that has just landed;
- C2 uses its single-support gains in every phase, contact-aware allocation (the predicted
  normal ground forces stay >= 30 N) and the impact-aware observer reset
  (:func:`walk_gain_overrides`);
- after the run, the contact feasibility report
  (:func:`exo_pin.constrained.contact_feasibility`: normal force >= 0, friction within mu,
  centre of pressure within the foot) is computed at every logged control step from the
  logged state, torques and interaction wrench, and stored in the log (``min_normal_force``,
  ``normal_ok``, ``friction_ok``, ``cop_ok``) and the metrics (``feasibility_violations``
  counts the samples with a negative normal force; friction and centre of pressure are
  counted apart, see :func:`walk_metrics`).

Bumpless differentiator. FARC's invkine (Eq. 37) enforces every locked contact at its
pose, so when a heel or a toe locks, the dependent coordinates of q_m jump by the inner loop's
tracking error in the newly locked directions (about 10 mrad at heel strike), and the
4th-order differentiator (1500 rad/s) turns that step into acceleration spikes of ~1e3 rad/s^2
that no cylinder force can follow (the allocation QP is infeasible within 1 ms). The walk
therefore gives FARC a :class:`~exo_pin.control.differentiator.BumplessFilter` as its
differentiator: on the sample of a phase switch it takes the jump of its input out and blends
it back in over ``blend_time``, so the desired motion stays continuous and its derivatives
stay small -- the bumpless transfer of DESIGN.md section 7 extended to the differentiator.
The jumps are recorded (``metrics["desired_jumps_rad"]``).

A pack (``WalkParameters.payload_mass``) is a point mass on the plant's pelvis link at
``payload_com`` in the pelvis frame (:data:`PAYLOAD_COM`): the plant's inertia, contact and
wearer loads use that model; the controller's nominal model has it too unless
``payload_known`` is False (an unknown load, Set 3).

A step is one heel strike, the double support and the toe off that follows: it is completed
when the next single support begins. :func:`run_walk` returns a :class:`WalkResult`.
"""

from __future__ import annotations

from . import metrics, parameters, run
from .metrics import *  # noqa: F403
from .parameters import *  # noqa: F403
from .run import *  # noqa: F403

__all__ = [*metrics.__all__, *parameters.__all__, *run.__all__]
