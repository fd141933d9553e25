"""The exoskeleton's sole load cells: the ground's force on a foot the controller holds in the air.

Beyond the paper. With :class:`~exo_pin.contact.UnilateralContact` the plant's feet touch the
ground where the plant's dynamics put them, not where the controller's phase says: after a toe
off the toe can graze the ground again while the wearer's toe rises slowly (0.6 mm 55 ms after
the wearer's toe off at 1 m/s). C2's swing model does not know that force. Its velocity
observer then reads the ground's push as an acceleration of a free foot: at 1 m/s its estimate
of the ankle's rate ran to 42 rad/s within 10 ms while the true rate stayed under 0.7 rad/s, and
C2 answered with 250 N m that pressed the toe down with 1 100 N (docs/walk.md, "The
trailing foot's lag, the swing and the ground").

The plant reports the ground force on each contact point (:class:`~exo_pin.contact.PointLoads`,
what load cells under the heel and toe of each sole read; ``Measurement.ground_loads``).
:class:`SwingGroundWrench` turns the loads on the points of the feet a phase does *not* have
in stance into wrenches at those feet's cuffs, stacked like F_hm, so that C2 adds them to the
measured interaction wrench as known external wrenches, as it adds the wearer's plate loads
(:class:`~exo_pin.human.wearer.PlateWrench`). A foot the phase has in stance gets nothing: its
ground force is the phase's contact force, which C2's model solves for.

An option, off in the walk by default (``WalkParameters.swing_ground``): the ground's force on
a touching point is a constraint reaction, and C2's Eq. 39, which compensates known wrenches,
then presses the point down harder sample after sample -- at 0.3 m/s five or six valves were
at their limits for 47 ms after a toe graze. Feeding the wrench to the observer alone stopped
those walks earlier.

A point force ``(F_t, F_n)`` (world x, y) at the point ``p`` is, at the cuff ``c`` of its foot
(the cuff rides on the foot), the wrench ``(F_t, F_n, (p - c)_x F_n - (p - c)_y F_t)``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .unilateral import EXO_FEET, POINT_FRAMES, PointLoads

__all__ = ["SwingGroundWrench"]

#: Each point's foot ("left", "right") and the F_hm index of that foot's cuff x (l_cuff 3, r_cuff 6).
_POINT_FOOT = {
    point: (foot.name, 3 + 3 * k) for k, foot in enumerate(EXO_FEET) for point in (foot.heel, foot.toe)
}


class SwingGroundWrench:
    """The ground's force on the feet a phase holds in the air, as wrenches at their cuffs.

    Args:
        exo: the controller's :class:`~exo_pin.model.ExoModel` (its point and cuff frames).

    The call reuses one Pinocchio ``Data`` and one output array; it runs the kinematics only
    when a point of a swing foot carries a force.
    """

    def __init__(self, exo):
        self.exo = exo
        self._data = exo.model.createData()
        self._points = [exo.frame_id(name) for name in POINT_FRAMES]
        self._cuffs = {"left": exo.frame_id("l_cuff"), "right": exo.frame_id("r_cuff")}
        self._out = np.zeros(9)

    def __call__(self, q: np.ndarray, loads: PointLoads, phase) -> np.ndarray | None:
        """The wrench (9,) [N, N, N m] (back, l_cuff, r_cuff; the back's part zero) of the
        ground's forces on the points (``loads``, world axes) of the feet ``phase`` has no
        contact on, at configuration q (9,); None when none of them carries a force. The array
        is reused by the next call."""
        stance = {c.foot for c in phase.contacts}
        active = [
            k
            for k, name in enumerate(POINT_FRAMES)
            if _POINT_FOOT[name][0] not in stance and (loads.normal[k] != 0.0 or loads.tangential[k] != 0.0)
        ]
        if not active:
            return None
        model, data = self.exo.model, self._data
        pin.framesForwardKinematics(model, data, q)
        W = self._out
        W[:] = 0.0
        for k in active:
            foot, i = _POINT_FOOT[POINT_FRAMES[k]]
            d = data.oMf[self._points[k]].translation - data.oMf[self._cuffs[foot]].translation
            Ft, Fn = float(loads.tangential[k]), float(loads.normal[k])
            W[i] += Ft
            W[i + 1] += Fn
            W[i + 2] += d[0] * Fn - d[1] * Ft
        return W
