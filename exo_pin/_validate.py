"""Argument checks shared by the public API: shape and finiteness, with one-line messages."""

from __future__ import annotations

import math

import numpy as np

from .exceptions import NonFiniteError, ParameterError, ShapeError

_F64 = np.dtype(np.float64)


def vector(name: str, value, size: int) -> np.ndarray:
    """``value`` as a float64 array of shape ``(size,)``; a named error otherwise."""
    if type(value) is np.ndarray and value.dtype == _F64 and value.shape == (size,):
        if math.isfinite(value.dot(value)):  # fast path for the hot loop
            return value
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ShapeError(f"{name}: expected shape ({size},), got {arr.shape}")
    if not math.isfinite(arr.dot(arr)) and not np.isfinite(arr).all():  # fast path first
        raise NonFiniteError(f"{name}: expected finite values, got {arr.tolist()}")
    return arr


def matrix(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    """``value`` as a float64 array of ``shape``; a named error otherwise."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ShapeError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"{name}: expected finite values")
    return arr


def positive(name: str, value) -> float:
    """``value`` as a finite float > 0."""
    from .exceptions import ParameterError

    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a positive number, got {value!r}") from None
    if not np.isfinite(x) or x <= 0.0:
        raise ParameterError(f"{name}: expected a positive number, got {value!r}")
    return x


def gains(owner: str, name: str, value, *, size: int | None = None, allow_zero: bool = True) -> None:
    """Check a gain: finite, >= 0 (or > 0), scalar or of length ``size``; ParameterError naming it."""
    from .exceptions import ParameterError

    arr = np.atleast_1d(np.asarray(value, dtype=float)) if _is_numeric(value) else None
    if arr is None or not np.isfinite(arr).all():
        raise ParameterError(f"{owner}.{name}: expected finite number(s), got {value!r}")
    if size is not None and arr.size not in (1, size):
        raise ParameterError(f"{owner}.{name}: expected {size} values, got {arr.size}")
    bad = arr < 0.0 if allow_zero else arr <= 0.0
    if bad.any():
        expected = "values >= 0" if allow_zero else "positive values"
        raise ParameterError(f"{owner}.{name}: expected {expected}, got {value!r}")


def _is_numeric(value) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def integer_at_least(name: str, value, minimum: int) -> int:
    """``value`` as an int >= ``minimum`` (a bool is not an integer); a ParameterError naming
    ``name`` (e.g. ``"ContactAllocation.unload_samples"``) otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ParameterError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def number_at_least(
    name: str,
    value,
    minimum: float = 0.0,
    *,
    strict: bool = False,
    unit: str = "",
    none_ok: bool = False,
    inf_ok: bool = False,
):
    """``value`` unchanged if it is a finite number >= ``minimum`` (> with ``strict``; None
    passes with ``none_ok``, +inf with ``inf_ok``); a ParameterError naming ``name`` and the
    expectation otherwise: "expected a positive number", "expected a number >= 0 [N] or None", ...

    Args:
        unit: shown after the bound, e.g. ``"[N]"``.
    """
    if value is None and none_ok:
        return value
    ok = not isinstance(value, bool) and isinstance(value, int | float | np.number)
    ok = ok and (math.isfinite(value) or (inf_ok and value == math.inf))
    if ok and (value > minimum if strict else value >= minimum):
        return value
    if strict and minimum == 0.0:
        expected = "a positive number"
    else:
        expected = f"a number {'>' if strict else '>='} {minimum:g}"
    expected += f" {unit}" if unit else ""
    expected += " or None" if none_ok else ""
    expected += " or inf" if inf_ok else ""
    raise ParameterError(f"{name}: expected {expected}, got {value!r}")
