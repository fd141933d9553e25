"""Hydraulic actuation: six double-acting cylinders driven by four-way servo valves (Eq. 27).

Everything is vectorised over the six joints in chain order (:data:`JOINT_NAMES`): every
array argument and result has shape (6,). DESIGN.md section 5 fixes the model:

* geometry -- a cylinder spans two pivots at distances ``a`` (on the parent link) and ``b``
  (on the child link) from the joint axis; its length and moment arm are
  ``x_L = sqrt(a^2 + b^2 - 2 a b cos(phi0 + s q))`` and
  ``dx_L/dq = s a b sin(phi0 + s q) / x_L``;
* chambers -- piston travel ``y = x_L - x_L,min``, volumes ``V1 = V01 + A1 y`` (cap side)
  and ``V2 = V02 + A2 (stroke - y)`` (rod side);
* pressures (Eq. 27) -- ``(V1/beta) P1' = -A1 x_L' + Q1 - C_t (P1 - P2)`` and
  ``(V2/beta) P2' = A2 x_L' - Q2 + C_t (P1 - P2)``, the internal leakage ``C_t`` being the
  paper's disturbance terms D31, D32 made explicit;
* valve (Eq. 27) -- ``Q1 = k_q x_v sqrt(dP1)``, ``Q2 = k_q x_v sqrt(dP2)``, ``dP`` chosen
  by the sign of ``x_v``; ``x_v = sat(u)``;
* torque -- ``tau = (P1 A1 - P2 A2) dx_L/dq`` and load force ``P_L = A1 P1 - A2 P2``;
* the lumped form used by the controller (Eqs. 34-35): ``P_L' = beta (K_q u - q_v q')``
  plus the leakage term.

Choices the paper leaves open, written down here:

* The square root of Eq. 27 is *signed*, ``sign(dP) sqrt(|dP|)``: when a chamber pressure
  leaves [P_r, P_s] (P1 above P_s while the valve connects it to supply) the flow reverses
  instead of becoming NaN or pumping further. Inside [P_r, P_s] it equals the paper's
  ``sqrt(|dP|)``.
* One flow gain per valve: ``k_q1 = k_q2 = k_q``.
* The valve opening ``x_v`` is expressed in volts (the command it follows) and is always
  clipped to ``[-voltage_limit, voltage_limit]`` by :func:`valve_flows`: with the valve
  dynamics off (the paper, ``x_v = u``) this is the saturation ``sat(u)``; with them on
  (:func:`valve_derivatives`) it is the spool's end stop, so an overshooting spool state
  cannot pass more flow than the fully open valve.
* Pressure range: a chamber pressure outside ``[0, P_s + margin]`` is a fault
  (:func:`pressures_in_range`); the simulator raises it.
* :func:`lumped_terms` uses the paper's ``sqrt(|dP|)`` in ``K_q`` (Eq. 35), so that ``K_q``
  never vanishes or changes sign for the controller's inversion; it agrees with
  :func:`pressure_derivatives` whenever the pressures lie in [P_r, P_s].

The hot-path functions (:func:`valve_flows`, :func:`pressure_derivatives`,
:func:`joint_torques`, ...) do not check their arguments: they are called at 10 kHz.
Parameters are checked once, when a :class:`HydraulicParameters` is built.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np

from .exceptions import FileMissingError, ParameterError, ShapeError
from .resources import default_hydraulics_path

__all__ = [
    "JOINT_NAMES",
    "MIN_MOMENT_ARM",
    "ChamberPressures",
    "ChamberVolumes",
    "HydraulicParameters",
    "LumpedTerms",
    "PressureRates",
    "ValveFlows",
    "ValveRates",
    "chamber_volumes",
    "cylinder_length",
    "effective_piston_mass",
    "equilibrium_pressures",
    "hydraulic_natural_frequency",
    "joint_torques",
    "load_force",
    "lumped_terms",
    "moment_arm",
    "pressure_derivatives",
    "pressures_in_range",
    "valve_derivatives",
    "valve_flows",
]

#: The six actuated joints in chain order; the ``[joints.NAME]`` tables of the TOML file.
JOINT_NAMES: tuple[str, ...] = ("l_ankle", "l_knee", "l_hip", "r_hip", "r_knee", "r_ankle")
#: Smallest admissible |dx_L/dq| over a joint's range [m/rad].
MIN_MOMENT_ARM = 0.005

_N = len(JOINT_NAMES)

# ---------------------------------------------------------------------------- TOML schema
# TOML key -> dataclass field, per table. "cylinder" keys may be overridden per joint.
_SUPPLY_KEYS = {
    "supply_pressure_Pa": "supply_pressure",
    "return_pressure_Pa": "return_pressure",
    "bulk_modulus_Pa": "bulk_modulus",
    "pressure_margin_Pa": "pressure_margin",
}
_VALVE_KEYS = {
    "voltage_limit_V": "voltage_limit",
    "flow_gain": "flow_gain",
    "natural_frequency_rad_s": "valve_natural_frequency",
    "damping_ratio": "valve_damping_ratio",
    "dynamics": "valve_dynamics",
}
_CYLINDER_KEYS = {
    "bore_m": "bore_diameter",
    "rod_m": "rod_diameter",
    "dead_volume_m3": ("cap_dead_volume", "rod_dead_volume"),
    "leakage_m3_per_s_Pa": "leakage_coefficient",
    "viscous_friction_N_s_per_m": "viscous_friction",
}
_JOINT_KEYS = {
    "parent_pivot_m": "parent_pivot",
    "child_pivot_m": "child_pivot",
    "phi0_rad": "pivot_angle_offset",
    "sign": "direction_sign",
    "retracted_length_m": "retracted_length",
    "stroke_m": "stroke",
}
_TABLES = ("supply", "valve", "cylinder", "joints")


class _FieldProblem(ParameterError):
    """A bad value of one field (and joint) of :class:`HydraulicParameters`."""

    def __init__(self, name: str, joint: int | None, value: Any, expected: str):
        self.field_name, self.joint, self.value, self.expected = name, joint, value, expected
        where = name if joint is None else f"{name}[{JOINT_NAMES[joint]}]"
        super().__init__(f"HydraulicParameters.{where}: expected {expected}, got {_fmt(value)}")


def _fmt(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):.6g}"
    return repr(value)


@functools.cache
def _packaged_joint_limits() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Lower and upper limits [rad] of the packaged URDF's joints (imports Pinocchio once)."""
    from .model import ExoModel

    exo = ExoModel.from_urdf()
    if exo.joint_names != JOINT_NAMES:
        raise ParameterError(f"packaged URDF joints {exo.joint_names}; expected {JOINT_NAMES}")
    return tuple(exo.lower_limits.tolist()), tuple(exo.upper_limits.tolist())


