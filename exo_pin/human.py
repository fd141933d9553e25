"""The human's prescribed motion x_h(t) (paper section 4.2, DESIGN.md sections 6 and 9).

The wearer is not simulated dynamically: it prescribes the planar poses of the back and
the two foot cuffs, ``x_h(t)``, which load the exoskeleton through the interface springs
(:mod:`exo_pin.interface`, Eq. 28). Here ``x_h(t)`` is a reference joint trajectory passed
"through the kinematics equations" with the stance contact(s) fixed:

- :class:`SinusoidReference` -- ``q(t) = c + A sin(omega t + phi)`` per joint, and
  :func:`paper_reference`, the paper's Set 1/Set 2 trajectories for LSP (six joints) and
  DSP (q1..q3), mapped to our joint zero with :func:`exo_pin.model.joints_from_paper`.
- :class:`HumanMotion` -- the precomputed human trajectory of one phase: configuration
  ``q``, velocity ``v`` and the back/cuff poses and velocities on a uniform time grid,
  with an ``at(t)`` look-up cheap enough for every integrator stage.
- :class:`GaitReference` -- a walking gait from the Fourier series of
  ``exo_pin/data/gait_winter_fourier.csv`` (for a later walking feature).

How :class:`HumanMotion` is computed (:meth:`HumanMotion.from_joint_reference`):

1. Knots. The joint reference is evaluated at knots ``t_k = k H`` (``H`` = ``knot_spacing``,
   default 1 ms, adjusted so the knots end exactly at the grid's last time). At each knot
   the reference gives the phase's independent coordinates and their first two derivatives.
   The dependent coordinates follow from the stance contacts: in a single-support phase
   whose independent coordinates are the six joints (LSP, RSP) the floating base is solved
   in closed form (:meth:`ExoModel.standing_on`); otherwise (DSP, heel strike, toe off)
   by :func:`exo_pin.constrained.solve_closure` warm-started from the previous knot
   extrapolated to second order. The velocity is ``v = S q'_ind``
   (:func:`~exo_pin.constrained.project_velocity`); the acceleration is analytic:
   ``a_ind = q''_ind`` and ``J_dep a_dep = -(J_ind a_ind + gamma)`` with ``gamma = J_c' v``
   (the constraint's second derivative), so no finite differences enter. One forward
   kinematics pass with ``(q, v, a)`` then gives the frames' poses, velocities and
   classical accelerations.
2. Grid. The samples the simulator reads lie on a uniform grid of spacing ``dt / 2`` over
   ``[0, duration]`` (the RK4 stages of a step of ``dt`` fall on it). They are the
   piecewise cubic Hermite interpolant of the knots: positions with their exact velocities
   as slopes, velocities with their exact accelerations. Its error is below
   ``H^4 / 384 max|y''''|`` (about 1e-14 m for the paper's sinusoids at H = 1 ms; the tests
   hold it below 1e-8 m against direct closure), while the closure runs ``duration / H``
   times instead of ``2 duration / dt`` times (8 000 instead of 160 000 for 8 s). With
   ``knot_spacing <= dt / 2`` every grid sample is computed directly.
3. Angles. The theta columns of the poses are unwrapped along time (continuous, possibly
   outside (-pi, pi]); :func:`exo_pin.interface.interaction_wrench` wraps differences.

Joint angles here are in OUR convention (DESIGN.md section 1) unless a name says "paper".
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np
import pinocchio as pin

from . import _validate
from . import constrained as _constrained
from .exceptions import (
    ClosureError,
    FileMissingError,
    ParameterError,
    ShapeError,
    SingularConstraintError,
    UnknownNameError,
    UnreachableStanceError,
)
from .model import INTERACTION_FRAMES, PAPER_JOINT_OFFSET, ExoModel, joints_from_paper
from .phases import FLAT, Phase, phase_by_name
from .resources import data_path

__all__ = [
    "DEFAULT_STANCE_TARGETS",
    "GAIT_JOINTS",
    "PAPER_SINUSOIDS",
    "GaitReference",
    "HumanKnots",
    "HumanMotion",
    "HumanSample",
    "JointReference",
    "JointTrajectory",
    "SinusoidReference",
    "foot_angle_from_gait_angles",
    "joints_from_gait_angles",
    "paper_reference",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_TWO_PI = 2.0 * math.pi


# ----------------------------------------------------------------------------- references
class JointReference(NamedTuple):
    """A joint trajectory evaluated at one time or many.

    Attributes:
        q: angles [rad], shape (n,) for a scalar time or (len(t), n) for an array of times.
        qd: angular velocities [rad/s], same shape.
        qdd: angular accelerations [rad/s^2], same shape.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


class JointTrajectory(Protocol):
    """Anything :class:`HumanMotion` can follow: ``evaluate(t) -> JointReference``."""

    def evaluate(self, t) -> JointReference: ...


