"""What a run produces: its log, its result, and the one JSON serializer of exo_pin.

:class:`SimulationLog` holds a run's time series (npz on disk), :class:`SimulationResult` a
finished run. Every JSON document exo_pin writes (``metrics.json``, ``sweep.json``, a log's
metadata) goes through :func:`jsonable` / :func:`json_text`: strict JSON, where NaN and
infinity become ``null`` and numpy values become plain numbers and lists.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .io import atomic_write_bytes, atomic_write_text

__all__ = ["SimulationLog", "SimulationResult", "json_text", "jsonable", "summary_metrics", "write_json"]


def jsonable(obj: Any) -> Any:
    """A copy of ``obj`` that ``json.dumps`` writes as strict JSON: NaN and inf become None,
    numpy scalars and arrays become Python numbers and lists, tuples lists, paths strings."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def json_text(obj: Any, *, indent: int | None = 2) -> str:
    """``obj`` as strict JSON text (see :func:`jsonable`)."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False)


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as strict, indented JSON to ``path``, atomically."""
    return atomic_write_text(path, json_text(obj))


@dataclass
class SimulationLog:
    """Time series of a run, one row per logged sample. ``signals`` maps name -> array (n, ...).

    Standard signals: t [s], q (9), v (9), P1 (6), P2 (6) [Pa], u (6) [V], tau (6) [N m],
    F_hm (9) [N, N, N m] x 3, x_h (9) human poses, F_L (3), F_R (3) ground wrenches at the
    soles, phase (index into ``phase_names``), constraint_residual [m, rad], and whatever the
    controller reports in ``signals()``. In memory every float signal is float64; on disk
    (:meth:`save_npz`) either as it is or, for the walk, in the compact form of
    :mod:`exo_pin.log_format` (``t`` float64, the other float signals float32 to a relative
    7.7e-6, ``contact_state`` int8, ``joint_power`` recomputed on loading).
    """

    signals: dict[str, np.ndarray]
    phase_names: tuple[str, ...]
    n: int = 0
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name][: self.n]

    def __contains__(self, name: str) -> bool:
        return name in self.signals

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    def truncated(self) -> SimulationLog:
        """A copy holding only the rows filled so far."""
        return SimulationLog(
            {k: v[: self.n].copy() for k, v in self.signals.items()},
            self.phase_names,
            self.n,
            dict(self.meta),
        )

    def save_npz(self, path: str | Path, *, compact: bool = False) -> Path:
        """Save as a compressed npz (atomically); ``phase_names`` and ``meta`` (strict JSON) included.

        Args:
            path: the file.
            compact: the compact form of :mod:`exo_pin.log_format` (the walk's log): ``t``
                float64, the other float signals float32 rounded to 16 mantissa bits
                (relative error <= 7.7e-6), ``contact_state`` int8, ``joint_power`` recomputed
                on loading; ~1 byte a number instead of ~6. False: every signal as it is.
        """
        from . import log_format

        buf = io.BytesIO()
        arrays = {k: v[: self.n] for k, v in self.signals.items()}
        if compact:
            arrays = log_format.encode(arrays)
        arrays["phase_names"] = np.array(self.phase_names)
        arrays["meta_json"] = np.array(json_text(self.meta, indent=None))
        np.savez_compressed(buf, **arrays)
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load_npz(cls, path: str | Path) -> SimulationLog:
        """Read a log written by :meth:`save_npz` (either form: the same signal names, order
        and shapes; a compact log's rounded signals come back as float32)."""
        from . import log_format

        with np.load(path, allow_pickle=False) as z:
            if log_format.is_compact(z):
                signals = log_format.decode(z)
            else:
                signals = {k: z[k] for k in z.files if k not in ("phase_names", "meta_json")}
            names = tuple(str(s) for s in z["phase_names"])
            meta = json.loads(str(z["meta_json"]))
        n = len(signals["t"])
        return cls(signals, names, n, meta)


@dataclass(frozen=True)
class SimulationResult:
    """A finished run: its log, summary metrics, wall time [s], the final state and where files went."""

    log: SimulationLog
    metrics: dict
    wall_time_s: float
    final_state: np.ndarray
    out_dir: Path | None = None


def summary_metrics(log: SimulationLog, wall: float) -> dict:
    """The metrics every run reports: samples, simulated and wall time [s], real-time factor,
    interaction-force RMS and max (9 components), constraint residual max [m, rad],
    chamber pressure range [Pa] and the phases visited."""
    t = log["t"]
    F = log["F_hm"]
    duration = float(t[-1] - t[0]) if log.n > 1 else 0.0
    return {
        "samples": int(log.n),
        "simulated_s": duration,
        "wall_time_s": wall,
        "real_time_factor": duration / wall if wall > 0 else math.inf,
        "force_rms": np.sqrt(np.nanmean(F**2, axis=0)).tolist() if log.n else [],
        "force_max": np.nanmax(np.abs(F), axis=0).tolist() if log.n else [],
        "constraint_residual_max": float(np.nanmax(log["constraint_residual"])) if log.n else 0.0,
        "pressure_min_Pa": float(min(np.nanmin(log["P1"]), np.nanmin(log["P2"]))) if log.n else 0.0,
        "pressure_max_Pa": float(max(np.nanmax(log["P1"]), np.nanmax(log["P2"]))) if log.n else 0.0,
        "phases": sorted({log.phase_names[i] for i in log["phase"] if i >= 0}),
    }
