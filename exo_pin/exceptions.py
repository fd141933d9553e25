"""One exception hierarchy for exo_pin.

Every error the toolkit raises on purpose is an :class:`ExoPinError`. Each subclass also
subclasses the built-in it resembles, so callers may catch either (``except ValueError``
works as well as ``except exo_pin.ShapeError``). Messages are one line: the input, the
value that came and what was expected.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = [
    "ClosureError",
    "ConfigurationError",
    "ExoPinError",
    "FileMissingError",
    "ModelError",
    "NonFiniteError",
    "ParameterError",
    "ShapeError",
    "SingularConstraintError",
    "UnknownNameError",
    "UnreachableStanceError",
]


class ExoPinError(Exception):
    """Base class of every error exo_pin raises on purpose."""

    def __str__(self) -> str:  # KeyError would otherwise quote its message
        return str(self.args[0]) if self.args else self.__class__.__name__


class FileMissingError(ExoPinError, FileNotFoundError):
    """A file the user named (URDF, TOML, scenario) does not exist."""

    def __init__(self, what: str, path: str | Path):
        self.path = Path(path)
        super().__init__(f"{what} not found: {self.path}")


class ModelError(ExoPinError, ValueError):
    """A robot description (URDF) is malformed or lacks what exo_pin needs."""


class ParameterError(ExoPinError, ValueError):
    """A parameter (gain, physical constant, option) has a wrong type or value."""


class ShapeError(ExoPinError, ValueError):
    """An array argument has the wrong shape."""


class NonFiniteError(ExoPinError, ValueError):
    """An array argument holds NaN or infinity."""


class UnknownNameError(ExoPinError, KeyError):
    """A frame, joint, phase, controller or scenario name that does not exist.

    Attributes:
        name: the name that was asked for.
        known: the names that do exist.
    """

    def __init__(self, kind: str, name: Any, known: list[str] | tuple[str, ...]):
        self.name = name
        self.known = tuple(known)
        super().__init__(f"unknown {kind} {name!r}; expected one of: {', '.join(self.known)}")


class ConfigurationError(ExoPinError, ValueError):
    """A configuration that is not admissible here (out of joint limits, wrong phase)."""


class SingularConstraintError(ExoPinError, ValueError):
    """The constraint Jacobian of the dependent coordinates is singular at a configuration.

    Attributes:
        q: the configuration [m, rad], shape (nq,).
    """

    def __init__(self, message: str, q: Any = None):
        self.q = q
        super().__init__(message)


class UnreachableStanceError(ExoPinError, ValueError):
    """The contact poses cannot be reached by the legs (feet too far apart)."""


class ClosureError(ExoPinError, RuntimeError):
    """The closure (constraint projection) Newton iteration did not converge.

    Attributes:
        q: the last iterate [m, rad], shape (nq,).
        residual: the constraint residual norm at that iterate.
    """

    def __init__(self, message: str, q: Any = None, residual: float = float("nan")):
        self.q = q
        self.residual = residual
        super().__init__(message)
