"""``exo-pin walk``'s options: the arguments of the sub-command (:func:`add_walk_arguments`) and
the :class:`~exo_pin.walk.WalkParameters` they give (:func:`walk_parameters`), checked before
anything is built.

The pace is either ``--cadence`` / ``--step-length`` (each defaulting to
:class:`~exo_pin.human.WalkingPattern`'s) or ``--walk-speed M_PER_S``, turned into both by a
constant walk ratio (:meth:`~exo_pin.human.WalkingPattern.at_speed`, ``--walk-ratio``); giving
both ways is a one-line error. (``--speed`` is the playback speed of ``--viz`` and ``--html``,
as in ``exo-pin view``.)
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import TYPE_CHECKING

from . import cli_guard
from .exceptions import ParameterError

if TYPE_CHECKING:  # the walk's modules are imported when a walk is built, not for --help
    from .human import WalkingPattern
    from .walk import WalkParameters

__all__ = [
    "WALK_CONTACTS",
    "WALK_CONTACT_DEFAULT",
    "WALK_RATIO_DEFAULT",
    "add_walk_arguments",
    "walk_parameters",
]

#: ``exo-pin walk --contact``'s choices and default (:data:`exo_pin.walk.CONTACT_MODELS`).
WALK_CONTACTS = ("unilateral", "phase")
WALK_CONTACT_DEFAULT = "unilateral"
#: ``--walk-ratio``'s default, :data:`exo_pin.human.pattern.WALK_RATIO` (a test holds them equal).
WALK_RATIO_DEFAULT = 0.006


def add_walk_arguments(parser: argparse.ArgumentParser) -> None:
    """The walk's own options (``--urdf``, ``--out`` and ``--no-progress`` are the command line's)."""
    parser.add_argument(
        "--steps", type=cli_guard.positive_int, default=6, metavar="N", help="number of steps (default 6)"
    )
    cli_guard.number_option(
        parser, "--step-length", cli_guard.positive_float, None, "M", "step length [m] (default 0.35)"
    )
    cli_guard.number_option(
        parser,
        "--cadence",
        cli_guard.cadence_option,
        None,
        "SPM",
        "steps per minute, at most 240 (default 55)",
    )
    cli_guard.number_option(
        parser,
        "--walk-speed",
        cli_guard.positive_float,
        None,
        "M_PER_S",
        "walking speed [m/s] instead of --cadence and --step-length: step length sqrt(60 r v), cadence "
        f"60 v / step length with the walk ratio r (--walk-ratio, default {WALK_RATIO_DEFAULT:g} m per step/min; "
        "1 m/s: 100 steps/min x 0.6 m)",
    )
    cli_guard.number_option(
        parser,
        "--walk-ratio",
        cli_guard.positive_float,
        None,
        "M_PER_SPM",
        f"with --walk-speed: step length over cadence [m/(steps/min)] (default {WALK_RATIO_DEFAULT:g})",
    )
    parser.add_argument(
        "--contact",
        choices=WALK_CONTACTS,
        default=WALK_CONTACT_DEFAULT,
        help="ground contact: 'unilateral' (heel and toe points that lift, tip and slide) or 'phase' "
        f"(the paper's phase-locked feet) (default {WALK_CONTACT_DEFAULT})",
    )
    cli_guard.number_option(
        parser,
        "--friction",
        cli_guard.positive_float,
        0.8,
        "MU",
        "Coulomb friction coefficient of the ground (default 0.8)",
    )
    cli_guard.number_option(
        parser,
        "--interface-stiffness",
        cli_guard.positive_float,
        None,
        "N_PER_M",
        "translational stiffness of the back's and cuffs' straps [N/m] (default 1e4, assumed; measured "
        'human-exoskeleton interfaces are 2.1e3-4.5e3: docs/walk.md, "How stiff the straps must be")',
    )
    cli_guard.number_option(
        parser,
        "--pendulum-height",
        cli_guard.nonnegative_float,
        None,
        "M",
        "the wearer's hip moves as a linear inverted pendulum of this centre-of-mass height [m] on the "
        "wearer's centre of pressure (default 0: at the gait's pace, midway between the feet in double "
        "support; docs/walk.md)",
    )
    cli_guard.number_option(
        parser,
        "--height-harmonics",
        cli_guard.nonnegative_int,
        None,
        "K",
        "the wearer's hip height keeps the clinical profile's mean and first K step harmonics (default 2 "
        "with --contact unilateral, 0 with phase: the clinical profile; docs/walk.md)",
    )
    cli_guard.number_option(
        parser,
        "--toe-clearance",
        cli_guard.nonnegative_float,
        None,
        "M",
        "the wearer's swing foot rises this much extra [m] within the swing's first 40 ms, faded out "
        "before heel strike (default 0.003 with --contact unilateral, 0 with phase; docs/walk.md)",
    )
    cli_guard.number_option(
        parser,
        "--plant-substeps",
        cli_guard.positive_int,
        None,
        "N",
        "the plant integrates N steps of 0.1/N ms per control sample (the controller still runs at 10 "
        "kHz): only the integration step changes, how a result's noise floor is measured (default 1; "
        'docs/walk.md, "The walk\'s noise floor")',
    )
    cli_guard.number_option(
        parser,
        "--double-support-margin",
        cli_guard.nonnegative_float,
        None,
        "N",
        "in double support each flat foot's heel and toe shares of the allocated load stay >= this [N] "
        "(default: the balancing reference's margin, 80 N with a wearer; docs/walk.md, \"The load split "
        'the reference assumes")',
    )
    cli_guard.number_option(
        parser,
        "--initiation-steps",
        cli_guard.nonnegative_int,
        None,
        "N",
        "gait initiation: the first N steps shorter, growing linearly from --first-step-fraction of the "
        "step length to it (default 0: every step full length; docs/walk.md)",
    )
    cli_guard.number_option(
        parser,
        "--first-step-fraction",
        cli_guard.fraction_option,
        None,
        "F",
        "the first step's length over the step length with --initiation-steps, in (0, 1] (default 0.6)",
    )
    cli_guard.number_option(
        parser,
        "--initiation-shift",
        cli_guard.nonnegative_float,
        None,
        "M",
        "gait initiation: the wearer's hip this far [m] ahead of midway between the feet until the first "
        "toe off, fading out over the first step (default 0; at most the step length)",
    )
    cli_guard.add_walk_load_options(parser)
    parser.add_argument(
        "--html", metavar="FILE", default=None, help="also export the walk as a self-contained HTML page"
    )
    cli_guard.number_option(
        parser,
        "--speed",
        cli_guard.positive_float,
        1.0,
        "X",
        "playback speed of --viz and --html (default 1: real time; 0.5: half as fast); the walking speed "
        "is --walk-speed",
    )
    parser.add_argument(
        "--swing-ground",
        action="store_true",
        help="experimental, off by default: the controller counts the ground's measured force on a swing "
        "foot and keeps the swing when the toe grazes the ground after toe off (--contact unilateral; "
        'docs/walk.md, "The trailing foot\'s lag, the swing and the ground")',
    )
    parser.add_argument(
        "--viz",
        action="store_true",
        help="then show the walk in a live meshcat viewer: prints its URL, plays once a browser "
        "connects and again on each reload; Ctrl-C or SIGTERM stops",
    )


def _pattern(args: argparse.Namespace) -> WalkingPattern:
    """The wearer's pattern of the pace options (``--walk-speed`` or ``--cadence``/``--step-length``)."""
    from .human import WalkingPattern

    speed, ratio = args.walk_speed, args.walk_ratio
    if speed is not None:
        given = [
            f"--{n} {v:g}"
            for n, v in (("cadence", args.cadence), ("step-length", args.step_length))
            if v is not None
        ]
        if given:
            raise ParameterError(
                f"--walk-speed {speed:g} and {' '.join(given)}: give either the walking speed or the cadence "
                "and step length, not both"
            )
        pattern = WalkingPattern.at_speed(
            speed, WALK_RATIO_DEFAULT if ratio is None else ratio, steps=args.steps
        )
        if pattern.cadence > cli_guard.MAX_CADENCE:
            raise ParameterError(
                f"--walk-speed {speed:g}: a cadence of {pattern.cadence:.4g} steps/min, above "
                f"{cli_guard.MAX_CADENCE:g}"
            )
        return pattern
    if ratio is not None:
        raise ParameterError(f"--walk-ratio {ratio:g}: only used with --walk-speed")
    pattern = WalkingPattern(steps=args.steps)
    if args.step_length is not None:
        pattern = replace(pattern, step_length=args.step_length)
    if args.cadence is not None:
        pattern = replace(pattern, cadence=args.cadence)
    return pattern


