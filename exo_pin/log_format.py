"""The compact on-disk form of a log (``SimulationLog.save_npz(path, compact=True)``).

A walk's log holds ~150 numbers a sample; as float64 in a compressed npz that is ~850 bytes a
sample, 51 MB per simulated minute at 1 kHz. Deflate does little on float64 (its low mantissa
bytes are noise) and float32 alone halves it (~24 MB per minute). The compact form stores each
signal as:

- ``t`` [s]: float64, exactly;
- every other float signal: float32 with its mantissa rounded to :data:`MANTISSA_BITS` bits
  (relative error <= 2**-(MANTISSA_BITS + 1) + 2**-24 = 7.7e-6, the two roundings; NaN and
  inf kept; a magnitude beyond float32's range becomes inf, one below 1.2e-38 loses its
  relative precision), loaded back as float32;
- the small-integer signals of :data:`INT8_SIGNALS` (``contact_state``: 0 open, 1 stick,
  2 slide) as int8, exactly (a float one whose values are not all integers in [-128, 127]
  is stored as a float signal instead);
- integer and boolean signals (``phase``, ``normal_ok``, ...) as they are;
- the signals of :data:`DERIVED_SIGNALS` (``joint_power`` = ``tau * v[:, 3:]`` [W]) not at all
  when they are exactly that function of the others in memory; the loader recomputes them
  from the stored (rounded) ``tau`` and ``v``.

A float signal is stored as its bit patterns' second difference along time (the linear
prediction's residual, modulo 2**32 or 2**64), zigzag-mapped and split into byte planes,
which deflate then compresses: ~1 byte a number. It is stored under ``NAME__f32d2`` (float32)
or ``NAME__f64d2`` (float64) as a uint8 array (channels, bytes, n); ``log_format_json`` names
every signal in order with its codec and shape. :func:`decode` reverses it (also usable on a
plain ``np.load``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np

__all__ = [
    "DERIVED_SIGNALS",
    "EXACT_SIGNALS",
    "FORMAT_KEY",
    "INT8_SIGNALS",
    "MANTISSA_BITS",
    "decode",
    "encode",
    "is_compact",
    "round_mantissa",
]

#: Mantissa bits kept of float32's 23 for the rounded float signals.
MANTISSA_BITS = 16
#: Float signals kept as float64, exactly.
EXACT_SIGNALS = ("t",)
#: Float signals of small integers stored as int8.
INT8_SIGNALS = ("contact_state",)
#: Signals the loader recomputes: name -> (the signals it needs, a description).
DERIVED_SIGNALS = {"joint_power": (("tau", "v"), "tau * v[:, 3:]")}
#: The npz entry holding the compact form's description (strict JSON).
FORMAT_KEY = "log_format_json"
_VERSION = 1
_CODECS = {"f32d2": (np.uint32, 4), "f64d2": (np.uint64, 8)}


def round_mantissa(a: np.ndarray, bits: int = MANTISSA_BITS) -> np.ndarray:
    """``a`` as float32 with its finite values' mantissas rounded (to nearest) to ``bits`` bits."""
    f = np.ascontiguousarray(a, dtype=np.float32)
    drop = 23 - int(bits)
    if drop <= 0:
        return f
    u = f.view(np.uint32).astype(np.uint64)
    u = ((u + np.uint64(1 << (drop - 1))) >> np.uint64(drop)) << np.uint64(drop)
    rounded = u.astype(np.uint32).view(np.float32)
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(f), rounded, f)


def _derived(name: str, signals: Mapping[str, np.ndarray]) -> np.ndarray:
    if name == "joint_power":
        return signals["tau"] * signals["v"][:, 3:]
    raise KeyError(name)


def _pack(a: np.ndarray, codec: str) -> np.ndarray:
    """(n, ...) -> uint8 (channels, bytes, n): second difference of the bit patterns, zigzag, byte planes."""
    utype, size = _CODECS[codec]
    n = a.shape[0]
    flat = np.ascontiguousarray(a.reshape(n, int(np.prod(a.shape[1:], dtype=int))).T)  # (channels, n)
    u = flat.view(utype)
    zero = np.zeros((u.shape[0], 1), utype)
    d = np.diff(np.diff(u, axis=1, prepend=zero), axis=1, prepend=zero)  # wraps modulo 2**bits
    s = d.view(np.int32 if size == 4 else np.int64)
    z = ((s << 1) ^ (s >> (8 * size - 1))).view(utype).astype(f"<u{size}")
    return np.ascontiguousarray(z.view(np.uint8).reshape(z.shape[0], n, size).transpose(0, 2, 1))


