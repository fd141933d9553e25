"""One exception hierarchy for exo_pin.

Every error the toolkit raises on purpose is an :class:`ExoPinError`. Each subclass also
subclasses the built-in it resembles, so callers may catch either (``except ValueError``
works as well as ``except exo_pin.ShapeError``). Messages are one line: the input, the
value that came and what was expected.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # only for annotations: results imports nothing from here at run time
    from .results import SimulationLog

__all__ = [
    "AllocationError",
    "ClosureError",
    "ConfigurationError",
    "ConstraintDriftError",
    "ExoPinError",
    "FieldError",
    "FileMissingError",
    "MetricsDocumentError",
    "MissingDependencyError",
    "ModelError",
    "NonFiniteError",
    "NonFiniteStateError",
    "NotAFileError",
    "OutputFolderBusyError",
    "OutputWriteError",
    "ParameterError",
    "PressureOutOfRangeError",
    "ScenarioError",
    "SchedulerError",
    "ShapeError",
    "SimulationError",
    "SimulationInterrupted",
    "SingularConstraintError",
    "SweepError",
    "TerminationSignal",
    "URDFFieldError",
    "UnknownNameError",
    "UnreachableStanceError",
    "ViewerError",
    "describe_value",
    "interrupt_behind",
    "one_line",
]


class ExoPinError(Exception):
    """Base class of every error exo_pin raises on purpose.

    Attributes:
        exit_code: the ``exo-pin`` exit code of this error (2 bad input, 1 a failure), or None
            for the default: 2 when it is also a ValueError, KeyError or FileNotFoundError, else 1.
    """

    exit_code: int | None = None

    def __str__(self) -> str:  # KeyError would otherwise quote its message
        return str(self.args[0]) if self.args else self.__class__.__name__


class FileMissingError(ExoPinError, FileNotFoundError):
    """A file the user named (URDF, TOML, scenario) does not exist."""

    def __init__(self, what: str, path: str | Path):
        self.path = Path(path)
        super().__init__(f"{what} not found: {self.path}")


class NotAFileError(ExoPinError, IsADirectoryError):
    """A path the user gave as a file (URDF, TOML, scenario, log) is a folder."""

    exit_code = 2

    def __init__(self, what: str, path: str | Path):
        self.path = Path(path)
        super().__init__(f"{what} is a folder, not a file: {self.path}")


class ModelError(ExoPinError, ValueError):
    """A robot description (URDF) is malformed or lacks what exo_pin needs."""


class ParameterError(ExoPinError, ValueError):
    """A parameter (gain, physical constant, option) has a wrong type or value."""


class ShapeError(ExoPinError, ValueError):
    """An array argument has the wrong shape."""


class MissingDependencyError(ParameterError):
    """An option needs an optional dependency that is not installed; the message names the
    extra to install (``pip install 'exo_pin[dask]'``)."""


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


# ----------------------------------------------------------------------------- input fields
_NO_VALUE = object()


def describe_value(value: Any) -> str:
    """``value`` with its TOML-ish kind, for messages: ``'x' (string)``, ``3 (integer)``."""
    kind = {bool: "boolean", str: "string", int: "integer", float: "number", list: "list", dict: "table"}
    return f"{value!r} ({kind.get(type(value), type(value).__name__)})"


def one_line(text: Any) -> str:
    """``text`` (an error or a string) on one line: every run of whitespace, newlines included,
    becomes one space (for a CSV cell, a JSON field, a status line)."""
    return " ".join(str(text).split())


class FieldError(ParameterError):
    """One field of an input is wrong: a scenario or sweep file's key, a parameter table's
    entry, a URDF element. The one field-error type of exo_pin's validators.

    The message is one line, ``"<source>: <key>: <problem>"`` (``"<source>: <problem>"``
    for the whole input), where the problem is either given or built as
    ``"expected <expected>, got <value>"``.

    Attributes:
        source: the input the problem is in (a file, an override, a class name).
        key: the field (a dotted key, an element) or "" for the whole input.
        problem: the text after the key.
    """

    def __init__(
        self, source: Any, key: str, problem: str | None = None, *, expected: str = "", value: Any = _NO_VALUE
    ):
        if problem is None:
            problem = f"expected {expected}" + (
                "" if value is _NO_VALUE else f", got {describe_value(value)}"
            )
        self.source = str(source)
        self.key = key
        self.problem = problem
        where = f"{self.source}: {key}: " if key else f"{self.source}: "
        super().__init__(one_line(f"{where}{problem}"))


class ScenarioError(FieldError):
    """A scenario file or override is malformed: one line naming the file, the key and the
    expected value."""


class SweepError(FieldError):
    """A sweep spec (or its use) is malformed: one line naming the file and the key."""


class URDFFieldError(FieldError, ModelError):
    """A URDF element or attribute is wrong or missing (:func:`exo_pin.urdf.parse_urdf`):
    ``source`` is the file, ``key`` the element (e.g. ``"link l_shank inertial mass"``, ""
    for the whole file). Also a :class:`ModelError`, so ``except ModelError`` catches it."""


class MetricsDocumentError(ExoPinError, ValueError):
    """A metrics document does not have the expected shape (the message names the key path)."""


# ----------------------------------------------------------------------------- runs
class SimulationError(ExoPinError, RuntimeError):
    """A run stopped on a violated invariant. ``log`` holds the samples so far;
    ``log_path`` is where they were saved (None without an output folder).

    Attributes:
        t: the simulated time of the failure [s].
        log: the log up to the failure (a :class:`~exo_pin.results.SimulationLog`) or None.
        log_path: where that log was written, or None.
    """

    def __init__(
        self, message: str, t: float, log: SimulationLog | None = None, log_path: Path | None = None
    ):
        self.t = t
        self.log = log
        self.log_path = log_path
        super().__init__(message)

    def with_log(self, log: SimulationLog | None, log_path: Path | None) -> SimulationError:
        """This error carrying ``log`` (and naming ``log_path`` in its message)."""
        self.log, self.log_path = log, log_path
        if log_path is not None:
            self.args = (f"{self.args[0]} (log so far: {log_path})",)
        return self


class NonFiniteStateError(SimulationError):
    """The state became NaN or infinite (divergence)."""


class PressureOutOfRangeError(SimulationError):
    """A chamber pressure left ``[0, P_s + margin]``."""


class ConstraintDriftError(SimulationError):
    """The contact constraints drifted beyond ``max_constraint_residual``."""


class SimulationInterrupted(SimulationError):
    """The run was interrupted (Ctrl-C, or SIGTERM / SIGHUP under ``exo-pin``); the log so far
    is kept.

    Attributes:
        signum: the signal that stopped it (``signal.SIGINT`` for Ctrl-C).
        record: set by :func:`exo_pin.experiments.run_controller`: the interrupted run's
            :class:`~exo_pin.experiments.RunRecord` (metrics over the log so far), else None.
    """

    def __init__(self, message: str, t: float, log=None, log_path=None, *, signum: int = 2):
        self.signum = signum
        self.record = None
        super().__init__(message, t, log, log_path)


class TerminationSignal(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived (``exo-pin`` turns them into this exception, see
    :mod:`exo_pin.cli_guard`). It is a KeyboardInterrupt, not an ExoPinError, on purpose: code
    that catches ``Exception`` (a run recording its own failure) must let it through, and every
    place that stops cleanly on Ctrl-C (the simulator keeping its log, a pool cancelling its
    tasks) stops the same way on SIGTERM.

    Attributes:
        signum: the signal number (``signal.SIGTERM`` = 15, ``signal.SIGHUP`` = 1).
    """

    def __init__(self, signum: int):
        import signal

        self.signum = int(signum)
        super().__init__(f"{signal.Signals(self.signum).name} received")