def walk_parameters(args: argparse.Namespace) -> WalkParameters:
    """The walk of ``exo-pin walk``'s options, within the resource limits.

    Raises:
        ParameterError: ``--walk-speed`` with ``--cadence`` or ``--step-length``, ``--walk-ratio``
            without ``--walk-speed``, a walk beyond the limits; one line naming the options.
    """
    from .walk import WalkParameters

    pattern = _pattern(args)
    if args.initiation_steps is not None:
        pattern = replace(pattern, initiation_steps=args.initiation_steps)
    if args.first_step_fraction is not None:
        if not pattern.initiation_steps:
            raise ParameterError(
                f"--first-step-fraction {args.first_step_fraction:g}: only used with --initiation-steps N >= 1"
            )
        pattern = replace(pattern, first_step_fraction=args.first_step_fraction)
    if args.initiation_shift is not None:
        if args.initiation_shift > pattern.step_length:
            raise ParameterError(
                f"--initiation-shift {args.initiation_shift:g}: at most the step length, {pattern.step_length:g} m"
            )
        pattern = replace(pattern, initiation_shift=args.initiation_shift)
    params = WalkParameters(
        pattern=pattern,
        contact=args.contact,
        mu=args.friction,
        wearer_mass=args.wearer_mass,
        payload_mass=args.payload,
        payload_known=not args.payload_unknown,
        log_rate=args.log_rate,
        pendulum_height=args.pendulum_height,
        height_harmonics=args.height_harmonics,
        toe_clearance=args.toe_clearance,
        double_support_margin=args.double_support_margin,
        **({} if args.plant_substeps is None else {"plant_substeps": args.plant_substeps}),
        swing_ground=True if args.swing_ground else None,
        **({} if args.interface_stiffness is None else {"translational_stiffness": args.interface_stiffness}),
    )
    cadence = args.cadence if args.walk_speed is None else params.pattern.cadence
    cli_guard.check_walk_options(args.steps, cadence, params.pattern, params.dt)
    return params
