"""The walk's parameters and the controller settings it uses (see :mod:`exo_pin.walk`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from .. import _validate
from ..control.balance import BalanceReference
from ..exceptions import ParameterError
from ..human import WalkingPattern
from ..interface import InterfaceParameters

__all__ = [
    "BLEND_STRIDE",
    "BLEND_TIME",
    "CONTACT_DEFAULTS",
    "CONTACT_MODELS",
    "HIP_HEIGHT_HARMONICS",
    "LOG_RATE",
    "MAX_PAYLOAD_KG",
    "NORMAL_FORCE_MARGIN",
    "PAYLOAD_BODY",
    "PAYLOAD_COM",
    "START_ACCELERATION",
    "START_RAMP_MIN",
    "TOE_CLEARANCE",
    "UNLOAD_TANGENTIAL",
    "WEARER_BALANCE_MARGIN",
    "WEARER_MASS",
    "WalkParameters",
    "blend_time_for",
    "start_ramp_for",
    "walk_gain_overrides",
]

#: The walk's ground contact models (:attr:`WalkParameters.contact`).
CONTACT_MODELS = ("unilateral", "phase")

#: The contact-aware allocation's margin on the predicted normal ground forces [N].
NORMAL_FORCE_MARGIN = 30.0

#: The pack's link: it is rigidly fixed to the back frame, which is part of the pelvis link.
PAYLOAD_BODY = "pelvis"

#: The pack's centre of mass in the pelvis frame (x forward, y up, z lateral) [m]: at the back
#: frame's origin (the back strap's frame), in the sagittal plane -- a pack carried flat on the
#: frame. 10 cm further back (-0.22) a 20 kg pack puts the centre of mass of exoskeleton and
#: pack behind the stance heel in the walk's first pose, and the foot tips at once (docs/walk.md).
PAYLOAD_COM = (-0.12, 0.35, 0.0)

#: The walk log's default rate [Hz] (:attr:`WalkParameters.log_rate`): the control rate is 10 kHz.
LOG_RATE = 1000.0

#: The largest pack the walk accepts [kg] (a pack beyond it is a typing error, not a load).
MAX_PAYLOAD_KG = 100.0


def walk_gain_overrides(
    normal_force_margin: float | None = NORMAL_FORCE_MARGIN,
    *,
    point_margin: float | None = None,
    double_support_margin: float | None = None,
    allocation_mu: float | None = None,
    relax: bool = False,
    human_feedforward: float = 0.0,
    heel_strike_K4: float | None = None,
    allocation_smoothing: int = 0,
    unload_tangential: float = math.inf,
    swing_ground_known: bool = False,
) -> dict:
    """The walk's override of :data:`exo_pin.control.presets.GAINS`: C2 runs its single-support
    set (the paper's LSP gains, K2 = 40, K3 = 100, K4 = 100) in every phase, with
    contact-aware allocation and the impact-aware observer reset.

    - Single-support gains in double support. With the paper's double-support set (K2 = 320,
      K3 = K4 = 800) and the ratio-rule allocation, entering DSP from RHS (foot flat) ends in
      a pressure fault within 1 ms (measured: left-ankle P1 > 7.5 MPa at the first foot flat)
      -- the ratio rule asks for an instant load split (P_Ld from ~300 N to ~7900 N, beyond the
      cylinder bounds) and K4 = 800 drives the valves to saturation. The Sets start in DSP with
      matched pressures and never meet that step.
    - ``contact=ContactAllocation(normal_margin=normal_force_margin, ...)``: in heel strike,
      double support and toe off the allocation QP keeps every contact's predicted normal
      ground force >= the margin (default 30 N; the ratio rule stays the objective in double
      support). Without it (``normal_force_margin=None``: the plain allocation, the ratio rule
      in DSP) the feet pull on the ground at heel off (down to -490 N). With the unilateral
      contact the walk also asks for ``point_margin`` (each flat foot's heel and toe shares:
      the centre of pressure inside the foot; ``double_support_margin`` in double support),
      friction rows at ``allocation_mu`` and
      ``relax`` (single support relaxed to keep them too;
      :class:`~exo_pin.control.contact_allocation.ContactAllocation`).
    - ``impact_observer=True``: at a heel strike or foot flat C2's velocity estimate goes
      through the plastic impact map the plant applies to the true velocity. Without it the
      observer starts the new phase with the pre-impact velocity, the load-force feedforward
      ``beta q_v x'`` is wrong for ~25 ms and the actual load forces leave the allocated ones
      (6-step walk without it: 485 samples with a negative normal force, down to -185 N, most
      of them in the first milliseconds after a heel strike).
    - FARC+C2 keeps the gains the walk was developed with (K1 = 200 rad/s, the paper's Gamma1,
      1500 rad/s), not the Sets' tuned ones (docs/tuning.md: K1 = 140, Gamma1 = 1e4). Measured
      (one step, phase contact, at the former tuned K1 = 100): with the tuned gains the back
      force falls from 16 N to about 2 N RMS, but a foot pulls on the ground after a heel
      strike (normal force down to -32 N, 8 infeasible samples; with these: +8.1 N, none);
      tuning FARC for the walk is open.
    - ``heel_strike_K4``: with a value, C2's load-force gain in heel strike (RHS, LHS) [1/s]. On
      feet that can lift (the unilateral walk) the new heel's load follows the allocation with
      the pressure loop's lag (K4 = 100: 10 ms) and unloads again before it arrives (measured:
      36 N of a predicted 85 N when the allocation moved on, the heel lifted 8 ms after the
      strike and the phase bounced RHS/LSP four times); K4 = 200 there lands it (RHS -> DSP
      once), 300 made the stance foot roll onto its toe. With ``allocation_smoothing`` the
      walk goes further without it (the unilateral default: off).
    - ``allocation_smoothing`` (samples, :attr:`~exo_pin.control.contact_allocation.ContactAllocation.smoothing_samples`):
      the overactuated phases' allocation moves towards the QP's solution by 1/n per sample.
    - ``unload_tangential`` [N] (:attr:`~exo_pin.control.contact_allocation.ContactAllocation.unload_tangential`):
      an unloading toe's tangential force ramps to it with its normal force (inf: free).
    - ``swing_ground_known`` (:attr:`~exo_pin.control.arc.ARCGains.swing_ground_known`): the
      ground's measured force on a swing foot is a known wrench of C2's dynamics.
    - ``human_feedforward`` (FARC, :attr:`~exo_pin.control.intent.FARCGains.human_feedforward`):
      0 for the paper's FARC (the phase-locked walk), 1 to remove the lag force K v / K1 with
      the wearer's measured pose.
    """
    from ..control.allocation import ContactAllocation
    from ..control.arc import ARCGains
    from ..control.intent import FARCGains
    from ..control.presets import GAINS

    contact = None
    if normal_force_margin is not None:
        contact = ContactAllocation(
            normal_margin=normal_force_margin,
            mu=allocation_mu,
            point_margin=point_margin,
            double_support_margin=double_support_margin,
            relax=relax,
            smoothing_samples=int(allocation_smoothing),
            unload_tangential=float(unload_tangential),
        )
    gains = replace(
        ARCGains.paper("LSP"),
        contact=contact,
        impact_observer=True,
        swing_ground_known=bool(swing_ground_known),
    )
    c2 = {"DSP": gains, "default": gains}
    if heel_strike_K4 is not None:
        c2.update({name: replace(gains, K4=float(heel_strike_K4)) for name in ("RHS", "LHS")})
    out: dict = {
        "C2": c2,
        "FARC+C1": dict(GAINS["FARC+C1"]),
        "FARC+C2": {
            phase: replace(FARCGains.paper(name, "C2"), K1=(200.0,) * 9, differentiator_bandwidth=1500.0)
            for phase, name in (("DSP", "DSP"), ("default", "LSP"))
        },
    }
    if human_feedforward:
        for name in ("FARC+C1", "FARC+C2"):
            out[name] = {k: replace(v, human_feedforward=human_feedforward) for k, v in out[name].items()}
    return out


#: The default wearer [kg] of the unilateral walk: the 75 kg load BLEEX was designed to carry
#: (Zoss, Kazerooni and Chu, "Biomechanical design of the Berkeley lower extremity exoskeleton
#: (BLEEX)", IEEE/ASME Trans. Mechatronics 11(2), 2006), close to an adult man's mean mass.
WEARER_MASS = 75.0

#: The wearer's largest forward acceleration when starting to walk [m/s^2] and the shortest
#: start ramp [s] (:func:`start_ramp_for`).
START_ACCELERATION = 1.0
START_RAMP_MIN = 0.6


#: The walk's blend of FARC's invkine jumps [s] at its default stride (55 steps/min, 2.18 s)
#: (:func:`blend_time_for`).
BLEND_TIME = 0.1
BLEND_STRIDE = 120.0 / 55.0


def blend_time_for(stride_time: float) -> float:
    """The blend time [s] for a stride of ``stride_time`` [s]: :data:`BLEND_TIME` at the
    default stride, in proportion to the stride otherwise (at most :data:`BLEND_TIME`).

    The blend absorbs the jump of FARC's invkine at a heel strike or foot flat
    (:class:`~exo_pin.control.differentiator.BumplessFilter`). It should end within the phase
    it starts in, whose length is a fraction of the stride: when the next switch changes C2's
    independent coordinates mid-blend, they start with the blend's remaining offset as a
    tracking error. At 100 steps/min the double support after foot flat lasts 44 ms, and with
    0.1 s (and the pendulum hip) the switch to toe off found the stance ankle 17 mrad from its
    target (C2's virtual torque 130 -> 1 130 N m, the allocation infeasible); docs/walk.md.
    The rule keeps 0.1 s at the default stride and never lengthens the blend.
    """
    return BLEND_TIME * min(1.0, float(stride_time) / BLEND_STRIDE)


def start_ramp_for(speed: float) -> float:
    """The unilateral walk's default start ramp [s] for a walk at ``speed`` [m/s]: the wearer
    reaches the speed with a peak acceleration of :data:`START_ACCELERATION` (the ramp's clock
    rate is a quintic smoothstep, whose peak slope is 15/8 of its mean), never in less than
    :data:`START_RAMP_MIN`: ``max(0.6, 1.875 v / 1.0)``. At 0.32 m/s that is the 0.6 s ramp the
    walk was developed with; at 1 m/s 1.875 s, about one and a half strides at 100 steps/min
    (with 0.6 s the stance foot rocks back onto its heel in the first 0.35 s of a 1 m/s walk:
    the exoskeleton's inertia, accelerated forward at up to 3 m/s^2 above its feet; docs/walk.md)."""
    return max(START_RAMP_MIN, 1.875 * float(speed) / START_ACCELERATION)


#: The balancing reference's normal margin on each flat foot's heel and toe [N] with a wearer
#: on the plates (True balance; without a wearer its default, 40 N). Measured (4 steps, 75 kg):
#: at 40 N the walk ratio's 0.3 m/s pace (54.8 steps/min x 0.329 m) stopped at 0.48 s, the new
#: stance foot rocking onto its heel after the first toe off; at 80 N it completes (3.6 N back
#: force RMS) and the default pace with 3 unplanned lift-offs instead of 6. Without a wearer
#: 80 N stops the walk at 0.26 s (40 N completes).
WEARER_BALANCE_MARGIN = 80.0

#: The end of an unloading toe's tangential-force ramp [N] (:attr:`WalkParameters.unload_tangential`).
#: Without it (the toe's normal force alone ramped to -40 N) the toe kept a tangential load as
#: its normal force fell, slid, and C2's pinned-toe model no longer matched it: at 1 m/s with
#: 20 kg (and gait initiation) the toe slid loaded for 0.23 s and the walk stopped in the first
#: toe off; the 6-step default walk's largest stance slip was 0.40 mm (0.015 mm with it;
#: docs/walk.md, "A toe off that sheds its load").
UNLOAD_TANGENTIAL = 1.0

#: The harmonics of the wearer's hip height the unilateral walk keeps
#: (:attr:`WalkParameters.height_harmonics`, :attr:`~exo_pin.human.WalkingPattern.height_harmonics`);
#: the phase walk keeps the clinical profile (0) and its results.
HIP_HEIGHT_HARMONICS = 2

#: The wearer's extra swing-foot height early in the swing [m] in the unilateral walk
#: (:attr:`WalkParameters.toe_clearance`, :attr:`~exo_pin.human.WalkingPattern.toe_clearance`:
#: 3 mm within the swing's first 40 ms). Without it the swing starts at rest and its toe rises
#: 0.25 mm in the first 25 ms at the default pace; the exoskeleton's toe, which lags the wearer's
#: by about as much, touched the ground again after its toe off, the supervisor stepped back
#: into the toe's phase and pinned it while the wearer's foot swung on (the swing cuff's force
#: rose to 215 N in the 4-step walk with the relaxed allocation; 100 N with it). The phase walk
#: keeps its results (0).
TOE_CLEARANCE = 3e-3

#: Per contact model, the walk's defaults of the settings left None in :class:`WalkParameters`:
#: the phase-locked walk is the paper's set-up (and today's results); the unilateral walk needs
#: the wearer's pose feed-forward, contact-aware rows in every phase, FARC's balancing force
#: reference (:mod:`exo_pin.control.balance`) and a start from rest (``start_ramp`` [s]: the
#: dynamic start jolts the stance foot off the ground within 2 ms; docs/walk.md). Its relaxed
#: allocation (``relax``) and toe clearance (:data:`TOE_CLEARANCE`) together walk straps of
#: 4.5-20 kN/m (4 steps; without them it stopped in its first heel off at 2.1-6 kN/m;
#: docs/walk.md, "A toe that clears the ground").
CONTACT_DEFAULTS: dict[str, dict] = {
    "phase": {
        "dynamic_start": False,
        "human_feedforward": 0.0,
        "point_margin": None,
        "allocation_mu": None,
        "relax": False,
        "balance": False,
        "start_ramp": 0.0,
        "heel_strike_K4": 0.0,
        "allocation_smoothing": 0,
        "unload_tangential": math.inf,
        "wearer_mass": 0.0,
        "standing_start": False,
        "pendulum_height": 0.0,
        "height_harmonics": 0,
        "swing_ground": False,
        "toe_clearance": 0.0,
    },
    "unilateral": {
        "dynamic_start": False,
        "human_feedforward": 1.0,
        "point_margin": 5.0,
        "allocation_mu": 0.7,
        "relax": True,
        "balance": True,
        "start_ramp": START_RAMP_MIN,  # None: start_ramp_for(pattern.speed)
        "heel_strike_K4": 0.0,
        "allocation_smoothing": 50,
        "unload_tangential": UNLOAD_TANGENTIAL,
        "wearer_mass": WEARER_MASS,
        "standing_start": True,
        "pendulum_height": 0.0,
        "height_harmonics": HIP_HEIGHT_HARMONICS,
        "swing_ground": False,
        "toe_clearance": TOE_CLEARANCE,
    },
}


@dataclass(frozen=True)
class WalkParameters:
    """Parameters of a walk.

    Attributes:
        pattern: the human's walk (steps, step length [m], cadence [steps/min], gait
            adaptations), :class:`exo_pin.human.WalkingPattern`.
        translational_stiffness: interface stiffness of x and y at back and cuffs [N/m].
        rotational_stiffness: interface stiffness of theta [N m/rad].
        controller: a controller of :data:`exo_pin.control.presets.CONTROLLER_NAMES` with a
            FARC high level (the walk has no joint reference to track).
        dt: plant and controller step [s].
        plant_substeps: the plant integrates this many steps of ``dt / n`` per control period
            (the controller still samples every ``dt``): only the integration step changes, the
            measure of a result's noise floor (docs/walk.md, "The walk's noise floor"); 1 (default):
            one plant step per control period.
        switch_tolerance: height [m] at which a free heel or toe switch closes.
        mu: Coulomb friction coefficient [-]: the unilateral contact's, and the feasibility
            report's.
        dynamic_start: the plant starts mid-stride at the wearer's configuration and velocity
            with the chamber pressures that give it the wearer's acceleration
            (:func:`exo_pin.plant.static_initial_state` with an acceleration), and the
            controller's observers seeded with that velocity; False: pressures that hold it
            still (the exoskeleton then starts by braking).
        wearer_mass: the wearer's mass [kg] standing on the foot plates
            (:class:`~exo_pin.human.wearer.WearerLoad`); 0 for none; None: the contact
            model's default (unilateral :data:`WEARER_MASS`, phase 0: the paper's walk).
        payload_mass: a pack on the back frame [kg], 0 <= m <= :data:`MAX_PAYLOAD_KG`; 0 for
            none. A point mass at ``payload_com`` on the pelvis link of the plant's model
            (:meth:`exo_pin.model.ExoModel.with_added_mass`, as Set 3's ``[payload]``).
        payload_com: the pack's centre of mass in the pelvis frame [m], 3 numbers (default
            :data:`PAYLOAD_COM`).
        payload_known: the controller's nominal model carries the pack too (True) or is the
            exoskeleton alone (False: an unknown load, as in Set 3).
        log_rate: samples per second kept in the log [Hz] (default :data:`LOG_RATE`, 1 kHz):
            the simulator's decimation (``SimulationOptions.log_every`` = 1 / (dt log_rate),
            a whole number >= 1, :attr:`log_every`); the walk's metrics are computed from the
            kept samples (docs/walk.md says what that changes). ``1 / dt`` keeps every sample.
        contact: ``"unilateral"`` (heel and toe points that lift, tip and slide, decided by the
            plant; :mod:`exo_pin.contact`) or ``"phase"`` (the paper's phase-locked contacts,
            switched by a supervisor).
        max_constraint_residual: constraint drift [m, rad] that stops the run.
        blend_time: how long the desired motion takes to absorb the jump of FARC's invkine
            at a phase switch [s] (:class:`~exo_pin.control.differentiator.BumplessFilter`).
            None (default): :func:`blend_time_for` the pattern's stride, 0.1 s at the default
            55 steps/min and shorter in proportion at a faster cadence.
        normal_force_margin: C2's contact-aware allocation keeps the predicted normal ground
            forces >= this [N] (:func:`walk_gain_overrides`); None: the plain allocation.
        human_feedforward, point_margin, allocation_mu, relax: the controller's settings of
            :func:`walk_gain_overrides`.
        double_support_margin: in double support, each flat foot's heel and toe shares of the
            allocated load stay >= this [N] instead of ``point_margin``. None: the balancing
            reference's normal margin (80 N with a wearer), so that C2's load split has the
            margins under which the reference found the stance feasible (measured: 0.3 m/s
            with 20 kg completes 4 steps, at 5 N it stopped in the third; docs/walk.md, "The
            load split the reference assumes"); ``point_margin`` without a reference.
        balance: FARC's balancing force reference
            (:class:`~exo_pin.control.balance.BalanceReference`; True: its defaults, with a
            wearer the normal margin :data:`WEARER_BALANCE_MARGIN`; False: none).
        allocation_smoothing: samples over which the overactuated phases' allocation moves to
            the QP's solution (:func:`walk_gain_overrides`); 0: at once.
        unload_tangential: at a toe off, the unloading toe's predicted tangential force ramps
            to at most this [N] with its normal force (:func:`walk_gain_overrides`); inf: no
            bound. None: the contact model's default (unilateral :data:`UNLOAD_TANGENTIAL`).
        heel_strike_K4: C2's K4 in heel strike [1/s] (:func:`walk_gain_overrides`); 0: the
            other phases' (K4 = 100).
        start_ramp: the wearer starts at rest and reaches the gait's pace over this time [s]
            (:attr:`~exo_pin.human.WalkingPattern.start_ramp`; it replaces the pattern's);
            None: unilateral :func:`start_ramp_for` the pattern's speed, phase 0.
        standing_start: the walk starts standing on both flat feet (the pattern's
            ``start_fraction`` replaced by :attr:`~exo_pin.human.WalkingPattern.standing_start`,
            the middle of the double support after a right heel strike; with the start ramp at
            rest, the chamber pressures holding that stance), the first step the left foot's;
            False: the pattern's start (by default in left single support, the right foot in
            its swing). None: the contact model's default (unilateral True, phase False).
        pendulum_height: the wearer's hip as a linear inverted pendulum of this height [m]
            (:attr:`~exo_pin.human.WalkingPattern.pendulum_height`, it replaces the pattern's);
            0: the hip at the gait's pace. None: the contact model's default (0).
        height_harmonics: the harmonics of the clinical hip height the wearer keeps
            (:attr:`~exo_pin.human.WalkingPattern.height_harmonics`, it replaces the
            pattern's); 0: the clinical profile. None: the contact model's default
            (unilateral :data:`HIP_HEIGHT_HARMONICS`, phase 0).
        swing_ground: the swing knows the ground: C2 counts the ground's measured force on a
            foot its phase holds in the air as a known wrench
            (:attr:`~exo_pin.control.arc.ARCGains.swing_ground_known`), and the supervisor
            keeps the swing when the toe grazes the ground again after toe off
            (:class:`~exo_pin.control.supervisor.ContactSwitchSupervisor`'s
            ``keep_swing_on_graze``). Only with the unilateral contact (its plant measures the
            soles' loads). None: the contact model's default, False (off: at 0.3 and 0.6 m/s it
            saturated the valves at a toe graze, docs/walk.md, "The trailing foot's lag, the swing and the ground").
        toe_clearance: the wearer's extra swing-foot height early in the swing [m]
            (:attr:`~exo_pin.human.WalkingPattern.toe_clearance`, it replaces the pattern's);
            0: none. None: the contact model's default (unilateral :data:`TOE_CLEARANCE`,
            phase 0).
        dynamic_start, human_feedforward, point_margin, allocation_mu, relax: None takes the
            contact model's default (:data:`CONTACT_DEFAULTS`).
    """

    pattern: WalkingPattern = field(default_factory=WalkingPattern)
    translational_stiffness: float = 1e4
    rotational_stiffness: float = 500.0
    controller: str = "FARC+C2"
    dt: float = 1e-4
    plant_substeps: int = 1
    switch_tolerance: float = 1e-4
    mu: float = 0.8
    max_constraint_residual: float = 1e-6
    blend_time: float | None = None
    normal_force_margin: float | None = NORMAL_FORCE_MARGIN
    contact: str = "unilateral"
    wearer_mass: float | None = None
    payload_mass: float = 0.0
    payload_com: tuple[float, float, float] = PAYLOAD_COM
    payload_known: bool = True
    log_rate: float = LOG_RATE
    dynamic_start: bool | None = None
    human_feedforward: float | None = None
    point_margin: float | None = None
    double_support_margin: float | None = None
    allocation_mu: float | None = None
    relax: bool | None = None
    balance: BalanceReference | bool | None = None
    start_ramp: float | None = None
    heel_strike_K4: float | None = None
    allocation_smoothing: int | None = None
    unload_tangential: float | None = None
    standing_start: bool | None = None
    pendulum_height: float | None = None
    height_harmonics: int | None = None
    swing_ground: bool | None = None
    toe_clearance: float | None = None

    def __post_init__(self):
        if self.wearer_mass is not None and (
            isinstance(self.wearer_mass, bool)
            or not isinstance(self.wearer_mass, int | float)
            or not (math.isfinite(self.wearer_mass) and self.wearer_mass >= 0.0)
        ):
            raise ParameterError(
                f"WalkParameters.wearer_mass: expected a number >= 0 [kg], got {self.wearer_mass!r}"
            )
        m = self.payload_mass
        if (
            isinstance(m, bool)
            or not isinstance(m, int | float)
            or not (math.isfinite(m) and 0.0 <= m <= MAX_PAYLOAD_KG)
        ):
            raise ParameterError(
                f"WalkParameters.payload_mass: expected a number in [0, {MAX_PAYLOAD_KG:g}] [kg], got {m!r}"
            )
        object.__setattr__(self, "payload_mass", float(m))
        com = tuple(_validate.vector("WalkParameters.payload_com", self.payload_com, 3))
        object.__setattr__(self, "payload_com", tuple(float(c) for c in com))
        if not isinstance(self.payload_known, bool):
            raise ParameterError(
                f"WalkParameters.payload_known: expected True or False, got {self.payload_known!r}"
            )
        rate = self.log_rate
        if (
            isinstance(rate, bool)
            or not isinstance(rate, int | float)
            or not (math.isfinite(rate) and rate > 0)
        ):
            raise ParameterError(f"WalkParameters.log_rate: expected a positive rate [Hz], got {rate!r}")
        if isinstance(self.dt, int | float) and math.isfinite(self.dt) and self.dt > 0:
            ratio = 1.0 / (self.dt * rate)
            if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6 * ratio:
                raise ParameterError(
                    f"WalkParameters.log_rate: expected {1.0 / self.dt:g} Hz (the control rate) divided by a "
                    f"whole number, e.g. 1000, got {rate!r}"
                )
        object.__setattr__(self, "log_rate", float(rate))
        if self.contact not in CONTACT_MODELS:
            raise ParameterError(
                f"WalkParameters.contact: expected one of {list(CONTACT_MODELS)}, got {self.contact!r}"
            )
        if (
            self.start_ramp is None
            and self.contact == "unilateral"
            and isinstance(self.pattern, WalkingPattern)
        ):
            object.__setattr__(self, "start_ramp", start_ramp_for(self.pattern.speed))
        for name, value in CONTACT_DEFAULTS[self.contact].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        ramp = self.start_ramp
        if (
            isinstance(ramp, bool)
            or not isinstance(ramp, int | float)
            or not (math.isfinite(ramp) and ramp >= 0.0)
        ):
            raise ParameterError(f"WalkParameters.start_ramp: expected a time >= 0 [s], got {ramp!r}")
        if not isinstance(self.pattern, WalkingPattern):
            raise ParameterError(f"WalkParameters.pattern: expected a WalkingPattern, got {self.pattern!r}")
        object.__setattr__(self, "pattern", replace(self.pattern, start_ramp=float(ramp)))
        h = self.pendulum_height
        if isinstance(h, bool) or not isinstance(h, int | float) or not (math.isfinite(h) and h >= 0.0):
            raise ParameterError(f"WalkParameters.pendulum_height: expected a height >= 0 [m], got {h!r}")
        object.__setattr__(self, "pattern", replace(self.pattern, pendulum_height=float(h)))
        _validate.integer_at_least("WalkParameters.plant_substeps", self.plant_substeps, 1)
        k = _validate.integer_at_least("WalkParameters.height_harmonics", self.height_harmonics, 0)
        object.__setattr__(self, "height_harmonics", k)
        object.__setattr__(self, "pattern", replace(self.pattern, height_harmonics=k))
        c = self.toe_clearance
        if isinstance(c, bool) or not isinstance(c, int | float) or not (math.isfinite(c) and c >= 0.0):
            raise ParameterError(f"WalkParameters.toe_clearance: expected a height >= 0 [m], got {c!r}")
        object.__setattr__(self, "toe_clearance", float(c))
        object.__setattr__(self, "pattern", replace(self.pattern, toe_clearance=float(c)))
        if not isinstance(self.swing_ground, bool):
            raise ParameterError(
                f"WalkParameters.swing_ground: expected True, False or None, got {self.swing_ground!r}"
            )
        if self.swing_ground and self.contact != "unilateral":
            raise ParameterError(
                "WalkParameters.swing_ground: needs contact='unilateral' (the phase walk's plant has no "
                "ground loads to measure)"
            )
        if not isinstance(self.standing_start, bool):
            raise ParameterError(
                f"WalkParameters.standing_start: expected True, False or None, got {self.standing_start!r}"
            )
        if self.standing_start:
            object.__setattr__(
                self, "pattern", replace(self.pattern, start_fraction=self.pattern.standing_start)
            )
        k4 = self.heel_strike_K4
        if isinstance(k4, bool) or not isinstance(k4, int | float) or not (math.isfinite(k4) and k4 >= 0.0):
            raise ParameterError(f"WalkParameters.heel_strike_K4: expected a gain >= 0 [1/s], got {k4!r}")
        ut = self.unload_tangential
        if isinstance(ut, bool) or not isinstance(ut, int | float) or not ut >= 0.0:
            raise ParameterError(
                f"WalkParameters.unload_tangential: expected a force >= 0 [N] or inf, got {ut!r}"
            )
        object.__setattr__(self, "unload_tangential", float(ut))
        if self.balance is True:
            loaded = self.wearer_mass is not None and self.wearer_mass > 0.0
            margin = WEARER_BALANCE_MARGIN if loaded else BalanceReference().normal_margin
            object.__setattr__(self, "balance", BalanceReference(normal_margin=margin))
        if not (self.balance is False or isinstance(self.balance, BalanceReference)):
            raise ParameterError(
                f"WalkParameters.balance: expected a BalanceReference, True, False or None, got {self.balance!r}"
            )
        if self.double_support_margin is None and self.point_margin is not None:
            reference = self.balance.normal_margin if self.balance else self.point_margin
            object.__setattr__(self, "double_support_margin", float(reference))
        _validate.number_at_least(
            "WalkParameters.double_support_margin", self.double_support_margin, unit="[N]", none_ok=True
        )
        if not isinstance(self.pattern, WalkingPattern):
            raise ParameterError(f"WalkParameters.pattern: expected a WalkingPattern, got {self.pattern!r}")
        if self.blend_time is None:
            object.__setattr__(self, "blend_time", blend_time_for(self.pattern.stride_time))
        for name in (
            "translational_stiffness",
            "rotational_stiffness",
            "dt",
            "switch_tolerance",
            "mu",
            "max_constraint_residual",
            "blend_time",
        ):
            object.__setattr__(self, name, _validate.positive(f"WalkParameters.{name}", getattr(self, name)))
        if self.normal_force_margin is not None:
            margin = _validate.positive("WalkParameters.normal_force_margin", self.normal_force_margin)
            object.__setattr__(self, "normal_force_margin", margin)
        from ..control.presets import CONTROLLER_NAMES

        farc = tuple(c for c in CONTROLLER_NAMES if c.startswith("FARC"))
        if self.controller not in farc:
            raise ParameterError(
                f"WalkParameters.controller: expected one of {list(farc)}, got {self.controller!r}"
            )

    @property
    def log_every(self) -> int:
        """The simulator's decimation for :attr:`log_rate`: one sample kept in this many control periods."""
        return max(1, round(1.0 / (self.dt * self.log_rate)))

    @property
    def steps(self) -> int:
        return self.pattern.steps

    def with_steps(self, steps: int) -> WalkParameters:
        """The same walk with another number of steps."""
        return replace(self, pattern=replace(self.pattern, steps=steps))

    @property
    def interface(self) -> InterfaceParameters:
        return InterfaceParameters.uniform(self.translational_stiffness, self.rotational_stiffness)