# ----------------------------------------------------------------------------- output and workers
class OutputWriteError(ExoPinError, OSError):
    """A file could not be written (disk full, a file-size limit, no permission). What was
    written before is kept (every write is atomic, :mod:`exo_pin.io`).

    Attributes:
        path: the file that could not be written. errno, strerror: of the OSError behind it.
    """

    exit_code = 1

    def __init__(self, path: str | Path, err: OSError):
        self.path = Path(path)
        reason = err.strerror or str(err)
        super().__init__(one_line(f"could not write {self.path}: {reason} (errno {err.errno})"))
        self.errno, self.strerror, self.filename = err.errno, err.strerror, str(self.path)


class OutputFolderBusyError(ExoPinError, BlockingIOError):
    """Another exo-pin command holds the output folder's lock (:func:`exo_pin.io.output_folder_lock`).

    Attributes:
        folder: the output folder. holder: what the lock file says about its holder ("" unknown).
    """

    exit_code = 2

    def __init__(self, folder: str | Path, holder: str = ""):
        self.folder = Path(folder)
        self.holder = holder
        who = f" ({holder})" if holder else ""
        super().__init__(
            one_line(
                f"output folder {self.folder} is in use by another exo-pin command{who}; wait for it "
                "to finish or choose another --out"
            )
        )


class SchedulerError(ExoPinError, ConnectionError):
    """A dask scheduler that cannot be reached, or that has no worker within the timeout."""

    exit_code = 2


class AllocationError(ExoPinError, RuntimeError):
    """No cylinder forces within their bounds deliver the virtual torque (or the QP failed).

    Attributes:
        tau_d: the virtual torque asked for [N m], shape (k,).
        lower, upper: the cylinder force bounds [N], shape (6,).
        status: the solver's status (e.g. ``"primal_infeasible"``).
    """

    def __init__(self, message: str, tau_d=None, lower=None, upper=None, status: str = ""):
        self.tau_d, self.lower, self.upper, self.status = tau_d, lower, upper, status
        super().__init__(message)


class ViewerError(ExoPinError, RuntimeError):
    """The meshcat server could not be started or did not answer, or an export failed."""


def interrupt_behind(err: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM (:class:`TerminationSignal`) behind an error, if
    one is: a signal handler that raises while a numba dispatcher runs makes the dispatcher
    return "a result with an exception set", a SystemError chained to the interrupt."""
    seen: set[int] = set()
    cause = err.__cause__ or err.__context__
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return cause
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return None
