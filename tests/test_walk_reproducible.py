"""The unilateral walk is reproducible bit for bit: two fresh processes write the same log.

Before the QP polish (exo_pin.control.qp_polish) they did not: ProxQP's answers differed in
their last bits between processes, from the first balancing QP on, and the walk's metrics
differed in 65 of 245 numbers after 2 steps (docs/walk.md, "Reproducibility")."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from exo_pin import log_format


@pytest.mark.slow
def test_two_fresh_processes_walk_the_same_bits(tmp_path):
    """`exo-pin walk --steps 1` (the defaults: unilateral contact, the 75 kg wearer) in two
    fresh interpreters, run side by side: every logged array is equal to the bit."""
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "exo_pin.cli",
                "walk",
                "--steps",
                "1",
                "--no-progress",
                "--out",
                str(tmp_path / k),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in ("a", "b")
    ]
    for p in procs:
        _out, err = p.communicate(timeout=600)
        assert p.returncode == 0, f"exo-pin walk failed (exit {p.returncode}): {err[-2000:]}"
    a, b = (log_format.decode(dict(np.load(tmp_path / k / "log.npz"))) for k in ("a", "b"))
    assert sorted(a) == sorted(b)
    differing = [k for k in a if not np.array_equal(a[k], b[k])]
    assert not differing, f"the two walks' logs differ in {differing}"
    assert a["t"].size > 500 and a["t"][-1] > 0.5, f"the walk logged only {a['t'].size} samples"
