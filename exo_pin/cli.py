"""The ``exo-pin`` command line.

Exit codes: 0 done, 2 bad input (one-line message, no traceback), 1 a run failed.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from . import __version__
from .exceptions import ExoPinError


def _cmd_info(args: argparse.Namespace) -> int:
    from .model import ExoModel, joints_from_paper

    exo = ExoModel.from_urdf(args.urdf)
    print(exo)
    print(f"URDF: {exo.urdf_path}")
    print(f"{'body':<10} {'mass [kg]':>9}")
    for name, inertia in zip(exo.body_names, exo.model.inertias[3:], strict=True):
        print(f"{name:<10} {inertia.mass:9.2f}")
    q = exo.configuration(joints_from_paper([-2, 0.5, -0.3, 0.3, -0.5, 2]))
    poses = exo.frame_poses(q, ["l_sole", "r_sole", "back", "r_cuff"])
    print("Paper Set 1 left-support stance (t = 0 centre values):")
    for name, p in poses.items():
        print(f"  {name:<7} x={p.x:+.3f} m  y={p.y:+.3f} m  theta={np.degrees(p.theta):+6.1f} deg")
    G = exo.terms(q, np.zeros(9)).G
    print("  gravity torques q1..q6 [N m]: " + " ".join(f"{g:+.1f}" for g in G[3:]))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exo-pin",
        description="Walking hydraulic lower-limb exoskeleton: multiphase dynamics and force control.",
    )
    parser.add_argument("--version", action="version", version=f"exo-pin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    info = sub.add_parser("info", help="summarise the exoskeleton model", description="Summarise the model.")
    info.add_argument("--urdf", default=None, help="URDF file (default: the packaged exoskeleton)")
    info.set_defaults(func=_cmd_info)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except ExoPinError as err:
        print(f"exo-pin: error: {err}", file=sys.stderr)
        return 2 if isinstance(err, (ValueError, KeyError, FileNotFoundError)) else 1
    except BrokenPipeError:  # e.g. piped into `head`
        return 0
    except KeyboardInterrupt:
        print("exo-pin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
