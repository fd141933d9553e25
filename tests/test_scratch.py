"""The controllers' scratch arena (exo_pin._kernels.scratch): its views, its bound, and that the
compiled loop's controller tick takes its temporaries from it instead of the heap."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from exo_pin._kernels import scratch

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@njit(cache=False)
def _carve(ws, pos):
    """Three takes and a reset, as a kernel makes them: (a (3,), B (2, 4), z (5,), Z (2, 2),
    the cursor after them, the first take after a reset)."""
    a = scratch.take(ws, pos, 3)
    B = scratch.take2(ws, pos, 2, 4)
    z = scratch.take_zeros(ws, pos, 5)
    Z = scratch.take2_zeros(ws, pos, 2, 2)
    for i in range(3):
        a[i] = 1.0 + i
    for i in range(2):
        for j in range(4):
            B[i, j] = 10.0 + 4 * i + j
    end = pos[0]
    scratch.reset(pos)
    again = scratch.take(ws, pos, 2)
    return a, B, z, Z, end, again


@njit(cache=False)
def _overflow(ws, pos, n):
    scratch.take(ws, pos, n)
    return scratch.take(ws, pos, n)


def test_arena_hands_out_disjoint_views_and_refuses_to_overflow():
    """Each take is the next block of the arena, as a C-contiguous view of the asked shape;
    the zeroed takes are zero over stale contents; reset starts again at the arena's start;
    a take past the end raises MemoryError and moves nothing."""
    ws, pos = scratch.make_arena(32)
    ws[:] = 7.0  # stale contents from an earlier sample
    a, B, z, Z, end, again = _carve(ws, pos)
    assert end == 3 + 8 + 5 + 4, f"cursor after the takes: {end}"
    assert a.shape == (3,) and B.shape == (2, 4) and z.shape == (5,) and Z.shape == (2, 2)
    assert B.flags.c_contiguous and Z.flags.c_contiguous
    np.testing.assert_array_equal(ws[:3], [1.0, 2.0, 3.0])  # a is ws[0:3]
    np.testing.assert_array_equal(ws[3:11], np.arange(10.0, 18.0))  # B is ws[3:11], row-major
    np.testing.assert_array_equal(ws[11:20], 0.0)  # z, Z zeroed
    np.testing.assert_array_equal(ws[20:], 7.0)  # nothing past the cursor touched
    assert np.shares_memory(again, ws) and again.ctypes.data == ws.ctypes.data, "reset: not the start"
    assert pos[0] == 2
    ws2, pos2 = scratch.arena(16)  # the kernel form makes the same arena
    assert ws2.shape == (16,) and ws2.dtype == np.float64 and pos2.dtype == np.int64 and pos2[0] == 0
    ws3, pos3 = scratch.make_arena(10)
    with pytest.raises(MemoryError, match="scratch arena too small"):
        _overflow(ws3, pos3, 6)
    assert pos3[0] == 6, "the failed take moved the cursor"


# Run in a fresh process: numba counts its heap allocations only when NUMBA_NRT_STATS is set
# before its runtime starts.
_COUNT = """
import json, sys
from pathlib import Path
from numba.core.runtime import rtsys
from exo_pin import sim
from exo_pin.hydraulics import HydraulicParameters
from exo_pin.scenarios import build_run, load_scenario
sc = load_scenario(Path(sys.argv[1]))
out = {}
for duration in (0.01, 0.03):
    s = build_run(sc.with_times(duration), "FARC+C2", hydraulics=HydraulicParameters.from_toml(), progress=False)
    before = rtsys.get_allocation_stats().alloc
    sim.simulate(s.plant, s.controller, s.x0, s.options, controller_exo=s.controller_exo)
    out[str(duration)] = [rtsys.get_allocation_stats().alloc - before, s.options.n_steps]
c2 = s.controller.low._tick[0][-2:]
farc = s.controller.high._arena
out["arenas"] = {"C2": [int(c2[1][0]), c2[0].size], "FARC": [int(farc[1][0]), farc[0].size]}
print(json.dumps(out))
"""


@pytest.mark.parametrize("phase", ["LSP", "DSP"])
def test_compiled_loop_tick_allocates_nothing_per_step(phase):
    """The compiled FARC+C2 loop: heap allocations per step (numba's NRT statistics, the
    difference between a 0.03 s and a 0.01 s run) at most 5.5 (measured 5.1: the plant step's
    four small work arrays, C2's index rows, a log row every ten steps; 72 in LSP and 89 in
    DSP when the tick's temporaries came from the heap), and each controller's arena holds
    its sample with the documented margin (no more than half of tick_arena_size taken)."""
    env = {**os.environ, "NUMBA_NRT_STATS": "1", "EXO_PIN_PRECOMPILE": "0"}
    run = subprocess.run(
        [sys.executable, "-c", _COUNT, str(SCENARIOS / f"set2_{phase.lower()}.toml")],
        capture_output=True, text=True, env=env, timeout=600, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    (a1, n1), (a3, n3) = out["0.01"], out["0.03"]
    per_step = (a3 - a1) / (n3 - n1)
    assert per_step <= 5.5, (
        f"{phase}: {per_step:.2f} heap allocations per compiled-loop step (expected <= 5.5)"
    )
    for name, (taken, size) in out["arenas"].items():
        assert 0 < taken <= size // 2, f"{name}: the arena's last sample took {taken} of {size}"