def _stationary_angles(lo: float, hi: float) -> list[float]:
    """Multiples of pi in [lo, hi]: where x_L is extremal and the moment arm vanishes."""
    return [k * math.pi for k in range(math.ceil(lo / math.pi), math.floor(hi / math.pi) + 1)]


@dataclass(frozen=True, eq=False)
class HydraulicParameters:
    """Parameters of the six cylinders and valves; arrays have shape (6,) in chain order.

    Build it with :meth:`from_toml`; derive variants with :meth:`with_changes` (a sweep of
    the bulk modulus, zero leakage, ...). Per-joint fields accept a scalar (broadcast to
    all joints). Every value is checked on construction (:class:`ParameterError`), the
    geometry against the joint range ``[lower_limits, upper_limits]``: the cylinder length
    must stay within ``[retracted_length, retracted_length + stroke]`` and the moment arm
    ``|dx_L/dq|`` at or above :data:`MIN_MOMENT_ARM`.

    Attributes:
        bore_diameter: piston diameter [m].
        rod_diameter: rod diameter [m], smaller than the bore.
        cap_dead_volume: dead volume of the cap-side chamber V01 [m^3].
        rod_dead_volume: dead volume of the rod-side chamber V02 [m^3].
        leakage_coefficient: internal leakage C_t [m^3/(s Pa)], >= 0.
        viscous_friction: piston viscous friction b_v [N s/m], >= 0 (joint damping b_v h^2).
        flow_gain: valve flow gain k_q [m^3/(s V sqrt(Pa))].
        parent_pivot: pivot distance a from the joint axis on the parent link [m].
        child_pivot: pivot distance b from the joint axis on the child link [m].
        pivot_angle_offset: angle phi0 between the pivots at q = 0 [rad].
        direction_sign: s in {-1, +1}, the sign of q in ``phi0 + s q``.
        retracted_length: pivot-to-pivot length fully retracted, x_L,min [m].
        stroke: piston stroke [m].
        lower_limits, upper_limits: joint range the geometry is checked over [rad].
        supply_pressure: P_s [Pa].
        return_pressure: P_r [Pa], 0 < P_r < P_s.
        bulk_modulus: effective oil bulk modulus beta [Pa].
        pressure_margin: pressures outside ``[0, P_s + margin]`` are a fault [Pa].
        voltage_limit: valve command saturation [V]; u in [-limit, limit].
        valve_natural_frequency: omega_v of the optional second-order valve [rad/s].
        valve_damping_ratio: zeta_v of the optional second-order valve [-].
        valve_dynamics: whether the simulator integrates the valve spool (else x_v = sat(u)).
        joint_names: the joints, :data:`JOINT_NAMES`.
        cap_area: A1 = pi bore^2 / 4 [m^2] (derived).
        rod_side_area: A2 = pi (bore^2 - rod^2) / 4 [m^2] (derived).
    """

    bore_diameter: np.ndarray
    rod_diameter: np.ndarray
    cap_dead_volume: np.ndarray
    rod_dead_volume: np.ndarray
    leakage_coefficient: np.ndarray
    viscous_friction: np.ndarray
    flow_gain: np.ndarray
    parent_pivot: np.ndarray
    child_pivot: np.ndarray
    pivot_angle_offset: np.ndarray
    direction_sign: np.ndarray
    retracted_length: np.ndarray
    stroke: np.ndarray
    lower_limits: np.ndarray
    upper_limits: np.ndarray
    supply_pressure: float
    return_pressure: float
    bulk_modulus: float
    pressure_margin: float
    voltage_limit: float
    valve_natural_frequency: float
    valve_damping_ratio: float
    valve_dynamics: bool = False
    joint_names: tuple[str, ...] = JOINT_NAMES
    # Derived, filled in __post_init__ (not constructor arguments).
    cap_area: np.ndarray = field(init=False, repr=False)
    rod_side_area: np.ndarray = field(init=False, repr=False)
    _ab2: np.ndarray = field(init=False, repr=False)  # a^2 + b^2 [m^2]
    _2ab: np.ndarray = field(init=False, repr=False)  # 2 a b [m^2]
    _sab: np.ndarray = field(init=False, repr=False)  # s a b [m^2]

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "bore_diameter",
        "rod_diameter",
        "cap_dead_volume",
        "rod_dead_volume",
        "leakage_coefficient",
        "viscous_friction",
        "flow_gain",
        "parent_pivot",
        "child_pivot",
        "pivot_angle_offset",
        "direction_sign",
        "retracted_length",
        "stroke",
        "lower_limits",
        "upper_limits",
    )
    _SCALARS: ClassVar[tuple[str, ...]] = (
        "supply_pressure",
        "return_pressure",
        "bulk_modulus",
        "pressure_margin",
        "voltage_limit",
        "valve_natural_frequency",
        "valve_damping_ratio",
    )

    def __post_init__(self) -> None:
        put = object.__setattr__
        if tuple(self.joint_names) != JOINT_NAMES:
            raise _FieldProblem("joint_names", None, tuple(self.joint_names), f"{JOINT_NAMES}")
        for name in self._ARRAYS:
            raw = getattr(self, name)
            try:
                arr = np.array(np.broadcast_to(np.asarray(raw, dtype=float), (_N,)))
            except (TypeError, ValueError):
                shape = np.shape(raw) if not isinstance(raw, str) else "a string"
                raise ShapeError(
                    f"HydraulicParameters.{name}: expected a number or shape ({_N},), got {shape}"
                ) from None
            for i in np.flatnonzero(~np.isfinite(arr)):
                raise _FieldProblem(name, int(i), float(arr[i]), "a finite number")
            arr.flags.writeable = False
            put(self, name, arr)
        for name in self._SCALARS:
            raw = getattr(self, name)
            try:
                x = float(raw)
            except (TypeError, ValueError):
                raise _FieldProblem(name, None, raw, "a number") from None
            if not math.isfinite(x):
                raise _FieldProblem(name, None, x, "a finite number")
            put(self, name, x)
        if not isinstance(self.valve_dynamics, bool | np.bool_):
            raise _FieldProblem("valve_dynamics", None, self.valve_dynamics, "true or false")
        put(self, "valve_dynamics", bool(self.valve_dynamics))
        self._check_values()
        A1 = math.pi / 4 * self.bore_diameter**2
        A2 = math.pi / 4 * (self.bore_diameter**2 - self.rod_diameter**2)
        a, b, s = self.parent_pivot, self.child_pivot, self.direction_sign
        for name, value in (
            ("cap_area", A1),
            ("rod_side_area", A2),
            ("_ab2", a * a + b * b),
            ("_2ab", 2.0 * a * b),
            ("_sab", s * a * b),
        ):
            value.flags.writeable = False
            put(self, name, value)
        self._check_geometry()

    # ------------------------------------------------------------------ checks
    def _check_values(self) -> None:
        def each(name: str, bad, expected: str) -> None:
            arr = getattr(self, name)
            for i in np.flatnonzero(bad(arr)):
                raise _FieldProblem(name, int(i), float(arr[i]), expected)

        for name in (
            "bore_diameter",
            "rod_diameter",
            "cap_dead_volume",
            "rod_dead_volume",
            "flow_gain",
            "parent_pivot",
            "child_pivot",
            "retracted_length",
            "stroke",
        ):
            each(name, lambda x: x <= 0.0, "a positive number")
        each("leakage_coefficient", lambda x: x < 0.0, "a number >= 0")
        each("viscous_friction", lambda x: x < 0.0, "a number >= 0")
        for i in np.flatnonzero(self.rod_diameter >= self.bore_diameter):
            raise _FieldProblem(
                "rod_diameter",
                int(i),
                float(self.rod_diameter[i]),
                f"less than the bore ({self.bore_diameter[i]:.6g} m)",
            )
        each("direction_sign", lambda x: (x != 1.0) & (x != -1.0), "-1 or +1")
        for i in np.flatnonzero(self.lower_limits >= self.upper_limits):
            raise _FieldProblem(
                "lower_limits",
                int(i),
                float(self.lower_limits[i]),
                f"below the upper limit ({self.upper_limits[i]:.6g} rad)",
            )
        if self.return_pressure <= 0.0:
            raise _FieldProblem("return_pressure", None, self.return_pressure, "a positive pressure [Pa]")
        if self.supply_pressure <= self.return_pressure:
            raise _FieldProblem(
                "supply_pressure",
                None,
                self.supply_pressure,
                f"a pressure above the return pressure ({self.return_pressure:.6g} Pa)",
            )
        for name in ("bulk_modulus", "voltage_limit", "valve_natural_frequency", "valve_damping_ratio"):
            if getattr(self, name) <= 0.0:
                raise _FieldProblem(name, None, getattr(self, name), "a positive number")
        if self.pressure_margin < 0.0:
            raise _FieldProblem("pressure_margin", None, self.pressure_margin, "a number >= 0 [Pa]")

    def _check_geometry(self) -> None:
        """Length within the stroke and |moment arm| >= MIN_MOMENT_ARM over each joint range.

        Exact, not sampled: on an interval of phi = phi0 + s q, x_L is monotonic between
        multiples of pi (where the arm is 0), and |dx_L/dq| = a b |sin phi| / x_L is
        unimodal on (k pi, (k+1) pi), so both extremes lie at the interval ends or at a
        multiple of pi inside it.
        """
        for i in range(_N):
            lo, hi = sorted(
                (
                    self.pivot_angle_offset[i] + self.direction_sign[i] * self.lower_limits[i],
                    self.pivot_angle_offset[i] + self.direction_sign[i] * self.upper_limits[i],
                )
            )
            phis = np.array([lo, hi, *_stationary_angles(lo, hi)])
            x_L = np.sqrt(self._ab2[i] - self._2ab[i] * np.cos(phis))
            arm = np.abs(self._sab[i] * np.sin(phis)) / x_L
            x_min, x_max = self.retracted_length[i], self.retracted_length[i] + self.stroke[i]
            rng = f"[{self.lower_limits[i]:.6g}, {self.upper_limits[i]:.6g}] rad"
            if x_L.min() < x_min:
                raise _FieldProblem(
                    "retracted_length",
                    i,
                    float(x_min),
                    f"at most the shortest cylinder length {x_L.min():.6g} m over the joint range {rng}",
                )
            if x_L.max() > x_max:
                raise _FieldProblem(
                    "stroke",
                    i,
                    float(self.stroke[i]),
                    f"at least {x_L.max() - x_min:.6g} m so that the cylinder length "
                    f"{x_L.min():.6g}..{x_L.max():.6g} m over the joint range {rng} lies within "
                    f"[retracted, retracted + stroke] = [{x_min:.6g}, {x_max:.6g}] m",
                )
            if arm.min() < MIN_MOMENT_ARM:
                raise _FieldProblem(
                    "pivot_angle_offset",
                    i,
                    float(self.pivot_angle_offset[i]),
                    f"a pivot angle (with the pivot distances) keeping |dx_L/dq| >= "
                    f"{MIN_MOMENT_ARM} m over the joint range {rng}; it falls to {arm.min():.3g} m",
                )

    # ------------------------------------------------------------------ construction
    def with_changes(self, **changes: Any) -> HydraulicParameters:
        """A copy with some fields replaced (``with_changes(bulk_modulus=3e8)``), re-checked.

        Per-joint fields accept a scalar or shape (6,). Unknown names raise ParameterError.
        """
        allowed = [f.name for f in dataclasses.fields(self) if f.init]
        unknown = sorted(set(changes) - set(allowed))
        if unknown:
            raise ParameterError(
                f"HydraulicParameters.with_changes: unknown field(s) {unknown}; expected some of {allowed}"
            )
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_toml(
        cls,
        path: str | Path | None = None,
        *,
        lower_limits: Any = None,
        upper_limits: Any = None,
    ) -> HydraulicParameters:
        """Load and check a hydraulics TOML file (layout of the packaged ``models/hydraulics.toml``).

        Args:
            path: the file; default :func:`exo_pin.resources.default_hydraulics_path`.
            lower_limits, upper_limits: joint range [rad], shape (6,), that the cylinder
                geometry must cover; default the packaged URDF's limits (this builds an
                :class:`~exo_pin.ExoModel` once, importing Pinocchio).

        Raises:
            FileMissingError: the file does not exist.
            ParameterError: not TOML, a missing or unknown table or key, a value of the
                wrong type, or a value out of range; the message names the file, the key
                (``joints.l_knee.stroke_m``), the bad value and what was expected.
            ShapeError: a joint-limit array is not of shape (6,).
        """
        path = Path(path) if path is not None else default_hydraulics_path()
        if not path.is_file():
            raise FileMissingError("hydraulics parameter file", path)
        try:
            doc = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as err:
            raise ParameterError(f"{path}: not valid TOML ({err})") from None
        except UnicodeDecodeError as err:
            raise ParameterError(f"{path}: not valid TOML (not UTF-8 text: {err})") from None

        def bad(key: str, value: Any, expected: str) -> ParameterError:
            return ParameterError(f"{path}: {key}: expected {expected}, got {_fmt(value)}")

        def keys(table: Mapping[str, Any], where: str, required, optional=()) -> None:
            missing = [k for k in required if k not in table]
            if missing:
                raise ParameterError(f"{path}: {where}: missing key(s) {missing}; expected {list(required)}")
            unknown = [k for k in table if k not in required and k not in optional]
            if unknown:
                known = [*required, *optional]
                raise ParameterError(f"{path}: {where}: unknown key(s) {unknown}; expected some of {known}")

        def number(value: Any, key: str) -> float:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise bad(key, value, "a number")
            return float(value)

        def table(parent: Mapping[str, Any], name: str, where: str) -> Mapping[str, Any]:
            value = parent[name]
            if not isinstance(value, dict):
                raise bad(where, value, "a table")
            return value

        keys(doc, "top level", _TABLES)
        supply = table(doc, "supply", "supply")
        valve = table(doc, "valve", "valve")
        cylinder = table(doc, "cylinder", "cylinder")
        joints = table(doc, "joints", "joints")
        keys(supply, "[supply]", list(_SUPPLY_KEYS))
        keys(valve, "[valve]", list(_VALVE_KEYS))
        keys(cylinder, "[cylinder]", list(_CYLINDER_KEYS))
        keys(joints, "[joints]", JOINT_NAMES)

        kwargs: dict[str, Any] = {}
        origin: dict[tuple[str, int | None], str] = {}  # (field, joint) -> TOML key
        for tname, tdict, mapping in (("supply", supply, _SUPPLY_KEYS), ("valve", valve, _VALVE_KEYS)):
            for key, fname in mapping.items():
                full = f"{tname}.{key}"
                if fname == "valve_dynamics":
                    if not isinstance(tdict[key], bool):
                        raise bad(full, tdict[key], "true or false")
                    kwargs[fname] = tdict[key]
                elif fname == "flow_gain":
                    kwargs[fname] = np.full(_N, number(tdict[key], full))
                    origin.update({(fname, i): full for i in range(_N)})
                else:
                    kwargs[fname] = number(tdict[key], full)
                origin[(fname, None)] = full
        per_joint: dict[str, np.ndarray] = {}
        for i, jname in enumerate(JOINT_NAMES):
            jtable = table(joints, jname, f"joints.{jname}")
            keys(jtable, f"[joints.{jname}]", list(_JOINT_KEYS), list(_CYLINDER_KEYS))
            for key, fnames in (*_JOINT_KEYS.items(), *_CYLINDER_KEYS.items()):
                if key in jtable:
                    full, value = f"joints.{jname}.{key}", jtable[key]
                else:
                    full, value = f"cylinder.{key}", cylinder[key]
                x = number(value, full)
                for fname in (fnames,) if isinstance(fnames, str) else fnames:
                    per_joint.setdefault(fname, np.empty(_N))[i] = x
                    origin[(fname, i)] = full
        kwargs.update(per_joint)
        if lower_limits is None or upper_limits is None:
            default_lower, default_upper = _packaged_joint_limits()
            lower_limits = default_lower if lower_limits is None else lower_limits
            upper_limits = default_upper if upper_limits is None else upper_limits
        for name, value in (("lower_limits", lower_limits), ("upper_limits", upper_limits)):
            arr = np.asarray(value, dtype=float)
            if arr.shape != (_N,):
                raise ShapeError(f"{name}: expected shape ({_N},), got {arr.shape}")
            kwargs[name] = arr
            origin.update({(name, i): f"{name} argument" for i in range(_N)})
        try:
            return cls(**kwargs)
        except _FieldProblem as err:
            key = origin.get((err.field_name, err.joint), err.field_name)
            if err.joint is not None and not key.startswith("joints."):
                key = f"{key} (joint {JOINT_NAMES[err.joint]})"
            raise bad(key, err.value, err.expected) from None


