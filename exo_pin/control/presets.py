"""The controllers of the paper's comparison, built from one documented gain set.

``build_controller(name, ...)`` with ``name`` one of:

- ``"C1"``: decentralised PID with velocity feed-forward (Eq. 50) tracking a prescribed
  joint trajectory (Set 1);
- ``"C2"``: the adaptive robust controller (Eqs. 39-45) tracking the same (Set 1);
- ``"FARC+C1"``, ``"FARC+C2"``: FARC intent inference (Eqs. 36-38) over C1 / C2 (Sets 2-4).

The gain set (:data:`GAINS`): C2 keeps the paper's gains (§4.1, with one documented
deviation); C1 and FARC (over either low level) are tuned by the documented procedure of
``docs/tuning.md``: a grid sweep (``sweeps/tune_c1.toml``, ``tune_c1_dsp.toml``,
``tune_farc.toml``, ``tune_farc_dsp.toml``, ``tune_farc_c1.toml``, ``tune_farc_c1_dsp.toml``,
run with ``exo-pin sweep``) on the realistic plant
(models/hydraulics.toml) at the design interface, and one stated criterion for every
controller (:data:`exo_pin.tuning.CRITERION`): the best score among the gain sets that
complete every run of the sweep without a fault and whose neighbour with the margin gain
(C1's K_p, FARC's K1) at exactly twice its value does too (a gain margin of 2; both grids
hold each value's double with intermediate values, 10, 15, 20, 30, ... and 25, 35, 50, 70,
...), FARC's K1 also below its damping-loop bound at 200 N s/m. FARC+C1 runs FARC+C2's grid
and C1's K_p inside the cascade besides.

- C1 (Eq. 50; ``sweeps/tune_c1.toml``, 216 runs of Set 1): single support K_p = 40 V/rad,
  K_I = 40 V/(rad s), K_d = 0, the cylinder-based velocity feed-forward at the nominal inverse
  flow gain (``flow_feedforward = 1``, see :class:`~exo_pin.control.pid.PIDGains`); mean
  tracking RMS 1.24 mrad (the paper's K_p = K_I = 10 with the half feed-forward of the former
  presets: 20.3 mrad on the same plant). K_p = 60 and 80 with integral action track better
  (0.86-1.06 and 0.70-1.17 mrad), but every run at their doubles K_p = 120 and 160 faults
  within 0.62 s, so they have no margin. Double support (flow-normalised gains,
  ``sweeps/tune_c1_dsp.toml``, 81 runs): K_p = 30 1/s, K_I = 0, K_d = 0.03, V_f = 1 (the
  nominal inverse flow gain); 2.22 mrad (the former K_p = 10: 6.6 mrad; K_p = 20, chosen on
  the former grid of doubles: 3.32 mrad; K_d = 0 tracks 2.22 mrad too). No integral action:
  six integrators on the 3-DoF closed chain drift along its internal load (measured at
  K_p = 20: the smallest chamber pressure falls 0.11 MPa per period with K_I = 10, 0.33 MPa
  with K_I = 40, which tracks 1.34 mrad; with cavitation the drift no longer faults, it
  empties a chamber), a stated rule of the sweep. K_p = 40 and 60 score 1.66 and 1.11 mrad
  but their doubles fault (K_p = 80 at 1.3-1.5 s, 120 at 0.24 s).
  Why K_d stays 0 (measured, ``scripts/c1_derivative_modes.py`` and the sweep): in a
  flow-controlled cylinder the derivative term is not damping. ``u = -K_d q'`` asks the valve
  for a flow in proportion to the piston speed, which acts like a larger piston area: it
  stiffens the oil columns and raises the swing leg's lightly loaded modes (knee and ankle,
  48-330 Hz), where the 50 Hz velocity filter's phase lag (and the sampling) turns it into
  negative damping. Linearised at the Set 1 stance with K_p = 40: K_d = 0.3 V s/rad already
  gives the swing knee's 69 Hz mode a damping ratio of -0.015, K_d = 1 -0.08 (the sweep: it
  faults at 0.21 s for every K_p), the paper's K_d = 15-30 modes at 110-220 Hz with -0.34 (the
  plant faults within 0.02 s, oscillating at 210-320 Hz in the swing knee and ankle). A faster
  velocity filter only moves the instability up (5 kHz: at 875 Hz). It is not, as the former
  note said, the ~9 Hz stance mode.
- C2: the paper's gains, left-support set for every phase but double support, which gets the
  double-support set; the adaptation of the lumped disturbance Delta3 (Eq. 44) is on, at
  rate 2000 (the paper sets every rate to zero "for simplicity"). Measured (full Set 3, LSP,
  the former plant): with rate 0 the unmodelled 2.72 kg on the swing shank raises C2's
  tracking error from 0.8 to 12 mrad. Eq. 43 compensates the valve's null leakage (K_c,
  :mod:`exo_pin.control.arc`).
- FARC+C2 (``sweeps/tune_farc.toml``, ``tune_farc_dsp.toml``: K1, Gamma1 (every component)
  and the differentiator's bandwidth, 72 sets per phase, each on Set 2 without and with Set
  4's 100 N s/m; 144 runs per phase). K1 and Gamma1 are read as rates (K1 K_f, Gamma1 K_f,
  see :mod:`exo_pin.control.intent`). Both phases: K1 = 140 rad/s, Gamma1 = 1e4, bandwidth
  1500 rad/s; back force RMS 0.92 N (LSP), 0.86 N (DSP) at the design interface (the former
  K1 = 200 with the paper's Gamma1: 25 N). K1 = 200-400 score the same within 4 % but lie
  above the damping-loop bound at 200 N s/m (186 rad/s,
  :func:`~exo_pin.control.stability.damping_loop_bound`); at Set 4's 100 N s/m the bound is
  366 rad/s (the plant's onset: 0.90-0.94 of it, ``tests/test_stability.py``), so K1 = 140
  keeps a margin of 2.6 there and 1.3 at the top of a strap damper's range.
- FARC+C1 (``sweeps/tune_farc_c1.toml``, ``tune_farc_c1_dsp.toml``): the same FARC grid and
  C1's K_p inside the cascade besides (10-40 V/rad in left support, 10-30 1/s in double;
  C1's other gains as above), 720 and 576 runs: more effort than FARC+C2's, never less. Its
  low level is the :data:`LOW_LEVEL_OF_FARC_C1` entry. No set is admissible. In left support
  no run of Set 2 completes (the stance hip's or knee's chamber pressure above P_s + margin
  within 0.05-2.6 s); in double support five sets complete both runs (81-83 N) but not their
  K1's double. The presets hold the longest-running set of each phase (C1's K_p = 10 and 15,
  K1 = 25 rad/s, Gamma1 = 100, 300 rad/s), reported as the fallback, not as a tuned choice.
  Measured why (docs/tuning.md): with the wearer coupled through 1e4 N/m, FARC's force loop
  must be fast to keep the force small (the force is about K x_h' / K1), but C1's own loop
  closes at about K_p K_q0 / (A h) ~ 30 rad/s; below that K1 the lag force overloads the
  stance hip (120-330 N), above it the cascade oscillates; with the fault threshold raised to
  the valve's 210 bar rating the forces still grow to 400-1900 N. C1 tracking the wearer's
  motion directly through the same interface (no FARC) runs with at most 28 N.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ..exceptions import ParameterError, UnknownNameError
from .arc import AdaptiveRobustLowLevel, ARCGains
from .controller import CascadeController, TrajectoryReference
from .differentiator import DifferentiatorFactory
from .intent import FARCGains, ForceIntentInference
from .pid import PIDGains, PIDLowLevel

__all__ = ["CONTROLLER_NAMES", "GAINS", "LOW_LEVEL_OF_FARC_C1", "build_controller", "gains_summary"]

CONTROLLER_NAMES = ("C1", "C2", "FARC+C1", "FARC+C2")

_C1_SINGLE = PIDGains(kp=(40.0,) * 6, ki=(40.0,) * 6, kd=(0.0,) * 6, vf=(0.0,) * 6, flow_feedforward=1.0)
_C1_DOUBLE = PIDGains(kp=(30.0,) * 6, ki=(0.0,) * 6, kd=(0.03,) * 6, vf=(1.0,) * 6, flow_normalized=True)
_C2_DISTURBANCE_RATE = 2000.0


def _farc(phase: str, low: str, K1: float, gamma: float, bandwidth: float) -> FARCGains:
    """The paper's FARC gains for (phase, low level) with the tuned K1, Gamma1 (every
    component) and differentiator bandwidth (docs/tuning.md)."""
    return dataclasses.replace(
        FARCGains.paper(phase, low), K1=(K1,) * 9, gamma=(gamma,) * 9, differentiator_bandwidth=bandwidth
    )


#: The key of :data:`GAINS` whose C1 gains FARC+C1's low level runs (C1's own entry, "C1",
#: is the trajectory-tracking C1 of Set 1; inside the cascade its K_p is tuned anew).
LOW_LEVEL_OF_FARC_C1 = "C1 in FARC+C1"

#: The one gain set used for every scenario (controller -> phase name -> gains; "default" for
#: the other phases), and FARC+C1's low level under :data:`LOW_LEVEL_OF_FARC_C1`.
GAINS: dict[str, dict[str, Any]] = {
    "C1": {"DSP": _C1_DOUBLE, "default": _C1_SINGLE},
    "C2": {
        "DSP": dataclasses.replace(ARCGains.paper("DSP"), disturbance_rate=_C2_DISTURBANCE_RATE),
        "default": dataclasses.replace(ARCGains.paper("LSP"), disturbance_rate=_C2_DISTURBANCE_RATE),
    },
    # tune_farc_c1*.toml: no set is admissible for FARC+C1; these are the longest-running ones
    "FARC+C1": {
        "DSP": _farc("DSP", "C1", 25.0, 100.0, 300.0),
        "default": _farc("LSP", "C1", 25.0, 100.0, 300.0),
    },
    # FARC+C1's low level (tune_farc_c1*.toml: C1's K_p inside the cascade, C1's other gains)
    LOW_LEVEL_OF_FARC_C1: {
        "DSP": dataclasses.replace(_C1_DOUBLE, kp=(15.0,) * 6),
        "default": dataclasses.replace(_C1_SINGLE, kp=(10.0,) * 6),
    },
    "FARC+C2": {
        "DSP": _farc("DSP", "C2", 140.0, 1e4, 1500.0),
        "default": _farc("LSP", "C2", 140.0, 1e4, 1500.0),
    },
}


def build_controller(
    name: str,
    *,
    human=None,
    reference=None,
    interface=None,
    gains: dict | None = None,
    backend: str = "compiled",
    differentiator: DifferentiatorFactory | None = None,
    balance=None,
):
    """A controller of the comparison.

    Args:
        name: one of :data:`CONTROLLER_NAMES`.
        human: the human motion (``exo_pin.human.HumanMotion``); C1 and C2 track its joint
            trajectory (Set 1). Unused by the FARC controllers.
        reference: the independent joints' reference (``SinusoidReference``) for exact
            desired accelerations in Set 1.
        interface: the controller's nominal interface parameters (FARC's K_f).
        gains: overrides of :data:`GAINS` entries, same layout (FARC+C1's low level reads
            the :data:`LOW_LEVEL_OF_FARC_C1` entry, "C1" when the table has none).
        backend: ``"compiled"`` (default) or ``"reference"`` for FARC and C2 (C1 has one path).
        differentiator: FARC's differentiator factory (default its StateVariableFilter).
        balance: FARC's force reference (:class:`~exo_pin.control.balance.BalanceReference`,
            beyond the paper); None: the paper's FARC.
    """
    table = {**GAINS, **(gains or {})}
    if name not in CONTROLLER_NAMES:
        raise UnknownNameError("controller", name, CONTROLLER_NAMES)
    if name in ("C1", "C2"):
        if human is None:
            raise ParameterError(f"controller {name}: needs the human motion to track (Set 1)")
        high = TrajectoryReference.from_human(human, reference)
    else:
        high = ForceIntentInference(
            table[name], interface=interface, differentiator=differentiator, backend=backend, balance=balance
        )
    if name == "C1":
        low = PIDLowLevel(table["C1"])
    elif name == "FARC+C1":
        low = PIDLowLevel(table.get(LOW_LEVEL_OF_FARC_C1, table["C1"]))
    else:
        low = AdaptiveRobustLowLevel(table["C2"], backend=backend)
    return CascadeController(high, low, name=name)


def gains_summary() -> dict:
    """The gain set as plain data (for metrics.json)."""
    out: dict[str, Any] = {}
    for name, per_phase in GAINS.items():
        out[name] = {phase: dataclasses.asdict(g) for phase, g in per_phase.items()}
    return out
