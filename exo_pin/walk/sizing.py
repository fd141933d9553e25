"""What a pump and a controller are sized by, from a walk's log (issue 15, item 5; see
:mod:`exo_pin.walk`): speed, masses carried, interaction forces, hydraulic and joint power,
and the share of a pack's weight that reaches the wearer's back.

Definitions (all over the whole log unless said otherwise; the log's samples are the
control periods, uniform in time):

- ``mean_speed_m_per_s``: the pelvis frame's forward (x) displacement over the window
  ``mean_speed_window_s`` divided by its length; the window runs from the end of the wearer's
  start ramp (:attr:`~exo_pin.human.WalkingPattern.start_ramp`) to the last sample (the whole
  log when the run stopped before the ramp ended). The pelvis position is Pinocchio's forward
  kinematics of the logged q (the floating base is the left foot, not the pelvis).
- ``back_force_rms_N`` / ``back_force_max_N``: RMS and maximum of the back strap's force
  magnitude ``hypot(Fx, Fy)`` [N] (``F_hm``: the wearer's force on the exoskeleton);
  ``cuff_force_rms_N`` / ``cuff_force_max_N`` the same per cuff.
- ``hydraulic_power_mean_W`` / ``hydraulic_power_peak_W``: ``P_s`` times the summed supply flow
  of the six valves (:func:`exo_pin.hydraulics.supply_flow`, at the logged valve command
  ``sat(u)`` and chamber pressures: exact with the valve dynamics off, the models' default),
  its mean and maximum [W]; ``hydraulic_energy_J`` its integral (rectangle rule, the log's
  sample period). The pump delivers this at ``P_s``; the return line gives back ``P_r`` times
  the return flow, not subtracted.
- ``joint_power``: per joint (q1..q6), the actuator torque times the joint rate ``tau q'``:
  ``mean_abs_W`` (mean of ``|tau q'|``), ``peak_W`` (max of ``|tau q'|``), ``positive_work_J``
  and ``negative_work_J`` (the integrals of its positive and negative parts).
- ``payload_back_share``: the mean vertical force of the back strap on the exoskeleton, ``Fy``
  (up: the wearer holds up part of the exoskeleton and pack), over the pack's weight
  ``m_p g``; 0 without a payload. ``back_vertical_force_mean_N`` is that mean force [N] (it is
  not zero without a pack: the balancing reference and the lag forces also act on the strap).
- ``ground_vertical_force_mean_N``: the mean of the ground's vertical force on both feet
  (``F_L``, ``F_R``'s y); ``ground_weight_share`` that over the weight of exoskeleton + pack +
  wearer (``computeTotalMass`` of ``exo`` plus both masses, times g): 1 when the ground carries
  all three, up to the change of vertical momentum over the log's span.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..hydraulics import JOINT_NAMES, HydraulicParameters, supply_flow
from ..model import ExoModel
from .parameters import WalkParameters

__all__ = ["GRAVITY", "hydraulic_power", "sizing_metrics"]

#: Gravity [m/s^2] for the pack's weight.
GRAVITY = 9.81


def hydraulic_power(
    hydraulics: HydraulicParameters, u: np.ndarray, P1: np.ndarray, P2: np.ndarray
) -> np.ndarray:
    """The pump's power per sample, ``P_s * sum_j Q_s,j`` [W], shape (n,).

    Args:
        u: valve commands [V], shape (n, 6) (``x_v = sat(u)``).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (n, 6).
    """
    Q = supply_flow(hydraulics, np.asarray(u, float), np.asarray(P1, float), np.asarray(P2, float))
    return hydraulics.supply_pressure * Q.sum(axis=-1)


def _pelvis_x(exo: ExoModel, q: np.ndarray) -> float:
    model, data = exo.model, exo.data
    pin.forwardKinematics(model, data, q)
    return float(pin.updateFramePlacement(model, data, exo.frame_id("pelvis")).translation[0])


def sizing_metrics(
    exo: ExoModel, hydraulics: HydraulicParameters, log, walk: WalkParameters | None = None
) -> dict:
    """The sizing metrics of the module docstring, JSON-ready, from a walk's log.

    Args:
        exo: the plant's rigid-body model (for the pelvis position).
        hydraulics: the plant's hydraulics (supply pressure, valve law).
        log: a :class:`~exo_pin.sim.SimulationLog` with ``t``, ``q``, ``v``, ``tau``,
            ``F_hm``, ``u``, ``P1``, ``P2``.
        walk: the walk's :class:`~exo_pin.walk.parameters.WalkParameters` (default: none):
            its ``payload_mass`` and ``wearer_mass`` [kg] are reported (the pack's weight scales
            ``payload_back_share``), the speed window starts after ``pattern.start_ramp`` [s].
    """
    walk = WalkParameters() if walk is None else walk
    payload_kg, wearer_mass_kg = walk.payload_mass, walk.wearer_mass
    start_ramp_s = walk.pattern.start_ramp
    out: dict = {"payload_kg": float(payload_kg), "wearer_mass_kg": float(wearer_mass_kg)}
    if log.n < 2:
        return out
    t = log["t"]
    dt = float(t[1] - t[0])
    a = int(np.searchsorted(t, start_ramp_s)) if t[-1] > start_ramp_s else 0
    a = min(a, log.n - 2)
    q = log["q"]
    span = float(t[-1] - t[a])
    out["mean_speed_m_per_s"] = (_pelvis_x(exo, q[-1]) - _pelvis_x(exo, q[a])) / span
    out["mean_speed_window_s"] = [float(t[a]), float(t[-1])]
    F = log["F_hm"]
    for name, k in (("back", 0), ("l_cuff", 1), ("r_cuff", 2)):
        mag = np.hypot(F[:, 3 * k], F[:, 3 * k + 1])
        rms, peak = float(np.sqrt(np.mean(mag**2))), float(mag.max())
        if name == "back":
            out["back_force_rms_N"], out["back_force_max_N"] = rms, peak
        else:
            out.setdefault("cuff_force_rms_N", {})[name] = rms
            out.setdefault("cuff_force_max_N", {})[name] = peak
    power = hydraulic_power(hydraulics, log["u"], log["P1"], log["P2"])
    out["hydraulic_power_mean_W"] = float(power.mean())
    out["hydraulic_power_peak_W"] = float(power.max())
    out["hydraulic_energy_J"] = float(power.sum() * dt)
    p_joint = log["tau"] * log["v"][:, 3:]
    out["joint_power"] = {
        name: {
            "mean_abs_W": float(np.abs(p_joint[:, j]).mean()),
            "peak_W": float(np.abs(p_joint[:, j]).max()),
            "positive_work_J": float(np.clip(p_joint[:, j], 0.0, None).sum() * dt),
            "negative_work_J": float(np.clip(p_joint[:, j], None, 0.0).sum() * dt),
        }
        for j, name in enumerate(JOINT_NAMES)
    }
    # the ground carries exoskeleton + pack + wearer: its mean vertical force over their weight
    # (1 up to the change of vertical momentum between the first and last sample over the span)
    carried = (pin.computeTotalMass(exo.model) + payload_kg + wearer_mass_kg) * GRAVITY
    ground = float((log["F_L"][:, 1] + log["F_R"][:, 1]).mean())
    out["ground_vertical_force_mean_N"] = ground
    out["ground_weight_share"] = ground / carried
    lift = float(F[:, 1].mean())
    out["back_vertical_force_mean_N"] = lift
    out["payload_back_share"] = lift / (payload_kg * GRAVITY) if payload_kg > 0.0 else 0.0
    if not math.isfinite(out["mean_speed_m_per_s"]):
        out["mean_speed_m_per_s"] = None
    return out