# ---------------------------------------------------------------------------- results
class ChamberVolumes(NamedTuple):
    """Chamber volumes [m^3], each shape (6,): V1 cap side, V2 rod side."""

    V1: np.ndarray
    V2: np.ndarray


class ChamberPressures(NamedTuple):
    """Chamber pressures [Pa], each shape (6,): P1 cap side, P2 rod side."""

    P1: np.ndarray
    P2: np.ndarray


class ValveFlows(NamedTuple):
    """Valve flows [m^3/s], each shape (6,): Q1 into the cap chamber, Q2 out of the rod chamber."""

    Q1: np.ndarray
    Q2: np.ndarray


class PressureRates(NamedTuple):
    """Time derivatives of the chamber pressures [Pa/s], each shape (6,)."""

    P1_dot: np.ndarray
    P2_dot: np.ndarray


class ValveRates(NamedTuple):
    """Time derivatives of the valve spool state: x_v' [V/s] and x_v'' [V/s^2], shape (6,)."""

    xdot_v: np.ndarray
    xddot_v: np.ndarray


class LumpedTerms(NamedTuple):
    """The lumped pressure dynamics of Eqs. 34-35, ``P_L' = beta (K_q u - q_v q') + leakage``.

    Attributes:
        K_q: diagonal of the flow gain matrix K_q [m^2/(s V)] (Eq. 35), shape (6,):
            ``k_q A1/V1 sqrt|dP1| + k_q A2/V2 sqrt|dP2|``, dP chosen by the valve sign.
        q_v: diagonal of q_v [m^3/rad] (Eq. 35), shape (6,): ``(A1^2/V1 + A2^2/V2) dx_L/dq``.
        h: diagonal of h, the moment arms dx_L/dq [m/rad] (Eq. 34), shape (6,).
        leakage: the leakage part of P_L' [N/s], shape (6,):
            ``-beta C_t (P1 - P2) (A1/V1 + A2/V2)`` (part of the paper's Delta_4).
    """

    K_q: np.ndarray
    q_v: np.ndarray
    h: np.ndarray
    leakage: np.ndarray


