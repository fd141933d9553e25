"""scripts/walk_trace.py: C2's Eq. 39 terms and the allocation's rows over a window of a walk."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

from exo_pin.control.arc import AdaptiveRobustLowLevel
from exo_pin.control.contact_allocation import ContactAwareAllocator

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = str(ROOT / "scripts" / "walk_trace.py")


def _main():
    return runpy.run_path(SCRIPT, run_name="not_main")["main"]


@pytest.mark.slow
def test_the_trace_adds_up_to_c2s_own_virtual_torque(tmp_path, capsys):
    before = (AdaptiveRobustLowLevel.__init__, ContactAwareAllocator.__call__)
    out = tmp_path / "trace.npz"
    assert _main()(["--steps", "1", "--window", "0.20:0.45", "--trace", str(out), "--after", "2"]) == 0
    # the wrappers are gone again: the next controller is compiled and untraced
    assert (AdaptiveRobustLowLevel.__init__, ContactAwareAllocator.__call__) == before
    tr = np.load(out)
    t = tr["t"]
    assert t[0] >= 0.20 and t[-1] <= 0.45 and len(t) == pytest.approx(2500, abs=2), (t[0], t[-1], len(t))
    k = (tr["independent"] >= 0).sum(axis=1)
    assert set(k.tolist()) >= {3, 4, 6}, "DSP, LTO and RSP are inside the window"
    norm = np.array([np.linalg.norm(row[:n]) for row, n in zip(tr["tau_d"], k, strict=True)])
    # Eq. 39's terms, recomputed from C2's state, add up to the |tau_d| C2 itself computed
    np.testing.assert_allclose(norm, tr["tau_d_norm"], rtol=1e-9, atol=1e-9)
    for name in ("inertia", "gravity", "a_desired"):
        assert np.isfinite(tr[name][k == 4, :4]).all() and np.isnan(tr[name][k == 4, 4:]).all(), name
    labels = {lab for lab in tr["row_label"].ravel() if lab}
    assert labels and not any(lab.startswith("row ") for lab in labels), sorted(labels)
    assert {"l_toe normal <= unloading ramp", "r_sole toe share >= 5"} <= labels, sorted(labels)
    # a lower-bound row's predicted force is finite, an upper (ramp) row's is not given
    lower = np.char.find(tr["row_label"].astype(str), ">=") >= 0
    assert np.isfinite(tr["row_value"][lower]).all() and np.isnan(tr["row_value"][~lower]).all()
    printed = capsys.readouterr().out
    assert "--- DSP[l_heel] -> LTO at t = 0.2" in printed and "binding:" in printed, printed[:2000]


def test_a_bad_window_is_a_one_line_error(capsys):
    for window in ("0.3", "0.5:0.2", "a:b"):
        with pytest.raises(SystemExit) as err:
            _main()(["--steps", "1", "--window", window])
        assert err.value.code == 2
        message = capsys.readouterr().err.strip().splitlines()[-1]
        assert "--window" in message and window in message, message