def _times(t) -> tuple[np.ndarray, bool]:
    """``t`` [s] as a float array of shape (m,) and whether it was a scalar."""
    arr = np.asarray(t, dtype=float)
    if arr.ndim > 1:
        raise ShapeError(f"t: expected a scalar or a 1-D array of times, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ParameterError(f"t: expected finite times [s], got {arr.tolist()}")
    return np.atleast_1d(arr), arr.ndim == 0


def _finite_float(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ParameterError(f"{name}: expected a finite number, got {value!r}")
    return x


@dataclass(frozen=True, eq=False)
class SinusoidReference:
    """Joint sinusoids ``q(t) = center + amplitude sin(omega t + phase)`` (paper section 4.2).

    Attributes:
        center: mean angles [rad], shape (n,), our joint convention.
        amplitude: amplitudes [rad], shape (n,).
        angular_frequency: omega [rad/s]; the paper's pi/2 (period 4 s).
        phase: phi [rad]; the paper's -pi/2, so the motion starts at rest at
            ``center - amplitude``.
    """

    center: np.ndarray
    amplitude: np.ndarray
    angular_frequency: float = math.pi / 2
    phase: float = -math.pi / 2

    def __post_init__(self):
        center = np.array(self.center, dtype=float)
        amplitude = np.array(self.amplitude, dtype=float)
        if center.ndim != 1 or center.size == 0:
            raise ParameterError(f"SinusoidReference.center: expected shape (n,), got {center.shape}")
        if amplitude.shape != center.shape:
            raise ParameterError(
                f"SinusoidReference.amplitude: expected shape {center.shape} like center, got {amplitude.shape}"
            )
        for name, arr in (("center", center), ("amplitude", amplitude)):
            if not np.isfinite(arr).all():
                raise ParameterError(f"SinusoidReference.{name}: expected finite values, got {arr.tolist()}")
            arr.flags.writeable = False
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "amplitude", amplitude)
        omega = _finite_float("SinusoidReference.angular_frequency", self.angular_frequency)
        if omega <= 0.0:
            raise ParameterError(f"SinusoidReference.angular_frequency: expected > 0 [rad/s], got {omega!r}")
        object.__setattr__(self, "angular_frequency", omega)
        object.__setattr__(self, "phase", _finite_float("SinusoidReference.phase", self.phase))

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.center.size

    @property
    def period(self) -> float:
        """Period 2 pi / omega [s]."""
        return _TWO_PI / self.angular_frequency

    def evaluate(self, t) -> JointReference:
        """q, q', q'' at time(s) t [s]: shapes (n,) for a scalar t, (len(t), n) for an array."""
        ts, scalar = _times(t)
        w = self.angular_frequency
        arg = w * ts[:, None] + self.phase
        s, c = np.sin(arg), np.cos(arg)
        A = self.amplitude
        q = self.center + A * s
        qd = (A * w) * c
        qdd = (-A * w * w) * s
        if scalar:
            return JointReference(q[0], qd[0], qdd[0])
        return JointReference(q, qd, qdd)

    def __eq__(self, other) -> bool:
        if not isinstance(other, SinusoidReference):
            return NotImplemented
        return (
            np.array_equal(self.center, other.center)
            and np.array_equal(self.amplitude, other.amplitude)
            and self.angular_frequency == other.angular_frequency
            and self.phase == other.phase
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"SinusoidReference(center={np.round(self.center, 6).tolist()}, "
            f"amplitude={self.amplitude.tolist()}, angular_frequency={self.angular_frequency:.6g}, "
            f"phase={self.phase:.6g})"
        )


#: The paper's sinusoid centres [rad] in the PAPER's joint convention (section 4.2, Sets 1-4):
#: LSP all six joints, DSP the independent q1..q3. Amplitude 0.2 rad, omega pi/2, phase -pi/2.
PAPER_SINUSOIDS: dict[str, tuple[float, ...]] = {
    "LSP": (-2.0, 0.5, -0.3, 0.3, -0.5, 2.0),
    "DSP": (-2.0, 0.5, 0.0),
}
_PAPER_AMPLITUDE = 0.2  # [rad]


def paper_reference(phase_name: str) -> SinusoidReference:
    """The paper's joint sinusoids for ``"LSP"`` or ``"DSP"`` (section 4.2), in our convention.

    LSP: ``q_paper = [-2, 0.5, -0.3, 0.3, -0.5, 2] + 0.2 sin(pi/2 t - pi/2)`` for q1..q6,
    mapped with ``q_ours = q_paper + PAPER_JOINT_OFFSET``. DSP: the same form for the
    independent q1..q3 with centres ``[-2, 0.5, 0]`` (offset ``PAPER_JOINT_OFFSET[:3]``).

    Raises:
        UnknownNameError: another name (case-insensitive match on LSP, DSP).
    """
    key = str(getattr(phase_name, "name", phase_name)).upper()
    if key not in PAPER_SINUSOIDS:
        raise UnknownNameError("paper reference phase", phase_name, tuple(PAPER_SINUSOIDS))
    center_paper = np.array(PAPER_SINUSOIDS[key])
    n = center_paper.size
    center = joints_from_paper(center_paper) if n == 6 else center_paper + PAPER_JOINT_OFFSET[:n]
    return SinusoidReference(center, np.full(n, _PAPER_AMPLITUDE), math.pi / 2, -math.pi / 2)


# ----------------------------------------------------------------------------- human motion
#: Default stance poses (x [m], y [m], theta [rad]) of the contact frames: the left sole at
#: the origin, the right sole 0.10 m ahead (DESIGN.md section 9: in DSP it keeps the right
#: knee bent, about 32-40 deg of flexion on the paper's trajectory).
DEFAULT_STANCE_TARGETS: Mapping[str, tuple[float, float, float]] = {
    "l_sole": (0.0, 0.0, 0.0),
    "r_sole": (0.10, 0.0, 0.0),
}
#: Joint angles [rad] used as the closure's first guess for dependent joints: the paper's
#: Set 1 stance (knees bent 0.5 rad), which selects the bent-knee branch.
_GUESS_JOINTS = joints_from_paper(PAPER_SINUSOIDS["LSP"])
_ON_GRID = 1e-6  # |t / spacing - round(t / spacing)| below this counts as on the grid
_CHUNK = 16384  # rows per block of the vectorised Hermite interpolation


class HumanSample(NamedTuple):
    """The human at one time.

    Attributes:
        poses: x_h, (x [m], y [m], theta [rad]) of back, l_cuff, r_cuff, shape (9,),
            stacked as :data:`exo_pin.interface.INTERACTION_COMPONENTS`.
        velocities: x_h' [m/s, m/s, rad/s] x 3, shape (9,).
        q: human configuration [m, m, rad, rad x 6], shape (9,) (all nine coordinates,
            the dependent ones from closure).
        v: its velocity [m/s, m/s, rad/s, rad/s x 6], shape (9,), constraint-consistent.
    """

    poses: np.ndarray
    velocities: np.ndarray
    q: np.ndarray
    v: np.ndarray


class HumanKnots(NamedTuple):
    """The exactly computed knots the grid is interpolated from (k knots).

    Attributes:
        t: knot times [s], shape (k,).
        q, v, a: configuration [m, rad], velocity [m/s, rad/s], acceleration
            [m/s^2, rad/s^2], shapes (k, 9).
        poses, velocities, accelerations: back/cuff poses, velocities and classical
            accelerations, shapes (k, 9).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    poses: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


class _Kinematics:
    """Exact human state at one time: closure (or the closed-form base) plus (q, v, a) kinematics."""

    def __init__(self, exo: ExoModel, phase: Phase, targets: Mapping[str, pin.SE3]):
        nv = exo.model.nv
        self.exo, self.phase, self.targets = exo, phase, targets
        self.ind = np.array(phase.independent, dtype=int)
        self.dep = np.array(phase.dependent(nv), dtype=int)
        self.frame_ids = [exo.frame_id(f) for f in INTERACTION_FRAMES]
        # Single support with the six joints independent: the base follows in closed form.
        self.rigid = None
        if (
            tuple(phase.independent) == tuple(range(3, 9))
            and len(phase.contacts) == 1
            and tuple(phase.contacts[0].rows) == FLAT
        ):
            frame = phase.contacts[0].frame
            self.rigid = (frame, _planar_pose(targets[frame]))

    def state(self, q_ind, qd_ind, qdd_ind, q_guess, t: float):
        """(q, v, a, poses, velocities, accelerations), each shape (9,)."""
        exo, phase = self.exo, self.phase
        model, data = exo.model, exo.data
        if self.rigid is not None:
            q = exo.standing_on(self.rigid[0], self.rigid[1], q_ind)
        else:
            q = np.array(q_guess, dtype=float)
            q[self.ind] = q_ind
            try:
                q = _constrained.solve_closure(exo, phase, q, self.targets).q
            except (UnreachableStanceError, SingularConstraintError, ClosureError) as err:
                raise type(err)(
                    f"human motion ({phase.name}) at t = {t:.6g} s: {err}", *_error_context(err)
                ) from err
        v = np.zeros(model.nv)
        v[self.ind] = qd_ind
        v = _constrained.project_velocity(exo, phase, q, v)  # v = S q'_ind
        a = np.zeros(model.nv)
        a[self.ind] = qdd_ind
        if self.dep.size:
            # d/dt (J_c v) = J_c a + gamma = 0  =>  J_dep a_dep = -(J_ind a_ind + gamma)
            kin = _constrained.constraint_kinematics(exo, phase, q, v)
            J = kin.J
            a[self.dep] = np.linalg.solve(J[:, self.dep], -(J[:, self.ind] @ a[self.ind] + kin.gamma))
        pin.forwardKinematics(model, data, q, v, a)
        P, V, A = np.empty(9), np.empty(9), np.empty(9)
        for k, fid in enumerate(self.frame_ids):
            oMf = pin.updateFramePlacement(model, data, fid)
            R, p = oMf.rotation, oMf.translation
            P[3 * k : 3 * k + 3] = (p[0], p[1], math.atan2(R[1, 0], R[0, 0]))
            V[3 * k : 3 * k + 3] = pin.getFrameVelocity(model, data, fid, _LWA).vector.take((0, 1, 5))
            A[3 * k : 3 * k + 3] = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector.take(
                (0, 1, 5)
            )
        return q, v, a, P, V, A


def _error_context(err) -> tuple:
    if isinstance(err, ClosureError):
        return (err.q, err.residual)
    if isinstance(err, SingularConstraintError):
        return (err.q,)
    return ()


def _planar_pose(target) -> tuple[float, float, float]:
    if isinstance(target, pin.SE3):
        R, p = target.rotation, target.translation
        return (float(p[0]), float(p[1]), math.atan2(R[1, 0], R[0, 0]))
    x, y, th = _validate.vector("stance target", target, 3)
    return (float(x), float(y), float(th))


def _resolve_targets(phase: Phase, stance_targets) -> dict[str, tuple[float, float, float]]:
    given = dict(stance_targets or {})
    frames = [c.frame for c in phase.contacts]
    unknown = [f for f in given if f not in frames]
    if unknown:
        raise UnknownNameError(f"contact frame of phase {phase.name}", unknown[0], frames)
    out = {}
    for f in frames:
        if f in given:
            out[f] = _planar_pose(given[f])
        elif f in DEFAULT_STANCE_TARGETS:
            out[f] = DEFAULT_STANCE_TARGETS[f]
        else:
            raise ParameterError(
                f"stance_targets: phase {phase.name} needs a pose (x, y, theta) for contact {f!r}; "
                f"defaults exist only for {list(DEFAULT_STANCE_TARGETS)}"
            )
    return out


def _hermite(values: np.ndarray, slopes: np.ndarray, H: float, x: np.ndarray) -> np.ndarray:
    """Piecewise cubic Hermite interpolant of uniform knots (spacing H) at knot units x.

    values, slopes: shape (k, m); x: positions in knot units in [0, k - 1], shape (n,).
    Returns shape (n, m).
    """
    k = values.shape[0]
    out = np.empty((x.size, values.shape[1]))
    for start in range(0, x.size, _CHUNK):
        xs = x[start : start + _CHUNK]
        i = np.minimum(xs.astype(np.int64), k - 2)
        s = (xs - i)[:, None]
        s2 = s * s
        s3 = s2 * s
        h00 = 2.0 * s3 - 3.0 * s2 + 1.0
        h10 = s3 - 2.0 * s2 + s
        h01 = -2.0 * s3 + 3.0 * s2
        h11 = s3 - s2
        out[start : start + _CHUNK] = (
            h00 * values[i] + (H * h10) * slopes[i] + h01 * values[i + 1] + (H * h11) * slopes[i + 1]
        )
    return out


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


class _GridMotion:
    """Look-up shared by the human motions stored on a uniform time grid: subclasses set
    ``spacing`` [s], ``poses``, ``velocities``, ``q``, ``v`` (n, 9), ``_n``, ``_inv_spacing``,
    ``_t_end``, and ``_WHAT`` (how the error messages name the motion)."""

    _WHAT = "human motion"

    @property
    def n_samples(self) -> int:
        """Number of grid samples."""
        return self._n

    @property
    def t_end(self) -> float:
        """Last grid time [s] (``>= duration``)."""
        return self._t_end

    @property
    def times(self) -> np.ndarray:
        """Grid times [s], shape (n,)."""
        return np.arange(self._n) * self.spacing

    def at(self, t: float) -> HumanSample:
        """The human at time t [s] in ``[0, t_end]``.

        On the grid (``t / spacing`` within 1e-6 of an integer, as the simulator's stage
        times are) it returns read-only views of the stored rows (about 1 us); between grid
        points it interpolates linearly (error below ``spacing^2 / 8`` times the
        acceleration, about 3e-10 m at 50 us).

        Raises:
            ParameterError: t outside ``[0, t_end]``.
        """
        x = t * self._inv_spacing
        i = int(x + 0.5) if x >= 0.0 else -1
        if 0 <= i < self._n and abs(x - i) <= _ON_GRID:
            return HumanSample(self.poses[i], self.velocities[i], self.q[i], self.v[i])
        return self._interpolate(t, x)

    def _interpolate(self, t: float, x: float) -> HumanSample:
        slack = _ON_GRID
        if not (math.isfinite(x) and -slack <= x <= self._n - 1 + slack):
            raise ParameterError(
                f"t: {t!r} s is outside the {self._WHAT}'s time range [0, {self._t_end:.6g}] s"
            )
        i = min(max(int(x), 0), self._n - 2)
        w = min(max(x - i, 0.0), 1.0)
        u = 1.0 - w
        return HumanSample(
            u * self.poses[i] + w * self.poses[i + 1],
            u * self.velocities[i] + w * self.velocities[i + 1],
            u * self.q[i] + w * self.q[i + 1],
            u * self.v[i] + w * self.v[i + 1],
        )


class HumanMotion(_GridMotion):
    """The human's motion through one phase, precomputed on a uniform grid (DESIGN.md section 6).

    Build it with :meth:`from_joint_reference` (or :meth:`from_paper`); read it with
    :meth:`at`. The grid has spacing ``spacing`` (= dt / 2 of the simulation step) over
    ``[0, t_end]`` with ``t_end >= duration``.

    Attributes:
        phase: the phase whose contacts stay fixed.
        spacing: grid spacing [s].
        times: grid times [s], shape (n,).
        poses: back/cuff poses x_h [m, m, rad] x 3, shape (n, 9) (theta unwrapped in time).
        velocities: back/cuff velocities x_h' [m/s, m/s, rad/s] x 3, shape (n, 9).
        q: human configuration, shape (n, 9). v: its velocity, shape (n, 9).
        knots: the exactly computed knots (:class:`HumanKnots`).
        stance_targets: contact frame -> fixed pose (x [m], y [m], theta [rad]).
        reference: the joint reference it was built from (or None).
    All arrays are read-only.
    """

    def __init__(
        self,
        phase: Phase,
        spacing: float,
        poses: np.ndarray,
        velocities: np.ndarray,
        q: np.ndarray,
        v: np.ndarray,
        knots: HumanKnots,
        stance_targets: Mapping[str, tuple[float, float, float]],
        *,
        exo: ExoModel | None = None,
        reference: JointTrajectory | None = None,
    ):
        n = poses.shape[0]
        for name, arr in (("poses", poses), ("velocities", velocities), ("q", q), ("v", v)):
            if arr.shape != (n, 9):
                raise ShapeError(f"HumanMotion.{name}: expected shape ({n}, 9), got {arr.shape}")
        if n < 2:
            raise ParameterError(f"HumanMotion: needs at least 2 grid samples, got {n}")
        self.phase = phase
        self.spacing = _validate.positive("spacing", spacing)
        self.poses = _readonly(poses)
        self.velocities = _readonly(velocities)
        self.q = _readonly(q)
        self.v = _readonly(v)
        self.knots = knots
        self.stance_targets = dict(stance_targets)
        self.reference = reference
        self._exo = exo
        self._n = n
        self._inv_spacing = 1.0 / self.spacing
        self._t_end = (n - 1) * self.spacing
        left = q[:, 4]  # q2: left knee flexion +
        right = -q[:, 7]  # q5: right knee, flexion is negative q5
        self._knee = {
            "left": (float(left.min()), float(left.max())),
            "right": (float(right.min()), float(right.max())),
        }

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_joint_reference(
        cls,
        exo: ExoModel,
        phase: Phase,
        reference: JointTrajectory,
        *,
        duration: float,
        dt: float = 1e-4,
        stance_targets: Mapping[str, object] | None = None,
        knot_spacing: float = 1e-3,
        q_guess=None,
    ) -> HumanMotion:
        """Pass a joint reference through the kinematics with the stance contacts fixed.

        Args:
            exo: the model (its ``data`` is overwritten).
            phase: the phase; ``reference`` drives its independent coordinates
                (``phase.independent``, in order), the dependent ones come from closure.
            reference: ``evaluate(t) -> JointReference`` with ``phase.dof`` angles [rad]
                (e.g. :func:`paper_reference`).
            duration: length of the motion [s].
            dt: simulation step [s]; the grid spacing is ``dt / 2``.
            stance_targets: contact frame -> pose (x [m], y [m], theta [rad]) or ``pin.SE3``;
                frames not given take :data:`DEFAULT_STANCE_TARGETS` (left sole at the
                origin, right sole 0.10 m ahead). Heel and toe contacts need a pose.
            knot_spacing: spacing [s] of the exactly computed knots (see the module
                docstring); ``<= dt / 2`` computes every grid sample directly.
            q_guess: first guess of the full configuration (9,) for the closure at t = 0;
                default the paper's Set 1 stance joints (bent knees).
        Raises:
            UnreachableStanceError: the contacts cannot be reached (feet too far apart).
            SingularConstraintError: the motion passes a singular configuration (a straight
                knee in DSP).
            ParameterError: bad durations, a reference of the wrong size, missing targets.
        """
        duration = _validate.positive("duration", duration)
        dt = _validate.positive("dt", dt)
        knot_spacing = _validate.positive("knot_spacing", knot_spacing)
        h = 0.5 * dt
        steps = round(duration / h)
        if abs(steps * h - duration) > 1e-9 * max(1.0, duration):
            steps = math.ceil(duration / h)
        steps = max(steps, 1)
        t_end = steps * h
        direct = knot_spacing <= h * (1.0 + 1e-12)
        n_knots = steps if direct else max(1, math.ceil(t_end / knot_spacing - 1e-9))
        H = t_end / n_knots
        t_knots = np.arange(n_knots + 1) * H
        t_knots[-1] = t_end

        targets = _resolve_targets(phase, stance_targets)
        targets_se3 = {f: _constrained.planar_target(*p) for f, p in targets.items()}
        ref = reference.evaluate(t_knots)
        ref_q, ref_qd, ref_qdd = (np.asarray(x, dtype=float) for x in ref)
        if ref_q.shape != (n_knots + 1, phase.dof):
            raise ParameterError(
                f"reference: phase {phase.name} has {phase.dof} independent coordinates "
                f"{phase.independent}; the reference gives shape {ref_q.shape[1:]} per time"
            )
        kin = _Kinematics(exo, phase, targets_se3)
        if q_guess is None:
            q_prev = exo.configuration(_GUESS_JOINTS)
            flat = [c for c in phase.contacts if tuple(c.rows) == FLAT]
            if flat:  # put the guess's stance foot on its target
                q_prev = exo.standing_on(flat[0].frame, targets[flat[0].frame], _GUESS_JOINTS)
        else:
            q_prev = _validate.vector("q_guess", q_guess, exo.model.nq).copy()

        out = [np.empty((n_knots + 1, 9)) for _ in range(6)]
        for k, t in enumerate(t_knots):
            state = kin.state(ref_q[k], ref_qd[k], ref_qdd[k], q_prev, float(t))
            for arr, value in zip(out, state, strict=True):
                arr[k] = value
            q_k, v_k, a_k = state[:3]
            q_prev = pin.integrate(exo.model, q_k, H * v_k + (0.5 * H * H) * a_k)  # warm start
        Kq, Kv, Ka, KP, KV, KA = out
        KP[:, 2::3] = np.unwrap(KP[:, 2::3], axis=0)
        knots = HumanKnots(*(_readonly(x) for x in (t_knots, Kq, Kv, Ka, KP, KV, KA)))

        if direct:
            q, v, poses, velocities = Kq.copy(), Kv.copy(), KP.copy(), KV.copy()
        else:
            x = np.arange(steps + 1) * (h / H)
            values = np.concatenate((Kq, Kv, KP, KV), axis=1)
            slopes = np.concatenate((Kv, Ka, KV, KA), axis=1)
            grid = _hermite(values, slopes, H, x)
            q, v, poses, velocities = (np.ascontiguousarray(grid[:, 9 * j : 9 * j + 9]) for j in range(4))
        return cls(phase, h, poses, velocities, q, v, knots, targets, exo=exo, reference=reference)

    @classmethod
    def from_paper(
        cls,
        exo: ExoModel,
        phase_name: str,
        *,
        duration: float,
        dt: float = 1e-4,
        stance_targets: Mapping[str, object] | None = None,
        knot_spacing: float = 1e-3,
    ) -> HumanMotion:
        """The paper's Set 1-4 human motion of ``"LSP"`` or ``"DSP"`` (:func:`paper_reference`)."""
        reference = paper_reference(phase_name)
        return cls.from_joint_reference(
            exo,
            phase_by_name(phase_name),
            reference,
            duration=duration,
            dt=dt,
            stance_targets=stance_targets,
            knot_spacing=knot_spacing,
        )

    # ------------------------------------------------------------------ look-up
    def evaluate_exact(self, t: float) -> HumanSample:
        """The human at time t [s] computed directly (reference, closure, kinematics), not
        interpolated: for checking the grid. Needs the reference and the model it was built with."""
        if self.reference is None or self._exo is None:
            raise ParameterError("evaluate_exact: this HumanMotion was not built from a joint reference")
        t = float(t)
        guess = self.at(min(max(t, 0.0), self._t_end)).q
        targets = {f: _constrained.planar_target(*p) for f, p in self.stance_targets.items()}
        ref = self.reference.evaluate(t)
        q, v, _, P, V, _ = _Kinematics(self._exo, self.phase, targets).state(*ref, guess, t)
        stored = self.at(min(max(t, 0.0), self._t_end)).poses
        P[2::3] += _TWO_PI * np.round((stored[2::3] - P[2::3]) / _TWO_PI)  # same branch as the grid
        return HumanSample(P, V, q, v)

    # ------------------------------------------------------------------ reports
    @property
    def knee_flexion_range_rad(self) -> dict[str, tuple[float, float]]:
        """Knee flexion (min, max) [rad] over the grid: ``"left"`` = q[4], ``"right"`` = -q[7]."""
        return dict(self._knee)

    @property
    def min_knee_flexion_rad(self) -> float:
        """Smallest flexion [rad] of either knee over the trajectory (0 = straight: a closure
        singularity in double support)."""
        return min(self._knee["left"][0], self._knee["right"][0])

    def __repr__(self) -> str:
        deg = math.degrees
        knees = ", ".join(
            f"{side} knee {deg(lo):.1f}-{deg(hi):.1f} deg" for side, (lo, hi) in self._knee.items()
        )
        targets = ", ".join(
            f"{f} at ({x:.3f}, {y:.3f}, {th:.3f})" for f, (x, y, th) in self.stance_targets.items()
        )
        return (
            f"HumanMotion({self.phase.name}, 0-{self._t_end:.6g} s, {self._n} samples every "
            f"{self.spacing * 1e6:.4g} us, {targets}; {knees})"
        )


# ----------------------------------------------------------------------------- walking gait
#: Joints of the gait table, per leg.
GAIT_JOINTS: tuple[str, str, str] = ("hip", "knee", "ankle")


def joints_from_gait_angles(hip_l, knee_l, ankle_l, hip_r, knee_r, ankle_r) -> np.ndarray:
    """Our six joint angles [rad] from clinical leg angles [rad], trunk upright.

    Clinical angles (the gait table's): hip = thigh vs vertical, flexion +; knee flexion +;
    ankle dorsiflexion +. Derivation (see :class:`GaitReference`):
    ``q = [-ankle_l, knee_l, -hip_l, hip_r, -knee_r, ankle_r]``. Any equal leading shapes;
    returns shape (..., 6).
    """
    return np.stack(
        np.broadcast_arrays(
            *(np.asarray(x, dtype=float) for x in (-ankle_l, knee_l, -hip_l, hip_r, -knee_r, ankle_r))
        ),
        axis=-1,
    )


def foot_angle_from_gait_angles(hip, knee, ankle):
    """Absolute foot angle [rad] (CCW, 0 = sole level) of one leg, trunk upright:
    ``hip - knee + ankle``. For the left leg it is the base angle theta_l."""
    return np.asarray(hip, dtype=float) - np.asarray(knee, dtype=float) + np.asarray(ankle, dtype=float)


def _read_fourier_csv(path: Path) -> dict[str, np.ndarray]:
    rows: dict[str, np.ndarray] = {}
    header: list[str] | None = None
    with open(path, encoding="utf-8") as fh:
        for lineno, raw in enumerate(fh, 1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            cells = [c.strip() for c in line.split(",")]
            if header is None:
                header = cells
                harmonics = (len(header) - 2) // 2
                expected = ["joint", "a0"] + [f"{ab}{k}" for k in range(1, harmonics + 1) for ab in "ab"]
                if header != expected:
                    raise ParameterError(f"{path}:{lineno}: header {header}; expected {expected}")
                continue
            if len(cells) != len(header):
                raise ParameterError(f"{path}:{lineno}: {len(cells)} columns, header has {len(header)}")
            try:
                rows[cells[0]] = np.array([float(c) for c in cells[1:]])
            except ValueError:
                raise ParameterError(f"{path}:{lineno}: non-numeric coefficient in {cells[1:]}") from None
    missing = [j for j in GAIT_JOINTS if j not in rows]
    if missing:
        raise ParameterError(f"{path}: no rows for {missing}; expected {list(GAIT_JOINTS)}")
    return {j: rows[j] for j in GAIT_JOINTS}


@dataclass(frozen=True, eq=False)
class GaitReference:
    """Sagittal walking gait from a Fourier series of clinical joint angles.

    ``theta(s) = a0 + sum_k [a_k cos(2 pi k s) + b_k sin(2 pi k s)]`` [deg] with s the stride
    fraction, ``s = 0`` at right heel strike (``data/gait_winter_fourier.csv``: Winter 2009,
    five harmonics). Time t [s] maps to ``s = t / stride_time`` for the right leg; the left
    leg lags half a stride, ``s_l = s + 1/2`` (mod 1).

    Mapping to our chain (DESIGN.md section 1). Let phi be a link's absolute angle (CCW
    about +z from vertical; it does not depend on which end one starts from: a link tilted
    with its upper end forward has phi < 0). With the trunk upright (pelvis phi_p = 0):

    - thigh: ``knee = hip + L (sin phi_t, -cos phi_t)``; hip flexion alpha puts the knee
      ahead of the hip by ``L sin alpha``, so ``phi_t = alpha``;
    - shank: knee flexion beta puts the ankle behind the knee line: ``phi_s = phi_t - beta``;
    - foot: dorsiflexion delta lifts the toes (CCW): ``phi_f = phi_s + delta``.

    Our joints are child-minus-parent angles along the chain. Left (foot -> shank -> thigh
    -> pelvis): ``q1 = phi_ls - phi_lf = -delta_l``, ``q2 = phi_lt - phi_ls = beta_l``,
    ``q3 = phi_p - phi_lt = -alpha_l``. Right (pelvis -> thigh -> shank -> foot):
    ``q4 = phi_rt = alpha_r``, ``q5 = phi_rs - phi_rt = -beta_r``, ``q6 = phi_rf - phi_rs =
    delta_r``. The feet angles follow: ``theta_l = phi_lf = alpha_l - beta_l + delta_l`` (the
    base angle) and ``theta_r = theta_l + q1 + ... + q6 = alpha_r - beta_r + delta_r``.

    Attributes:
        coefficients: joint (hip, knee, ankle) -> ``[a0, a1, b1, ..., aK, bK]`` [deg].
        stride_time: stride period [s] (Winter: 0.987 s).
    """

    coefficients: Mapping[str, np.ndarray]
    stride_time: float = 0.987
    _cos: np.ndarray = field(init=False, repr=False)
    _sin: np.ndarray = field(init=False, repr=False)
    _a0: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        coeffs = {}
        for j in GAIT_JOINTS:
            if j not in self.coefficients:
                raise ParameterError(
                    f"GaitReference.coefficients: missing {j!r}; expected {list(GAIT_JOINTS)}"
                )
            c = np.array(self.coefficients[j], dtype=float)
            if c.ndim != 1 or c.size < 3 or c.size % 2 != 1 or not np.isfinite(c).all():
                raise ParameterError(
                    f"GaitReference.coefficients[{j!r}]: expected finite [a0, a1, b1, ..., aK, bK], got {c.tolist()}"
                )
            c.flags.writeable = False
            coeffs[j] = c
        sizes = {c.size for c in coeffs.values()}
        if len(sizes) != 1:
            raise ParameterError(f"GaitReference.coefficients: joints have different harmonic counts {sizes}")
        object.__setattr__(self, "coefficients", coeffs)
        object.__setattr__(
            self, "stride_time", _validate.positive("GaitReference.stride_time", self.stride_time)
        )
        rad = math.pi / 180.0
        stack = np.stack([coeffs[j] for j in GAIT_JOINTS]) * rad  # (3, 1 + 2K) [rad]
        object.__setattr__(self, "_a0", stack[:, 0])
        object.__setattr__(self, "_cos", stack[:, 1::2])
        object.__setattr__(self, "_sin", stack[:, 2::2])

    @classmethod
    def from_csv(cls, path: str | Path | None = None, stride_time: float = 0.987) -> GaitReference:
        """Read ``joint,a0,a1,b1,...`` rows ('#' lines are comments); default the packaged
        ``gait_winter_fourier.csv``. stride_time [s]."""
        p = data_path("gait_winter_fourier.csv") if path is None else Path(path)
        if not p.is_file():
            raise FileMissingError("gait Fourier table", p)
        return cls(_read_fourier_csv(p), stride_time)

    @property
    def harmonics(self) -> int:
        """Number of harmonics K."""
        return self._cos.shape[1]

    def _series(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """theta, d theta/dt, d2 theta/dt2 [rad, rad/s, rad/s^2], shapes (m, 3), at fractions s."""
        ss, scalar = _times(s)
        k = np.arange(1, self.harmonics + 1)
        w = _TWO_PI * k  # d/ds of the k-th harmonic's argument
        arg = ss[:, None] * w  # (m, K)
        c, sn = np.cos(arg), np.sin(arg)
        A, B = self._cos, self._sin  # (3, K)
        theta = self._a0 + c @ A.T + sn @ B.T
        dtheta = (sn @ (-A * w).T + c @ (B * w).T) / self.stride_time
        ddtheta = -(c @ (A * w * w).T + sn @ (B * w * w).T) / self.stride_time**2
        return theta, dtheta, ddtheta, scalar

    def angles(self, s) -> dict[str, JointReference]:
        """Clinical angles at stride fraction(s) s [-]: joint -> JointReference(q [rad],
        qd [rad/s], qdd [rad/s^2]), derivatives with respect to time; each of shape () for a
        scalar s, (len(s),) for an array."""
        theta, dtheta, ddtheta, scalar = self._series(s)
        out = {}
        for j, name in enumerate(GAIT_JOINTS):
            q, qd, qdd = theta[:, j], dtheta[:, j], ddtheta[:, j]
            out[name] = JointReference(q[0], qd[0], qdd[0]) if scalar else JointReference(q, qd, qdd)
        return out

    def joint_reference(self, t) -> JointReference:
        """Our six joint angles, velocities, accelerations at time(s) t [s] (both legs, the left
        half a stride behind): shapes (6,) for a scalar t, (len(t), 6) for an array."""
        ts, scalar = _times(t)
        s = ts / self.stride_time
        right = self._series(s)
        left = self._series(s + 0.5)
        parts = []
        for L, R in zip(left[:3], right[:3], strict=True):
            parts.append(joints_from_gait_angles(L[:, 0], L[:, 1], L[:, 2], R[:, 0], R[:, 1], R[:, 2]))
        if scalar:
            return JointReference(parts[0][0], parts[1][0], parts[2][0])
        return JointReference(*parts)

    evaluate = joint_reference  # a JointTrajectory

    def joint_angles(self, t) -> np.ndarray:
        """Our six joint angles [rad] at time(s) t [s]: shape (6,) or (len(t), 6)."""
        return self.joint_reference(t).q

    def foot_angles(self, t) -> np.ndarray:
        """Absolute (left, right) foot angles [rad] at time(s) t [s], trunk upright:
        shape (2,) or (len(t), 2). The left one is the base angle theta_l."""
        ts, scalar = _times(t)
        s = ts / self.stride_time
        out = []
        for frac in (s + 0.5, s):
            th = self._series(frac)[0]
            out.append(foot_angle_from_gait_angles(th[:, 0], th[:, 1], th[:, 2]))
        res = np.stack(out, axis=-1)
        return res[0] if scalar else res

    def __repr__(self) -> str:
        return f"GaitReference({self.harmonics} harmonics, stride_time={self.stride_time} s)"


# ----------------------------------------------------------------------------- walking motion
#: Foot states of the walking schedule.
HEEL, FLAT_FOOT, TOE, SWING = 0, 1, 2, 3
FOOT_STATE_NAMES: tuple[str, ...] = ("heel", "flat", "toe", "swing")
#: (left foot state, right foot state) -> the exoskeleton phase name of that contact pattern.
_PHASE_OF_FEET: dict[tuple[int, int], str] = {
    (FLAT_FOOT, SWING): "LSP",
    (FLAT_FOOT, HEEL): "RHS",
    (FLAT_FOOT, FLAT_FOOT): "DSP",
    (TOE, FLAT_FOOT): "LTO",
    (SWING, FLAT_FOOT): "RSP",
    (HEEL, FLAT_FOOT): "LHS",
    (FLAT_FOOT, TOE): "RTO",
}


def _smoothstep5(u):
    """Quintic smoothstep 6u^5 - 15u^4 + 10u^3 on [0, 1] (zero rate and curvature at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


def _rotate(theta, x, y):
    """R(theta) (x, y) for arrays theta and scalars x, y: returns (x', y')."""
    c, s = np.cos(theta), np.sin(theta)
    return c * x - s * y, s * x + c * y


@dataclass(frozen=True)
class WalkingPattern:
    """The human's walk: N steps of the clinical gait adapted to the exoskeleton's phases.

    Timing is per foot on its own stride clock ``sigma`` (0 at its heel strike, 1 at the next).
    With ``D = stance_fraction - 1/2`` the double-support window, each foot goes through

    ===========================  =========  ==========================================
    sigma                        state      contact (exoskeleton phase while the other
                                            foot is flat)
    ===========================  =========  ==========================================
    [0, a D]                     heel       heel point fixed, foot rotates toe-down (RHS/LHS)
    [a D, 1/2 + (a + b) D]       flat       sole fixed and level (LSP/RSP, DSP)
    [1/2 + (a + b) D, 1/2 + D]   toe        toe point fixed, heel rises (LTO/RTO)
    [1/2 + D, 1]                 swing      free (RSP/LSP of the other foot)
    ===========================  =========  ==========================================

    with ``a = heel_fraction``, ``b = flat_fraction``, so the other foot's heel strike (its
    sigma = 0 at this foot's 1/2) is followed by RHS -> DSP -> LTO -> single support, the
    exoskeleton's gait sequence (DESIGN.md section 4).

    Attributes:
        steps: number of steps N (heel strike, double support, toe off each), >= 1.
        step_length: distance between consecutive footprints [m].
        cadence: steps per minute [1/min]; the stride time is ``120 / cadence`` [s].
        stance_fraction: stance as a fraction of the stride [-] (Winter: 0.609); toe off at it.
        heel_fraction, flat_fraction: shares of the double-support window spent on the
            heel pivot and flat on both feet [-]; the toe pivot takes the rest.
        heel_strike_angle: foot angle at heel strike (toe up) [rad].
        toe_off_angle: foot angle at toe off (heel up) [rad].
        min_knee_flexion: smallest knee flexion of either leg [rad] (the pelvis is lowered
            until it holds; a straight knee is a closure singularity in double support).
        swing_scale: scale of the swing foot's excursion from the straight footprint-to-
            footprint path [-] (1 = the clinical excursion).
        swing_lift: extra swing clearance [m], a bump ``16 u^2 (1 - u)^2`` added to the height.
        start_fraction: the right foot's stride fraction at t = 0 [-], in its swing (the
            walk starts in left single support).
        tail_fraction: stride fraction [-] simulated after the last toe off.
    """

    steps: int = 6
    step_length: float = 0.35
    cadence: float = 55.0
    stance_fraction: float = 0.609
    heel_fraction: float = 0.4
    flat_fraction: float = 0.2
    heel_strike_angle: float = 0.1
    toe_off_angle: float = 0.1
    min_knee_flexion: float = 0.35
    swing_scale: float = 0.5
    swing_lift: float = 0.06
    start_fraction: float = 0.80
    tail_fraction: float = 0.10

    def __post_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, (int, np.integer)) or self.steps < 1:
            raise ParameterError(f"WalkingPattern.steps: expected an integer >= 1, got {self.steps!r}")
        object.__setattr__(self, "steps", int(self.steps))
        for name in ("step_length", "cadence", "heel_strike_angle", "toe_off_angle", "min_knee_flexion"):
            object.__setattr__(self, name, _validate.positive(f"WalkingPattern.{name}", getattr(self, name)))
        for name in ("swing_lift",):
            x = _finite_float(f"WalkingPattern.{name}", getattr(self, name))
            if x < 0.0:
                raise ParameterError(f"WalkingPattern.{name}: expected >= 0, got {x!r}")
            object.__setattr__(self, name, x)
        fractions = {
            "stance_fraction": (0.5, 1.0),
            "heel_fraction": (0.0, 1.0),
            "flat_fraction": (0.0, 1.0),
            "swing_scale": (0.0, 2.0),
            "tail_fraction": (0.0, 0.3),
        }
        for name, (lo, hi) in fractions.items():
            x = _finite_float(f"WalkingPattern.{name}", getattr(self, name))
            if not lo < x < hi:
                raise ParameterError(f"WalkingPattern.{name}: expected a value in ({lo}, {hi}), got {x!r}")
            object.__setattr__(self, name, x)
        if self.heel_fraction + self.flat_fraction >= 1.0:
            raise ParameterError(
                "WalkingPattern: heel_fraction + flat_fraction must be < 1 (the toe pivot needs time), "
                f"got {self.heel_fraction} + {self.flat_fraction}"
            )
        x = _finite_float("WalkingPattern.start_fraction", self.start_fraction)
        if not self.stance_fraction < x < 1.0:
            raise ParameterError(
                f"WalkingPattern.start_fraction: expected a value in the right swing "
                f"({self.stance_fraction}, 1), got {x!r}"
            )
        object.__setattr__(self, "start_fraction", x)

    @property
    def stride_time(self) -> float:
        """Stride period [s] (two steps)."""
        return 120.0 / self.cadence

    @property
    def speed(self) -> float:
        """Mean walking speed [m/s]."""
        return 2.0 * self.step_length / self.stride_time

    @property
    def double_support(self) -> float:
        """Double-support window D = stance_fraction - 1/2 [stride fraction]."""
        return self.stance_fraction - 0.5

    @property
    def foot_flat(self) -> float:
        """Stride fraction of foot flat after heel strike."""
        return self.heel_fraction * self.double_support

    @property
    def heel_off(self) -> float:
        """Stride fraction of heel off."""
        return 0.5 + (self.heel_fraction + self.flat_fraction) * self.double_support

    @property
    def duration(self) -> float:
        """Length of the walk [s]: to the N-th toe off plus the tail."""
        last_toe_off = 0.5 + 0.5 * self.steps + self.double_support  # right-foot clock
        return (last_toe_off + self.tail_fraction - self.start_fraction) * self.stride_time


class _LegGeometry(NamedTuple):
    ankle_height: float  # sole -> ankle axis [m]
    shank: float  # ankle -> knee [m]
    thigh: float  # knee -> hip [m]
    heel: float  # heel x in the sole frame [m] (< 0)
    toe: float  # toe x in the sole frame [m] (> 0)


def _leg_geometry(exo: ExoModel) -> _LegGeometry:
    """Segment lengths from the model at the zero configuration (both legs must agree)."""
    model, data = exo.model, exo.data
    pin.framesForwardKinematics(model, data, np.zeros(model.nq))

    def y(name):
        return data.oMf[exo.frame_id(name)].translation

    def joint(name):
        return data.oMi[model.getJointId(name)].translation

    legs = []
    for side in ("l", "r"):
        sole, ankle, knee, hip = (
            y(f"{side}_sole"),
            joint(f"{side}_ankle"),
            joint(f"{side}_knee"),
            joint(f"{side}_hip"),
        )
        legs.append(
            _LegGeometry(
                float(ankle[1] - sole[1]),
                float(np.linalg.norm((knee - ankle)[:2])),
                float(np.linalg.norm((hip - knee)[:2])),
                float(y(f"{side}_heel")[0] - sole[0]),
                float(y(f"{side}_toe")[0] - sole[0]),
            )
        )
    if not np.allclose(legs[0], legs[1], atol=1e-9):
        raise ParameterError(f"walking motion: the legs differ ({legs[0]} vs {legs[1]}); needs equal legs")
    return legs[0]


class WalkingMotion(_GridMotion):
    """The human walking N steps: configuration, back/cuff poses and the contact schedule.

    Construction (:meth:`build`), per grid time t (spacing ``dt / 2``):

    1. Feet. Each foot follows :class:`WalkingPattern`'s schedule: level and fixed on its
       footprint while flat (left footprints at ``x = 2 n L``, right at ``(2 n - 1) L``,
       L = step length); rotating about its fixed heel from ``heel_strike_angle`` to level
       (quintic smoothstep) after heel strike; about its fixed toe from level to
       ``-toe_off_angle`` before toe off. In swing the sole pose is the clinical one -- the
       gait's hip, knee, ankle angles (:class:`GaitReference`, the leg's own stride clock)
       carried from the pelvis -- warped by cubic Hermite terms so it leaves the toe-off pose
       and reaches the heel-strike pose at rest, and its excursion from the quintic
       footprint-to-footprint path scaled by ``swing_scale`` (plus ``swing_lift``).
    2. Pelvis. The trunk is upright (its angle 0). The hip moves forward at the mean speed,
       midway between the feet at the middle of each double support; its height is the
       clinical stance leg's height ``h = y_ankle + L_s cos(alpha - beta) + L_t cos(alpha)``
       (``y_ankle`` with the clinical foot resting on its heel or toe)
       (the flat-foot leg's in single support, bridged across double support by a cubic
       Hermite matching value and slope), lowered by the constant that keeps every knee at least
       ``min_knee_flexion`` bent over the whole walk (bisection).
    3. Joints. Each leg's planar two-link inverse kinematics from the hip to its ankle
       (knee forward) gives the thigh and shank angles, so the foot poses of step 1 hold
       exactly; ``q = [left sole pose, q1..q6]`` follows from the link angles (see
       :class:`GaitReference` for the angle conventions). v is the central difference of q
       on the grid (second order); the poses and velocities of the back and cuffs come from
       Pinocchio's forward kinematics and the same difference.

    Adaptations of the clinical gait, and why:

    - Phase order: clinically the trailing heel rises before the leading heel strikes; the
      exoskeleton's sequence LSP -> RHS -> DSP -> LTO has no phase with one foot on its toe
      and the other on its heel, so heel off is delayed to after the other foot is flat
      (inside the clinical double support; heel strike and toe off keep the gait's timings).
    - Foot rotation in the pivots: the clinical foot is at +19 deg at heel strike and -73 deg
      at toe off; at Winter's cadence the pivots inside the 108 ms double support last about
      40 ms, and turning the foot that far would need ~10 rad/s of ankle rate, beyond the
      cylinders (about 7 rad/s at full valve opening). Both angles are parameters (default
      0.1 rad).
    - Knee: the clinical knee is straight at heel strike (it dips to -0.9 deg in our mapping);
      the pelvis is lowered so the knee never bends less than ``min_knee_flexion`` (default
      20 deg: a straight knee is a closure singularity in double support, and the knee rate
      for a given change of leg length grows as 1 / sin(beta / 2)).
    - Swing: the clinical swing foot (carried from the clinical pelvis height, 60 deg of knee
      flexion) has its excursion from the straight footprint-to-footprint path scaled by
      ``swing_scale`` and gets ``swing_lift`` of extra height: with our long foot (toe 0.21 m
      ahead of the ankle) the clinical mid-swing foot angle (-27 deg) would put the toe
      3 cm into the ground. Its lowest point still clears the ground by about 2 cm. The
      swing foot starts and ends at rest, so the human's velocity is continuous.
    - Pelvis: constant forward speed and an upright trunk (the gait table has no pelvis data).
    - Cadence and step length: the defaults (55 steps/min, 0.35 m: 0.32 m/s) are an
      exoskeleton's pace, not Winter's (121 steps/min, 0.71 m, 1.43 m/s). The exoskeleton
      under FARC+C2 lags the wearer by about 10 ms, and at higher cadences the lag's jump at
      each heel strike and foot flat grows until a chamber pressure leaves its range (measured:
      80 steps/min fails at the first heel off, 60 steps/min at the sixth step's double
      support, 55 completes). The clinical angles are evaluated on the same stride clock,
      so a slower cadence slows the whole gait.

    Attributes:
        pattern: the :class:`WalkingPattern`.
        spacing: grid spacing [s]. times: grid times [s], shape (n,).
        q, v: human configuration and velocity, shape (n, 9).
        poses, velocities: back, l_cuff, r_cuff poses [m, m, rad] x 3 and velocities, (n, 9).
        foot_states: (left, right) foot state per sample (HEEL, FLAT_FOOT, TOE, SWING), (n, 2).
        phase_index: index into :attr:`phase_names` per sample, shape (n,).
        footprints: (left, right) lists of sole x [m] of the flat footprints used.
        pelvis_drop: how much the pelvis was lowered below the clinical height [m].
        knee_flexion: (left, right) knee flexion [rad] per sample, shape (n, 2).
    """

    phase_names: tuple[str, ...] = ("LSP", "RHS", "DSP", "LTO", "RSP", "LHS", "RTO")

    _WHAT = "walking motion"

    def __init__(
        self, pattern: WalkingPattern, spacing: float, arrays: Mapping[str, np.ndarray], extra: Mapping
    ):
        self.pattern = pattern
        self.spacing = float(spacing)
        for name in ("q", "v", "poses", "velocities", "foot_states", "phase_index", "knee_flexion", "feet"):
            setattr(self, name, _readonly(np.ascontiguousarray(arrays[name])))
        self.footprints = extra["footprints"]
        self.pelvis_drop = float(extra["pelvis_drop"])
        self.geometry = extra["geometry"]
        self._n = self.q.shape[0]
        self._inv_spacing = 1.0 / self.spacing
        self._t_end = (self._n - 1) * self.spacing
        switch = np.empty((self._n, 4), dtype=bool)
        for k in range(2):
            s = self.foot_states[:, k]
            switch[:, 2 * k] = (s == HEEL) | (s == FLAT_FOOT)
            switch[:, 2 * k + 1] = (s == FLAT_FOOT) | (s == TOE)
        self.switches = _readonly(switch)

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        exo: ExoModel,
        pattern: WalkingPattern | None = None,
        gait: GaitReference | None = None,
        *,
        dt: float = 1e-4,
    ) -> WalkingMotion:
        """The walk of ``pattern`` (default :class:`WalkingPattern`) from ``gait`` (default the
        packaged Winter table) on a grid of spacing ``dt / 2`` [s].

        Raises:
            UnreachableStanceError: the step is too long for the legs at ``min_knee_flexion``.
        """
        pattern = pattern or WalkingPattern()
        gait = gait or GaitReference.from_csv()
        h = 0.5 * _validate.positive("dt", dt)
        geo = _leg_geometry(exo)
        n = max(2, round(pattern.duration / h) + 1)
        t = np.arange(n) * h
        T = pattern.stride_time
        sigma_r = pattern.start_fraction + t / T
        sigma_l = sigma_r - 0.5

        def clinical_hip(s):  # the swing foot is carried from the clinical pelvis height
            return _pelvis(pattern, gait, geo, s, 0.0)

        feet = [
            _foot(pattern, gait, geo, sigma, k, clinical_hip) for k, sigma in enumerate((sigma_l, sigma_r))
        ]
        hip0 = _pelvis(pattern, gait, geo, sigma_r, 0.0)

        def min_flexion(drop: float) -> float:
            """Smallest knee flexion [rad] of either leg over the walk (-1 if out of reach)."""
            hip = (hip0[0], hip0[1] - drop)
            betas = np.concatenate([_leg_ik(geo, hip, f[:3])[2] for f in feet])
            return float(betas.min()) if np.isfinite(betas).all() else -1.0

        lo, hi = 0.0, 0.5  # [m]
        if min_flexion(hi) < pattern.min_knee_flexion:
            raise UnreachableStanceError(
                f"walking motion: step length {pattern.step_length} m cannot be walked with the knees "
                f"at least {pattern.min_knee_flexion} rad bent (legs {geo.shank + geo.thigh:.3f} m)"
            )
        if min_flexion(lo) >= pattern.min_knee_flexion:
            hi = lo
        for _ in range(40):
            if hi - lo < 1e-6:
                break
            mid = 0.5 * (lo + hi)
            if min_flexion(mid) >= pattern.min_knee_flexion:
                hi = mid
            else:
                lo = mid
        drop = hi
        hip = (hip0[0], hip0[1] - drop)
        phi = [_leg_ik(geo, hip, f[:3]) for f in feet]  # (phi_thigh, phi_shank, beta) per leg
        (phi_lt, phi_ls, beta_l), (phi_rt, phi_rs, beta_r) = phi
        theta_l, theta_r = feet[0][2], feet[1][2]
        phi_p = np.zeros(n)  # upright trunk
        q = np.empty((n, 9))
        q[:, 0], q[:, 1], q[:, 2] = feet[0][0], feet[0][1], theta_l
        q[:, 3] = phi_ls - theta_l
        q[:, 4] = phi_lt - phi_ls
        q[:, 5] = phi_p - phi_lt
        q[:, 6] = phi_rt - phi_p
        q[:, 7] = phi_rs - phi_rt
        q[:, 8] = theta_r - phi_rs
        v = np.gradient(q, h, axis=0, edge_order=2)
        poses = np.empty((n, 9))
        model, data = exo.model, exo.data
        ids = [exo.frame_id(f) for f in INTERACTION_FRAMES]
        for i in range(n):
            pin.framesForwardKinematics(model, data, q[i])
            for k, fid in enumerate(ids):
                M = data.oMf[fid]
                p, R = M.translation, M.rotation
                poses[i, 3 * k : 3 * k + 3] = (p[0], p[1], math.atan2(R[1, 0], R[0, 0]))
        poses[:, 2::3] = np.unwrap(poses[:, 2::3], axis=0)
        velocities = np.gradient(poses, h, axis=0, edge_order=2)
        states = np.stack([feet[0][3], feet[1][3]], axis=1).astype(np.int8)
        index = {name: k for k, name in enumerate(cls.phase_names)}
        phase_index = np.array([index[_PHASE_OF_FEET[(int(a), int(b))]] for a, b in states], dtype=np.int8)
        footprints = tuple(
            sorted({round(float(x), 12) for x, s in zip(f[0], f[3], strict=True) if s == FLAT_FOOT})
            for f in feet
        )
        arrays = {
            "q": q,
            "v": v,
            "poses": poses,
            "velocities": velocities,
            "foot_states": states,
            "phase_index": phase_index,
            "knee_flexion": np.stack([beta_l, beta_r], axis=1),
            "feet": np.stack([np.stack(f[:3], axis=1) for f in feet], axis=1),  # (n, 2, 3)
        }
        return cls(pattern, h, arrays, {"footprints": footprints, "pelvis_drop": drop, "geometry": geo})

    # ------------------------------------------------------------------ look-up
    def _index(self, t: float) -> int:
        i = round(t * self._inv_spacing)
        return min(max(i, 0), self._n - 1)

    def phase_name_at(self, t: float) -> str:
        """The human's contact phase at t [s] (nearest grid sample)."""
        return self.phase_names[int(self.phase_index[self._index(t)])]

    def foot_switches(self, t: float) -> tuple[bool, bool, bool, bool]:
        """The human's (left heel, left toe, right heel, right toe) contacts at t [s]."""
        return tuple(bool(s) for s in self.switches[self._index(t)])  # type: ignore[return-value]

    def schedule(self) -> list[tuple[float, str]]:
        """The human's phases as (start time [s], phase name), in order."""
        idx = self.phase_index
        starts = np.flatnonzero(np.r_[True, idx[1:] != idx[:-1]])
        return [(float(i * self.spacing), self.phase_names[int(idx[i])]) for i in starts]

    def __repr__(self) -> str:
        p = self.pattern
        knee = np.degrees(self.knee_flexion.min(axis=0))
        return (
            f"WalkingMotion({p.steps} steps of {p.step_length} m at {p.cadence} steps/min, "
            f"0-{self._t_end:.4g} s, {self._n} samples; pelvis lowered {self.pelvis_drop * 1e3:.1f} mm, "
            f"min knee flexion left {knee[0]:.1f} deg, right {knee[1]:.1f} deg)"
        )


def _clinical_leg(gait: GaitReference, s):
    """Clinical (alpha hip, beta knee, delta ankle) [rad] at stride fraction(s) s of that leg."""
    a = gait.angles(np.mod(s, 1.0))
    return a["hip"].q, a["knee"].q, a["ankle"].q


def _pelvis(pattern: WalkingPattern, gait: GaitReference, geo: _LegGeometry, sigma_r, drop: float):
    """Hip point (x, y) [m], arrays like sigma_r (the right-foot clock)."""
    sigma_r = np.asarray(sigma_r, dtype=float)
    L, D = pattern.step_length, pattern.double_support
    x = 2.0 * L * (sigma_r - 1.0 - 0.5 * D) + 0.5 * L
    g = np.mod(sigma_r, 0.5)  # the height repeats every step (equal legs)
    bridge = g < D
    y = np.empty_like(g)
    y[~bridge] = _clinical_height(gait, geo, g[~bridge])
    # double support: cubic Hermite from the end of one single support (s = 1/2) to the
    # start of the next (s = D), values and slopes matched (d/du = D d/ds)
    eps = 1e-6
    h0, h1 = _clinical_height(gait, geo, np.array([0.5, D]))
    d0 = (h0 - _clinical_height(gait, geo, np.array([0.5 - eps]))[0]) / eps * D
    d1 = (_clinical_height(gait, geo, np.array([D + eps]))[0] - h1) / eps * D
    u = g[bridge] / D
    u2, u3 = u * u, u * u * u
    y[bridge] = (2 * u3 - 3 * u2 + 1) * h0 + (u3 - 2 * u2 + u) * d0 + (-2 * u3 + 3 * u2) * h1 + (u3 - u2) * d1
    return x, y - drop


def _clinical_height(gait: GaitReference, geo: _LegGeometry, s):
    """Hip height [m] of the clinical stance leg at its stride fraction(s) s (trunk upright),
    the foot resting on its heel (foot angle phi_f > 0) or toe (phi_f < 0):
    ``y_ankle + L_s cos(alpha - beta) + L_t cos(alpha)``."""
    alpha, beta, delta = _clinical_leg(gait, s)
    phi_f = alpha - beta + delta
    lever = np.where(phi_f > 0.0, geo.heel, geo.toe)  # the sole point on the ground
    y_ankle = -lever * np.sin(phi_f) + geo.ankle_height * np.cos(phi_f)
    return y_ankle + geo.shank * np.cos(alpha - beta) + geo.thigh * np.cos(alpha)


def _foot(pattern: WalkingPattern, gait: GaitReference, geo: _LegGeometry, sigma, side: int, pelvis):
    """Sole pose (x, y, theta) and state of one foot (side 0 left, 1 right) at its clock sigma."""
    sigma = np.asarray(sigma, dtype=float)
    L = pattern.step_length
    n = np.floor(sigma)
    f = sigma - n
    X = 2.0 * L * n - (L if side == 1 else 0.0)  # footprint of the stance that began at sigma = n
    ff, ho, to = pattern.foot_flat, pattern.heel_off, pattern.stance_fraction
    x = np.empty_like(sigma)
    y = np.empty_like(sigma)
    th = np.empty_like(sigma)
    state = np.empty(sigma.shape, dtype=np.int8)
    # heel pivot
    m = f < ff
    th_h = pattern.heel_strike_angle * (1.0 - _smoothstep5(f[m] / ff))
    rx, ry = _rotate(th_h, geo.heel, 0.0)
    x[m], y[m], th[m], state[m] = X[m] + geo.heel - rx, -ry, th_h, HEEL
    # flat
    m = (f >= ff) & (f < ho)
    x[m], y[m], th[m], state[m] = X[m], 0.0, 0.0, FLAT_FOOT
    # toe pivot
    m = (f >= ho) & (f < to)
    th_t = -pattern.toe_off_angle * _smoothstep5((f[m] - ho) / (to - ho))
    rx, ry = _rotate(th_t, geo.toe, 0.0)
    x[m], y[m], th[m], state[m] = X[m] + geo.toe - rx, -ry, th_t, TOE
    # swing
    m = f >= to
    if m.any():
        x[m], y[m], th[m] = _swing(pattern, gait, geo, n[m], f[m], side, pelvis)
        state[m] = SWING
    return x, y, th, state


def _gait_sole(gait: GaitReference, geo: _LegGeometry, sigma, side: int, pelvis):
    """The clinical sole pose (x, y, theta) carried from the pelvis, at the foot clock sigma."""
    sigma_r = sigma + (0.5 if side == 0 else 0.0)
    hx, hy = pelvis(sigma_r)
    alpha, beta, delta = _clinical_leg(gait, sigma)
    phi_t, phi_s = alpha, alpha - beta
    phi_f = phi_s + delta
    ax = hx + geo.thigh * np.sin(phi_t) + geo.shank * np.sin(phi_s)
    ay = hy - geo.thigh * np.cos(phi_t) - geo.shank * np.cos(phi_s)
    ox, oy = _rotate(phi_f, 0.0, geo.ankle_height)
    return np.stack([ax - ox, ay - oy, phi_f])


def _swing(pattern, gait, geo, n, f, side, pelvis):
    """Swing sole pose from the toe-off pose (footprint n) to the heel strike (footprint n + 1)."""
    L = pattern.step_length
    to = pattern.stance_fraction
    tau = 1.0 - to
    u = (f - to) / tau
    X0 = 2.0 * L * n - (L if side == 1 else 0.0)
    X1 = X0 + 2.0 * L
    th0, th1 = -pattern.toe_off_angle, pattern.heel_strike_angle
    one = np.ones_like(u)
    rx, ry = _rotate(th0, geo.toe, 0.0)
    P0 = np.stack([X0 + geo.toe - rx, -ry * one, th0 * one])
    rx, ry = _rotate(th1, geo.heel, 0.0)
    P1 = np.stack([X1 + geo.heel - rx, -ry * one, th1 * one])
    eps = 1e-6
    s0, s1 = n + to, n + 1.0
    G = _gait_sole(gait, geo, n + f, side, pelvis)
    G0, G1 = _gait_sole(gait, geo, s0, side, pelvis), _gait_sole(gait, geo, s1, side, pelvis)
    dG0 = (_gait_sole(gait, geo, s0 + eps, side, pelvis) - G0) / eps * tau  # d/du
    dG1 = (G1 - _gait_sole(gait, geo, s1 - eps, side, pelvis)) / eps * tau
    u2, u3 = u * u, u * u * u
    h00, h10 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u
    h01, h11 = -2 * u3 + 3 * u2, u3 - u2
    warped = G + (P0 - G0) * h00 - dG0 * h10 + (P1 - G1) * h01 - dG1 * h11
    line = P0 + (P1 - P0) * _smoothstep5(u)
    out = line + pattern.swing_scale * (warped - line)
    out[1] += pattern.swing_lift * 16.0 * u2 * (1.0 - u) ** 2
    return out[0], out[1], out[2]


def _leg_ik(geo: _LegGeometry, hip, sole):
    """Planar two-link inverse kinematics, knee forward: (phi_thigh, phi_shank, beta) [rad].

    hip: (x, y) arrays [m]; sole: (x, y, theta) arrays. beta (knee flexion) is NaN where the
    ankle is out of reach.
    """
    hx, hy = hip
    sx, sy, th = sole
    ox, oy = _rotate(th, 0.0, geo.ankle_height)
    dx, dy = sx + ox - hx, sy + oy - hy
    r2 = dx * dx + dy * dy
    Lt, Ls = geo.thigh, geo.shank
    with np.errstate(invalid="ignore"):
        cos_beta = (r2 - Lt * Lt - Ls * Ls) / (2.0 * Lt * Ls)
        beta = np.where(cos_beta <= 1.0, np.arccos(np.clip(cos_beta, -1.0, 1.0)), np.nan)
        r = np.sqrt(r2)
        gamma = np.arccos(np.clip((Lt * Lt + r2 - Ls * Ls) / (2.0 * Lt * r), -1.0, 1.0))
    psi = np.arctan2(dx, -dy)
    phi_t = psi + gamma
    return phi_t, phi_t - beta, beta