def _unpack(planes: np.ndarray, codec: str, shape: tuple[int, ...]) -> np.ndarray:
    utype, size = _CODECS[codec]
    channels, _, n = planes.shape
    z = np.ascontiguousarray(planes.transpose(0, 2, 1)).view(f"<u{size}").reshape(channels, n).astype(utype)
    sign = (z & utype(1)).view(np.int32 if size == 4 else np.int64)
    d = ((z >> utype(1)).view(sign.dtype) ^ -sign).view(utype)
    u = np.cumsum(np.cumsum(d, axis=1, dtype=utype), axis=1, dtype=utype)
    dtype = np.float32 if size == 4 else np.float64
    return np.ascontiguousarray(u.view(dtype).T).reshape(shape)


def _is_int8(a: np.ndarray) -> bool:
    with np.errstate(invalid="ignore"):
        return bool(np.all(np.isfinite(a)) and np.all(a == np.round(a)) and np.all(np.abs(a) <= 127))


def encode(signals: Mapping[str, np.ndarray], bits: int = MANTISSA_BITS) -> dict[str, np.ndarray]:
    """The npz entries of the compact form of ``signals`` (name -> (n, ...) arrays, equal n)."""
    out: dict[str, np.ndarray] = {}
    described: list[dict] = []
    for name, a in signals.items():
        a = np.asarray(a)
        entry = {"name": name, "shape": list(a.shape)}
        needs, _ = DERIVED_SIGNALS.get(name, ((), ""))
        if (
            needs
            and all(k in signals for k in needs)
            and np.array_equal(a, _derived(name, signals), equal_nan=True)
        ):
            entry["codec"] = "derived"
        elif a.dtype.kind != "f":
            entry["codec"] = "raw"
            out[name] = a
        elif name in INT8_SIGNALS and _is_int8(a):
            entry["codec"] = "int8"
            out[name] = a.astype(np.int8)
        elif name in EXACT_SIGNALS:
            entry["codec"] = "f64d2"
            out[f"{name}__f64d2"] = _pack(a.astype(np.float64), "f64d2")
        else:
            entry["codec"] = "f32d2"
            entry["mantissa_bits"] = int(bits)
            out[f"{name}__f32d2"] = _pack(round_mantissa(a, bits), "f32d2")
        described.append(entry)
    out[FORMAT_KEY] = np.array(json.dumps({"version": _VERSION, "signals": described}))
    return out


def is_compact(entries: Mapping[str, np.ndarray] | object) -> bool:
    """Whether npz entries (a mapping or an ``np.load`` result's ``files``) are the compact form."""
    names = getattr(entries, "files", entries)
    return FORMAT_KEY in names


def decode(entries: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The signals of a compact form's entries (see :func:`encode`), in their order and shapes.

    Raises:
        ValueError: an unknown version or codec, or an entry of the wrong shape.
    """
    doc = json.loads(str(entries[FORMAT_KEY]))
    if doc.get("version") != _VERSION:
        raise ValueError(f"log format version {doc.get('version')!r}: expected {_VERSION}")
    signals: dict[str, np.ndarray] = {}
    derived = []
    for entry in doc["signals"]:
        name, codec, shape = entry["name"], entry["codec"], tuple(entry["shape"])
        if codec == "derived":
            derived.append((name, shape))
            signals[name] = np.empty(0)  # keeps the order; filled below
            continue
        if codec in ("raw", "int8"):
            a = np.asarray(entries[name])
        elif codec in _CODECS:
            a = _unpack(np.asarray(entries[f"{name}__{codec}"]), codec, shape)
        else:
            raise ValueError(f"signal {name!r}: unknown codec {codec!r}")
        if a.shape != shape:
            raise ValueError(f"signal {name!r}: expected shape {shape}, got {a.shape}")
        signals[name] = a
    for name, shape in derived:
        signals[name] = _derived(name, signals).reshape(shape)
    return signals
