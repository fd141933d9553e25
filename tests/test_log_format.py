"""The walk's compact log (exo_pin.log_format, issue 15: <= 10 MB per simulated minute at
1 kHz): the round trip keeps every signal's name, order and shape, ``t`` and the integer and
boolean signals exactly, the float signals to the documented relative 7.7e-6, and a walk's
log.npz stays under the bound; a plain (``exo-pin run``) log is unchanged."""

from __future__ import annotations

import json

import numpy as np
import pytest

from exo_pin import log_format
from exo_pin.results import SimulationLog
from exo_pin.walk import WalkParameters, run_walk

REL = 2.0 ** -(log_format.MANTISSA_BITS + 1) + 2.0**-24  # float64 -> float32 -> 16 bits: <= 7.7e-6
TINY = float(np.finfo(np.float32).tiny)  # below it float32 loses relative precision


def _log(n: int, rng: np.random.Generator) -> SimulationLog:
    t = np.arange(n) * 1e-3
    walk = np.cumsum(np.cumsum(rng.normal(size=(n, 9)), axis=0), axis=0) * 1e-6  # smooth, like a state
    q = walk + np.linspace(0.0, 35.0, n)[:, None] * (np.arange(9) == 0)  # the pelvis walks 35 m
    v = rng.normal(size=(n, 9)) * 10.0 ** rng.integers(-8, 3, size=(n, 9))  # many magnitudes
    tau = rng.normal(size=(n, 6)) * 50.0
    x_h = rng.normal(size=(n, 9))
    x_h[: n // 3] = np.nan  # no human yet
    signals = {
        "t": t,
        "q": q,
        "v": v,
        "tau": tau,
        "x_h": x_h,
        "P1": 7e6 * rng.random((n, 6)),
        "phase": rng.integers(-1, 7, size=n).astype(np.int8),
        "contact_state": rng.integers(0, 3, size=(n, 4)).astype(float),
        "normal_ok": rng.random(n) > 0.5,
        "constraint_residual": np.abs(rng.normal(size=n)) * 1e-12,
        "joint_power": tau * v[:, 3:],
    }
    return SimulationLog(signals, ("LSP", "DSP"), n, {"walk": {"steps": 1}})


def _assert_close_to_the_documented_precision(name, got, want, rel=REL):
    fin = np.isfinite(want)
    assert np.array_equal(np.isfinite(got), fin), name
    assert np.array_equal(np.isnan(got), np.isnan(want)), name
    inf = ~fin & ~np.isnan(want)
    assert np.array_equal(got[inf], want[inf]), name
    err = np.abs(got[fin].astype(np.float64) - want[fin])
    bound = np.maximum(rel * np.abs(want[fin]), TINY)
    assert (err <= bound).all(), (name, float((err / bound).max()))


def test_compact_round_trip_keeps_names_shapes_and_the_documented_dtypes(tmp_path, rng):
    log = _log(2000, rng)
    log.save_npz(tmp_path / "log.npz", compact=True)
    back = SimulationLog.load_npz(tmp_path / "log.npz")
    assert back.names == log.names and back.n == log.n
    assert back.phase_names == log.phase_names and back.meta == log.meta
    dtypes = {name: back[name].dtype for name in back.names}
    assert dtypes == {
        "t": np.float64,
        "q": np.float32,
        "v": np.float32,
        "tau": np.float32,
        "x_h": np.float32,
        "P1": np.float32,
        "phase": np.int8,
        "contact_state": np.int8,
        "normal_ok": np.bool_,
        "constraint_residual": np.float32,
        "joint_power": np.float32,
    }
    for name in log.names:
        assert back[name].shape == log[name].shape, name
    for name in ("t", "phase", "contact_state", "normal_ok"):
        assert np.array_equal(back[name], log[name]), name
    for name in ("q", "v", "tau", "x_h", "P1", "constraint_residual"):
        _assert_close_to_the_documented_precision(name, back[name], log[name])
    # joint_power is not stored: recomputed from the stored tau and v (two roundings)
    with np.load(tmp_path / "log.npz") as z:
        assert not [k for k in z.files if k.startswith("joint_power")]
    assert np.array_equal(back["joint_power"], back["tau"] * back["v"][:, 3:])
    _assert_close_to_the_documented_precision(
        "joint_power", back["joint_power"], log["joint_power"], 2.5 * REL
    )


def test_the_codec_is_lossless_on_float32_and_rounds_to_nearest(rng):
    bits = rng.integers(0, 2**32, size=(500, 3), dtype=np.uint64).astype(np.uint32)
    bits[:5] = np.array([0x7FC00000, 0xFF800000, 0x7F800000, 0x80000000, 0x00000001], np.uint32)[:, None]
    raw = bits.view(np.float32)
    entries = log_format.encode({"t": np.arange(500.0), "x": raw}, bits=23)
    back = log_format.decode(entries)
    assert np.array_equal(back["x"].view(np.uint32), bits), "every float32 bit pattern comes back"
    x = rng.normal(size=10_000) * 10.0 ** rng.integers(-30, 30, size=10_000)
    r = log_format.round_mantissa(x, 16).astype(np.float64)
    assert (np.abs(r - x) <= REL * np.abs(x) * (1 + 1e-6) + np.abs(x - x.astype(np.float32))).all()
    assert np.all(r.astype(np.float32).view(np.uint32) & 0x7F == 0), "the low 7 mantissa bits are zero"


@pytest.mark.parametrize("n", [0, 1, 2])
def test_short_logs_round_trip(tmp_path, rng, n):
    log = _log(n, rng)
    log.save_npz(tmp_path / "log.npz", compact=True)
    back = SimulationLog.load_npz(tmp_path / "log.npz")
    assert back.names == log.names and back.n == n
    for name in log.names:
        assert back[name].shape == log[name].shape, name


def test_a_signal_that_does_not_fit_its_compact_type_is_stored_as_a_float(tmp_path, rng):
    log = _log(50, rng)
    log.signals["contact_state"][3, 1] = 0.5  # not a small integer
    log.signals["joint_power"][7, 2] += 1.0  # not tau * v[:, 3:]
    log.save_npz(tmp_path / "log.npz", compact=True)
    back = SimulationLog.load_npz(tmp_path / "log.npz")
    assert back["contact_state"].dtype == np.float32 and back["contact_state"][3, 1] == 0.5
    _assert_close_to_the_documented_precision("joint_power", back["joint_power"], log["joint_power"])


def test_a_plain_log_is_written_as_before(tmp_path, rng):
    """``exo-pin run`` and ``reproduce`` logs (compact=False): every signal as it is, float64."""
    log = _log(300, rng)
    log.save_npz(tmp_path / "log.npz")
    with np.load(tmp_path / "log.npz") as z:
        assert set(z.files) == set(log.names) | {"phase_names", "meta_json"}
        for name in log.names:
            assert z[name].dtype == log[name].dtype and np.array_equal(z[name], log[name], equal_nan=True)
    back = SimulationLog.load_npz(tmp_path / "log.npz")
    assert back.names == log.names


def test_an_unknown_format_version_is_refused(rng):
    entries = log_format.encode(dict(_log(10, rng).signals))
    doc = json.loads(str(entries[log_format.FORMAT_KEY]))
    doc["version"] = 99
    entries[log_format.FORMAT_KEY] = np.array(json.dumps(doc))
    with pytest.raises(ValueError, match="log format version 99"):
        log_format.decode(entries)


@pytest.fixture(scope="module")
def default_walk(tmp_path_factory):
    out = tmp_path_factory.mktemp("walk_log")
    return run_walk(WalkParameters().with_steps(2), out_dir=out, progress=False), out


@pytest.mark.slow
def test_the_default_walks_log_is_at_most_10_MB_per_simulated_minute(default_walk, tmp_path):
    """Issue 15: at the default 1 kHz, log.npz <= 10 MB per simulated minute (as float64 it
    is ~52 MB); loaded back it has the in-memory log's signals, shapes and precision."""
    result, out = default_walk
    log = result.log
    assert result.error is None and log.n > 1000
    period = float(log["t"][1] - log["t"][0])
    assert period == pytest.approx(1e-3, rel=1e-9)
    minutes = log.n * period / 60.0
    size = (out / "log.npz").stat().st_size
    assert size / minutes <= 10e6, f"{size / minutes / 1e6:.1f} MB per simulated minute"
    log.save_npz(tmp_path / "plain.npz")
    assert (tmp_path / "plain.npz").stat().st_size > 4 * size, "the compact form is the gain"
    back = SimulationLog.load_npz(out / "log.npz")
    assert back.names == log.names and back.n == log.n and back.phase_names == log.phase_names
    for name in log.names:
        assert back[name].shape == log[name].shape, name
        if name in ("t", "phase", "contact_state") or log[name].dtype.kind != "f":
            assert np.array_equal(back[name], log[name]), name
        elif name == "joint_power":
            _assert_close_to_the_documented_precision(name, back[name], log[name], 2.5 * REL)
        else:
            _assert_close_to_the_documented_precision(name, back[name], log[name])
    assert back["contact_state"].dtype == np.int8 and back["q"].dtype == np.float32