# ---------------------------------------------------------------------------- geometry
def cylinder_length(params: HydraulicParameters, q_joints: np.ndarray) -> np.ndarray:
    """Pivot-to-pivot cylinder length x_L [m], shape (6,), at joint angles q_joints [rad] (6,).

    ``x_L = sqrt(a^2 + b^2 - 2 a b cos(phi0 + s q))`` (DESIGN.md section 5).
    """
    p = params
    return np.sqrt(p._ab2 - p._2ab * np.cos(p.pivot_angle_offset + p.direction_sign * q_joints))


def _length_and_arm(p: HydraulicParameters, q_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    phi = p.pivot_angle_offset + p.direction_sign * q_joints
    x_L = np.sqrt(p._ab2 - p._2ab * np.cos(phi))
    return x_L, p._sab * np.sin(phi) / x_L


def moment_arm(params: HydraulicParameters, q_joints: np.ndarray) -> np.ndarray:
    """Moment arm dx_L/dq [m/rad], shape (6,), at joint angles q_joints [rad] (6,).

    ``dx_L/dq = s a b sin(phi0 + s q) / x_L`` (the paper's h, Eq. 34). Positive when
    increasing q extends the cylinder. A float64 (6,) input takes a compiled path with the
    same operations (bit for bit the numpy result; the controllers call this every sample).
    """
    q = q_joints
    if type(q) is np.ndarray and q.shape == (_N,) and q.dtype == np.float64:
        from ._kernels.plant import moment_arms

        if not q.flags.writeable:  # a read-only array is another numba type: compile once
            q = q.copy()

        p = params
        out = np.empty(_N)
        moment_arms(p.pivot_angle_offset, p.direction_sign, p._ab2, p._2ab, p._sab, q, out)
        return out
    return _length_and_arm(params, q_joints)[1]


def _volumes(p: HydraulicParameters, x_L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = x_L - p.retracted_length  # piston travel [m]
    return p.cap_dead_volume + p.cap_area * y, p.rod_dead_volume + p.rod_side_area * (p.stroke - y)


def chamber_volumes(params: HydraulicParameters, q_joints: np.ndarray) -> ChamberVolumes:
    """Chamber volumes [m^3] at joint angles q_joints [rad] (6,); each result shape (6,).

    ``V1 = V01 + A1 y``, ``V2 = V02 + A2 (stroke - y)`` with ``y = x_L - x_L,min``.
    """
    return ChamberVolumes(*_volumes(params, cylinder_length(params, q_joints)))


# ---------------------------------------------------------------------------- valve
def _signed_sqrt(x: np.ndarray) -> np.ndarray:
    return np.copysign(np.sqrt(np.abs(x)), x)


def valve_flows(params: HydraulicParameters, x_v: np.ndarray, P1: np.ndarray, P2: np.ndarray) -> ValveFlows:
    """Valve flows Q1 (into the cap chamber) and Q2 (out of the rod chamber) [m^3/s], (6,).

    Args:
        params: the parameters.
        x_v: valve opening [V], shape (6,): the command u when the valve dynamics are off,
            else the spool state; clipped to ``[-voltage_limit, voltage_limit]`` either way.
        P1: cap-side chamber pressure [Pa], shape (6,).
        P2: rod-side chamber pressure [Pa], shape (6,).

    Eq. 27 with a signed square root, ``Q = k_q x_v sign(dP) sqrt(|dP|)``: a pressure beyond
    the port it is connected to reverses the flow.
    """
    p = params
    x_v = np.minimum(np.maximum(x_v, -p.voltage_limit), p.voltage_limit)  # x_v = sat(u)
    opening = x_v >= 0.0
    # Eq. 27: dP1 = Ps - P1, dP2 = P2 - Pr if x_v >= 0; dP1 = P1 - Pr, dP2 = Ps - P2 otherwise.
    dP1 = np.where(opening, p.supply_pressure - P1, P1 - p.return_pressure)
    dP2 = np.where(opening, P2 - p.return_pressure, p.supply_pressure - P2)
    kx = p.flow_gain * x_v
    return ValveFlows(kx * _signed_sqrt(dP1), kx * _signed_sqrt(dP2))  # Eq. 27: Q = k_q x_v sqrt(dP)


def valve_derivatives(
    params: HydraulicParameters, x_v: np.ndarray, xdot_v: np.ndarray, u: np.ndarray
) -> ValveRates:
    """Optional second-order valve: ``x_v'' = omega^2 (sat(u) - x_v) - 2 zeta omega x_v'``.

    Args:
        x_v: spool state [V], shape (6,); xdot_v: its rate [V/s], shape (6,).
        u: valve command [V], shape (6,), saturated at ``voltage_limit``.
    Returns:
        :class:`ValveRates` (x_v' [V/s], x_v'' [V/s^2]).
    """
    p = params
    w = p.valve_natural_frequency
    u_sat = np.minimum(np.maximum(u, -p.voltage_limit), p.voltage_limit)
    return ValveRates(
        np.asarray(xdot_v, dtype=float), w * w * (u_sat - x_v) - 2.0 * p.valve_damping_ratio * w * xdot_v
    )


# ---------------------------------------------------------------------------- pressures
def pressure_derivatives(
    params: HydraulicParameters,
    q_joints: np.ndarray,
    qdot_joints: np.ndarray,
    P1: np.ndarray,
    P2: np.ndarray,
    x_v: np.ndarray,
) -> PressureRates:
    """Chamber pressure rates P1', P2' [Pa/s], each shape (6,) (Eq. 27).

    Args:
        q_joints: joint angles [rad], shape (6,); qdot_joints: joint rates [rad/s], (6,).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (6,).
        x_v: valve opening [V], shape (6,) (see :func:`valve_flows`).

    ``(V1/beta) P1' = -A1 x_L' + Q1 - C_t (P1 - P2)``,
    ``(V2/beta) P2' = A2 x_L' - Q2 + C_t (P1 - P2)``, ``x_L' = (dx_L/dq) q'``.
    """
    p = params
    x_L, h = _length_and_arm(p, q_joints)
    V1, V2 = _volumes(p, x_L)
    Q1, Q2 = valve_flows(p, x_v, P1, P2)
    xdot_L = h * qdot_joints  # piston speed [m/s]
    Q_leak = p.leakage_coefficient * (P1 - P2)  # internal leakage, cap -> rod [m^3/s]
    beta = p.bulk_modulus
    P1_dot = beta / V1 * (Q1 - p.cap_area * xdot_L - Q_leak)  # Eq. 27, first line
    P2_dot = beta / V2 * (p.rod_side_area * xdot_L - Q2 + Q_leak)  # Eq. 27, second line
    return PressureRates(P1_dot, P2_dot)


def load_force(params: HydraulicParameters, P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """Cylinder load force ``P_L = A1 P1 - A2 P2`` [N], shape (6,), from pressures [Pa] (6,)."""
    return params.cap_area * P1 - params.rod_side_area * P2  # Eq. 34: P_L = A1 x4 - A2 x5


def joint_torques(
    params: HydraulicParameters, q_joints: np.ndarray, P1: np.ndarray, P2: np.ndarray
) -> np.ndarray:
    """Joint torques ``tau = (P1 A1 - P2 A2) dx_L/dq`` [N m], shape (6,) (Eq. 30).

    Args:
        q_joints: joint angles [rad], shape (6,).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (6,).
    """
    return load_force(params, P1, P2) * moment_arm(params, q_joints)  # tau = h P_L


def friction_torques(
    params: HydraulicParameters, q_joints: np.ndarray, qdot_joints: np.ndarray
) -> np.ndarray:
    """Joint torques of the pistons' viscous friction ``-b_v h^2 q'`` [N m], shape (6,).

    The piston force ``-b_v x_L'`` with ``x_L' = h q'`` acts on the joint through the
    moment arm h; it is the paper's ``B q'`` term (Eq. 30) with ``B = b_v h^2``.
    """
    h = moment_arm(params, q_joints)
    return -params.viscous_friction * h * h * qdot_joints


def pressures_in_range(params: HydraulicParameters, P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """Boolean mask (6,): both chamber pressures [Pa] within ``[0, P_s + pressure_margin]``.

    A False entry is a fault for the simulator to report (DESIGN.md section 5).
    """
    hi = params.supply_pressure + params.pressure_margin
    return (P1 >= 0.0) & (P1 <= hi) & (P2 >= 0.0) & (P2 <= hi)


def equilibrium_pressures(
    params: HydraulicParameters,
    q_joints: np.ndarray,
    tau: np.ndarray,
    mean_pressure: float | None = None,
) -> ChamberPressures:
    """Chamber pressures [Pa] (6,) that produce the joint torques tau [N m] (6,) at q_joints.

    Solves ``A1 P1 - A2 P2 = tau / (dx_L/dq)`` with ``(P1 + P2) / 2 = mean_pressure``
    (default ``(P_s + P_r) / 2``, equal headroom to both ports). Where that pair leaves
    [P_r, P_s], P1 is moved to the nearest value for which both pressures lie in
    [P_r, P_s] and the torque is still met; if the torque needs more than the cylinder
    can give there, both pressures are clipped into [P_r, P_s] and the torque is not met
    (check with :func:`joint_torques`).
    """
    p = params
    Ps, Pr = p.supply_pressure, p.return_pressure
    Pm = 0.5 * (Ps + Pr) if mean_pressure is None else float(mean_pressure)
    A1, A2 = p.cap_area, p.rod_side_area
    F = np.asarray(tau, dtype=float) / moment_arm(p, q_joints)  # required load force P_L [N]
    P1 = (F + 2.0 * A2 * Pm) / (A1 + A2)  # A1 P1 - A2 (2 Pm - P1) = F
    # P2 = (A1 P1 - F) / A2 in [Pr, Ps]  <=>  P1 in [(F + A2 Pr)/A1, (F + A2 Ps)/A1].
    lo = np.maximum(Pr, (F + A2 * Pr) / A1)
    hi = np.minimum(Ps, (F + A2 * Ps) / A1)
    P1 = np.clip(np.minimum(np.maximum(P1, lo), hi), Pr, Ps)
    P2 = np.clip((A1 * P1 - F) / A2, Pr, Ps)
    return ChamberPressures(P1, P2)


def effective_piston_mass(
    params: HydraulicParameters, q_joints: np.ndarray, inertia: np.ndarray
) -> np.ndarray:
    """Mass at the piston [kg] (6,) equivalent to a joint inertia [kg m^2] (6,): ``I / h^2``."""
    h = moment_arm(params, q_joints)
    return np.asarray(inertia, dtype=float) / (h * h)


def hydraulic_natural_frequency(
    params: HydraulicParameters, q_joints: np.ndarray, m_eff: np.ndarray
) -> np.ndarray:
    """Hydraulic natural frequency [rad/s], shape (6,), of a closed-valve cylinder.

    ``omega_h = sqrt(beta (A1^2/V1 + A2^2/V2) / m_eff)`` (DESIGN.md section 5), the oil
    columns acting as springs on the effective mass at the piston ``m_eff`` [kg] (6,);
    for a joint inertia I [kg m^2], ``m_eff = I / (dx_L/dq)^2``
    (:func:`effective_piston_mass`). Valid about a state with ``P_L = 0``.
    """
    p = params
    V1, V2 = _volumes(p, cylinder_length(p, q_joints))
    k_h = p.bulk_modulus * (p.cap_area**2 / V1 + p.rod_side_area**2 / V2)  # oil stiffness [N/m]
    return np.sqrt(k_h / np.asarray(m_eff, dtype=float))


def lumped_terms(
    params: HydraulicParameters,
    q_joints: np.ndarray,
    P1: np.ndarray,
    P2: np.ndarray,
    x_v_sign: np.ndarray,
) -> LumpedTerms:
    """The lumped terms of Eqs. 34-35 at (q, P1, P2) for a valve opening of sign x_v_sign.

    Args:
        q_joints: joint angles [rad], shape (6,).
        P1, P2: cap- and rod-side chamber pressures [Pa], shape (6,).
        x_v_sign: shape (6,); only its sign matters (>= 0: supply to the cap chamber), it
            picks the pressure drops of Eq. 27 (the controller passes the sign of Q_Ld).

    With these, ``P_L' = beta (K_q u - q_v q') + leakage`` holds exactly (u within the
    saturation, pressures within [P_r, P_s]).
    """
    p = params
    x_L, h = _length_and_arm(p, q_joints)
    V1, V2 = _volumes(p, x_L)
    A1, A2 = p.cap_area, p.rod_side_area
    opening = np.asarray(x_v_sign) >= 0.0
    dP1 = np.where(opening, p.supply_pressure - P1, P1 - p.return_pressure)  # Eq. 27
    dP2 = np.where(opening, P2 - p.return_pressure, p.supply_pressure - P2)
    K_q = p.flow_gain * (A1 / V1 * np.sqrt(np.abs(dP1)) + A2 / V2 * np.sqrt(np.abs(dP2)))  # Eq. 35
    q_v = (A1 * A1 / V1 + A2 * A2 / V2) * h  # Eq. 35
    leakage = -p.bulk_modulus * p.leakage_coefficient * (P1 - P2) * (A1 / V1 + A2 / V2)
    return LumpedTerms(K_q, q_v, h, leakage)


# ---------------------------------------------------------------------------- compiled fast path
def _packed_parameters(params: HydraulicParameters) -> np.ndarray:
    """The parameters as one (15, 6) array for the compiled kernels (exo_pin._kernels.plant).

    Rows follow the kernel's row constants (a^2 + b^2, 2 a b, s a b, phi0, s, A1, A2, V01,
    V02, x_L,min, stroke, C_t, b_v, k_q); the last row holds the scalars
    (P_s, P_r, beta, voltage limit, omega_v, zeta_v).
    """
    from ._kernels import plant as _kp

    p = params
    out = np.zeros((_kp.N_HYD_ROWS, _N))
    for row, value in (
        (_kp.AB2, p._ab2),
        (_kp.TWO_AB, p._2ab),
        (_kp.SAB, p._sab),
        (_kp.PHI0, p.pivot_angle_offset),
        (_kp.SIGN, p.direction_sign),
        (_kp.CAP_AREA, p.cap_area),
        (_kp.ROD_AREA, p.rod_side_area),
        (_kp.V01, p.cap_dead_volume),
        (_kp.V02, p.rod_dead_volume),
        (_kp.XMIN, p.retracted_length),
        (_kp.STROKE, p.stroke),
        (_kp.LEAK, p.leakage_coefficient),
        (_kp.VISC, p.viscous_friction),
        (_kp.KQ, p.flow_gain),
    ):
        out[row] = value
    scalars = out[_kp.SCALARS]
    scalars[_kp.P_SUPPLY] = p.supply_pressure
    scalars[_kp.P_RETURN] = p.return_pressure
    scalars[_kp.BETA] = p.bulk_modulus
    scalars[_kp.U_LIMIT] = p.voltage_limit
    scalars[_kp.OMEGA_V] = p.valve_natural_frequency
    scalars[_kp.ZETA_V] = p.valve_damping_ratio
    out.flags.writeable = False
    return out


def _fast_rates(
    params: HydraulicParameters,
    q_joints: np.ndarray,
    qdot_joints: np.ndarray,
    P1: np.ndarray,
    P2: np.ndarray,
    x_v: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compiled ``(joint_torques + friction_torques, P1', P2')`` in one pass (the plant's fast
    path; for tests and benchmarks: the plant keeps the packed parameters itself)."""
    from ._kernels.plant import hydraulic_rhs

    tau, P1_dot, P2_dot = np.empty(_N), np.empty(_N), np.empty(_N)
    f = np.ascontiguousarray
    hydraulic_rhs(
        _packed_parameters(params),
        f(q_joints, dtype=float),
        f(qdot_joints, dtype=float),
        f(P1, dtype=float),
        f(P2, dtype=float),
        f(x_v, dtype=float),
        tau,
        P1_dot,
        P2_dot,
    )
    return tau, P1_dot, P2_dot
