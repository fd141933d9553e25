"""The wearer's weight on the exoskeleton's foot plates (DESIGN.md section 10).

The wearer stands on the foot plates, so the wearer's weight reaches the ground through the
exoskeleton's feet. It is modelled as a vertical load on each plate, applied at the wearer's
centre of pressure along that sole, prescribed by the wearer's gait (like the wearer's motion,
:class:`~exo_pin.human.WalkingMotion`, it is not simulated) on the walk's stride clocks
(:class:`~exo_pin.human.WalkingPattern`: the right foot's ``sigma_r(t) = start_fraction +
clock(t) / stride_time``, the left's ``sigma_r - 1/2``; D the double-support window):

- the total, ``F_L + F_R = m g (1 + r(t)^2 (e(sigma) - 2 c D))``, carries the double hump of
  the vertical ground reaction of gait: e = c cos(2 pi s) over each single support (s in
  [0, 1] its fraction), so the load peaks at loading response and push-off and dips at
  mid-stance, and e = c in double support, with c = ``hump`` (default 0.2: peaks 1.2 and
  valley 0.8 body weights, close to Winter's *Biomechanics and Motor Control of Human
  Movement*, 4th ed., 2009, Fig. 5.21). ``2 c D`` is e's mean over a stride, so at the gait's
  pace the loads are momentum-consistent, ``mean(F_L + F_R) = m g`` over every stride (the
  wearer's centre of mass ends each stride at the height it started); the hump is the
  centre of mass's vertical acceleration, so it scales with the square of the clock's rate r
  (0 to 1 over the start ramp): a wearer standing at rest puts exactly m g on the plates;
- a single support's foot carries all of it; in double support the load passes from the
  trailing to the leading foot as ``1 - (1 - u)^2`` of the double support's fraction u: the
  leading foot loads quickly after heel strike (a fifth of the load within the first tenth of
  the double support, the loading response) and the trailing one unloads smoothly to toe off;
- the centre of pressure rolls along each sole with the foot: at the heel point while the
  foot pivots on its heel (heel strike to foot flat), from the heel to the toe point over foot
  flat (linearly in the stride fraction), at the toe point while the foot pivots on its toe
  (heel off to toe off). A wearer whose heel has risen stands on the forefoot, the pivot, so
  the load never presses down a heel the foot has lifted, nor a toe it has not put down.

:class:`WearerLoad` holds these on the walk's time grid; :meth:`WearerLoad.at` samples them
(linear interpolation) and :func:`plate_wrenches` turns them into the wrench each plate's load
exerts, expressed at the cuff frames (which ride on the feet) for the plant's dynamics.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .. import _validate
from ..exceptions import ParameterError
from .walking import WalkingMotion

__all__ = ["FootPlateLoads", "PlateWrench", "WearerLoad", "cuff_offsets", "lean_cop_shift", "plate_wrenches"]
_FEET = (("l_sole", "l_heel", "l_toe", "l_cuff"), ("r_sole", "r_heel", "r_toe", "r_cuff"))


class FootPlateLoads(NamedTuple):
    """The wearer's loads on the two foot plates at one time.

    Attributes:
        force: downward load on the (left, right) plate [N], shape (2,), >= 0.
        cop: where it acts along each sole, from the sole origin forward [m], shape (2,).
    """

    force: np.ndarray
    cop: np.ndarray


class WearerLoad:
    """The wearer's foot-plate loads over a walk (see the module docstring).

    Args:
        walk: the wearer's :class:`~exo_pin.human.WalkingMotion` (its pattern's stride clocks
            give the stances; its grid is this load's).
        mass: the wearer's mass [kg], >= 0 (0: no load).
        exo: the exoskeleton (its heel and toe offsets along the soles).
        gravity: [m/s^2].
        hump: c of the module docstring, in [0, 1).
        cop_shift: the wearer's centre of pressure moved forward along each sole by this [m],
            clipped to the heel and toe points (default 0): a wearer leaning forward to carry
            what hangs behind its hip (:func:`lean_cop_shift`).

    Attributes:
        force: (n, 2) loads [N] on the walk's grid. cop: (n, 2) [m]. spacing: [s].
        mass: [kg].
    """

    def __init__(
        self,
        walk: WalkingMotion,
        mass: float,
        exo,
        *,
        gravity: float = 9.81,
        hump: float = 0.2,
        cop_shift: float = 0.0,
    ):
        m = float(mass)
        if not (math.isfinite(m) and m >= 0.0):
            raise ParameterError(f"wearer mass: expected a number >= 0 [kg], got {mass!r}")
        if (
            isinstance(cop_shift, bool)
            or not isinstance(cop_shift, int | float)
            or not math.isfinite(cop_shift)
        ):
            raise ParameterError(f"cop_shift: expected a finite distance [m], got {cop_shift!r}")
        shift = float(cop_shift)
        self.mass = m
        self.spacing = walk.spacing
        self._inv = 1.0 / walk.spacing
        g = _validate.positive("gravity", gravity)
        c = float(hump)
        if not (math.isfinite(c) and 0.0 <= c < 1.0):
            raise ParameterError(f"hump: expected a number in [0, 1), got {hump!r}")
        pat = walk.pattern
        n = np.asarray(walk.foot_states).shape[0]
        t = np.arange(n) * walk.spacing
        D = pat.double_support
        sigma_r = pat.start_fraction + pat.clock(t) / pat.stride_time
        rate = np.gradient(pat.clock(t), walk.spacing) if pat.start_ramp > 0.0 else np.ones(n)
        f_r = sigma_r - np.floor(sigma_r)  # the right foot's stride fraction
        half = f_r % 0.5  # the leading foot's: double support [0, D), single support [D, 1/2)
        double = half < D
        e = np.where(double, c, c * np.cos(2.0 * np.pi * (half - D) / (0.5 - D)))
        total = m * g * (1.0 + rate**2 * (e - 2.0 * c * D))
        offsets = _sole_offsets(exo)
        left_share, cop = pat.wearer_support(sigma_r, offsets)
        if shift:
            for k, (x_h, x_t) in enumerate(offsets):
                cop[:, k] = np.clip(cop[:, k] + shift, x_h, x_t)
        self.force = np.ascontiguousarray(np.column_stack((left_share * total, (1.0 - left_share) * total)))
        self.cop = np.ascontiguousarray(cop)
        self.force.flags.writeable = False
        self.cop.flags.writeable = False

    def at(self, t: float) -> FootPlateLoads:
        """The loads at t [s] (linear interpolation on the grid, held at its ends)."""
        x = min(max(t * self._inv, 0.0), self.force.shape[0] - 1.0)
        i = min(int(x), self.force.shape[0] - 2)
        f = x - i
        return FootPlateLoads(
            (1.0 - f) * self.force[i] + f * self.force[i + 1], (1.0 - f) * self.cop[i] + f * self.cop[i + 1]
        )

    def __repr__(self) -> str:
        return (
            f"WearerLoad({self.mass:g} kg, mean total {self.force.sum(axis=1).mean():.1f} N, "
            f"peak per foot {self.force.max():.1f} N)"
        )


def lean_cop_shift(exo, q: np.ndarray, wearer_mass: float) -> float:
    """How far forward [m] a wearer of ``wearer_mass`` [kg] moves its centre of pressure to
    stand the combined centre of mass of wearer and exoskeleton over its hip:
    ``m_exo mean(x_hip - x_com,exo) / m_wearer`` over the configurations q, shape (9,) or
    (n, 9) (e.g. samples of the walk), with ``exo`` the exoskeleton as the plant has it (with
    its pack) and the hip the pelvis frame. A walker carrying a load behind the hip leans
    forward so that its feet carry the load's moment; the wearer's hip motion is unchanged,
    its own centre of mass moves ahead of the hip by this much."""
    m_w = float(wearer_mass)
    if not (math.isfinite(m_w) and m_w > 0.0):
        raise ParameterError(f"wearer mass: expected a number > 0 [kg], got {wearer_mass!r}")
    qs = np.atleast_2d(np.asarray(q, dtype=float))
    model = exo.model
    data = model.createData()
    pelvis = exo.frame_id("pelvis")
    gap = 0.0
    for qk in qs:
        com = pin.centerOfMass(model, data, qk)  # also the joints' placements at qk
        pin.updateFramePlacements(model, data)
        gap += data.oMf[pelvis].translation[0] - com[0]
    return float(pin.computeTotalMass(model) * gap / len(qs) / m_w)


def _sole_offsets(exo) -> tuple[tuple[float, float], ...]:
    """Per foot, (heel x, toe x) along its sole [m] at the neutral configuration."""
    model = exo.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    out = []
    for sole, heel, toe, _ in _FEET:
        S = data.oMf[exo.frame_id(sole)]
        out.append(
            (
                float(S.actInv(data.oMf[exo.frame_id(heel)]).translation[0]),
                float(S.actInv(data.oMf[exo.frame_id(toe)]).translation[0]),
            )
        )
    return tuple(out)


def cuff_offsets(exo) -> np.ndarray:
    """Per foot, the cuff's (x, y) in its sole's frame [m], shape (2, 2)."""
    model = exo.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    out = np.empty((2, 2))
    for k, (sole, _, _, cuff) in enumerate(_FEET):
        out[k] = data.oMf[exo.frame_id(sole)].actInv(data.oMf[exo.frame_id(cuff)]).translation[:2]
    return out


def plate_wrenches(
    loads: FootPlateLoads, cuff_angles, offsets: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """The plates' loads as wrenches at the cuff frames, stacked like F_hm (back, l_cuff,
    r_cuff) [N, N, N m], shape (9,) (the back's part zero).

    A load F (downward) at the point ``cop`` along a sole, with the cuff at ``(c_x, c_y)`` in
    the sole's frame and the foot at angle theta, is the wrench (0, -F, T_z) at the cuff with
    ``T_z = -F ((cop - c_x) cos theta + c_y sin theta)``.

    Args:
        loads: :class:`FootPlateLoads`. cuff_angles: the cuffs' angles theta [rad] (left,
        right) (a cuff rides on its foot). offsets: :func:`cuff_offsets` (2, 2).
    """
    W = np.zeros(9) if out is None else out
    for k in range(2):
        F = float(loads.force[k])
        th = float(cuff_angles[k])
        cx, cy = offsets[k]
        W[3 + 3 * k] = 0.0
        W[4 + 3 * k] = -F
        W[5 + 3 * k] = -F * ((float(loads.cop[k]) - cx) * math.cos(th) + cy * math.sin(th))
    return W


class PlateWrench:
    """The plates' loads as wrenches at the cuffs at a configuration, for one model: the
    helper of everything that puts the measured plate loads into a model's dynamics (the
    plant, C2's dynamics and allocation, the balancing reference).

    Args:
        exo: the (controller's or plant's) :class:`~exo_pin.model.ExoModel`.
    """

    def __init__(self, exo):
        self.exo = exo
        self.offsets = cuff_offsets(exo)
        self._zero = np.zeros(exo.model.nv)

    def __call__(self, q: np.ndarray, loads: FootPlateLoads, phase=None) -> np.ndarray:
        """The wrench (9,) [N, N, N m] (back, l_cuff, r_cuff; the back's part zero) of the
        loads at configuration q (9,); a new array. With a ``phase``
        (:class:`~exo_pin.phases.Phase`), only the plates of the feet it has in stance (a foot
        the controller moves through the air is not held up against a load; the ground
        carries a plate's load when its foot is down)."""
        from ..interface import exo_interaction_state

        poses = exo_interaction_state(self.exo, q, self._zero).poses
        W = plate_wrenches(loads, (poses[5], poses[8]), self.offsets)
        if phase is not None:
            feet = {c.foot for c in phase.contacts}
            for k, foot in ((3, "left"), (6, "right")):
                if foot not in feet:
                    W[k : k + 3] = 0.0
        return W
