"""A scratch arena for the controller tick's temporaries: no heap allocation per tick.

The built-in controllers' kernels (C2's tick and the reduced model it builds, FARC's update)
need about eighty small temporary arrays per sample, which ``np.empty`` would take from the
heap (a ``malloc`` and a ``free`` each, every tick). Their ``*_ws`` forms take them from an
arena instead: one preallocated float64 buffer ``ws`` and a cursor ``pos`` (int64 (1,));
:func:`take` hands out the next ``n`` entries as a view and advances the cursor. The caller
of a sample resets the cursor (:func:`reset`) and every temporary of that sample lives until
the next reset, so a view returned by a callee stays valid in its caller. The arithmetic is
the same as with ``np.empty``: the tick's results are the same bits. (The tick's time
measured the same within the noise: glibc's allocator is fast; benchmarks/README.md, "What
would come next".)

An arena too small for a sample raises ``MemoryError`` (never a write past its end).
:func:`make_arena` (Python) and :func:`arena` (a kernel) make one; :func:`tick_arena_size`
entries hold any sample of C2 or FARC on a model with nv coordinates and nj joints, with a
margin (measured for the packaged model, nv = 9: C2's tick takes 1 227 entries in LSP and
1 229 in DSP, FARC's update 143-146, of 6 860; tests/test_scratch.py).
"""

from __future__ import annotations

import numpy as np

from .jit import kernel

__all__ = ["arena", "make_arena", "reset", "take", "take2", "take2_zeros", "take_zeros", "tick_arena_size"]


def tick_arena_size(nv: int, nj: int) -> int:
    """Entries (float64) of an arena that holds one sample of C2's tick or FARC's update on a
    model with nv coordinates and nj joints: twice the largest count their ``*_ws`` kernels
    can take (the nine frames' Jacobians, the reduced model with k, m <= nv, the observer,
    the allocation)."""
    return 2 * (30 * nv * nv + 60 * nv + 6 * nj + 400)


def make_arena(size: int) -> tuple[np.ndarray, np.ndarray]:
    """A fresh arena from Python: (ws (size,) float64, pos (1,) int64 at 0), for a controller
    that reuses it every sample (size: :func:`tick_arena_size`)."""
    return np.zeros(int(size)), np.zeros(1, dtype=np.int64)


@kernel
def arena(size):
    """:func:`make_arena` in a kernel. A kernel that Python calls makes its own for its
    ``*_ws`` form: its results are views into it, which keep it alive."""
    return np.zeros(size), np.zeros(1, dtype=np.int64)


@kernel
def reset(pos):
    """Start a sample: the cursor back to the arena's start."""
    pos[0] = 0


@kernel
def take(ws, pos, n):
    """The next n (>= 0) entries of the arena ws as a view (n,), contents undefined."""
    start = pos[0]
    end = start + n
    if n < 0 or end > ws.shape[0]:
        raise MemoryError("exo_pin scratch arena too small for this sample")
    pos[0] = end
    return ws[start:end]


@kernel
def take2(ws, pos, rows, cols):
    """The next rows * cols entries as a C-contiguous view (rows, cols), contents undefined."""
    return take(ws, pos, rows * cols).reshape((rows, cols))


@kernel
def take_zeros(ws, pos, n):
    """:func:`take` filled with zeros (``np.zeros(n)``)."""
    a = take(ws, pos, n)
    for i in range(n):
        a[i] = 0.0
    return a


@kernel
def take2_zeros(ws, pos, rows, cols):
    """:func:`take2` filled with zeros (``np.zeros((rows, cols))``)."""
    a = take_zeros(ws, pos, rows * cols)
    return a.reshape((rows, cols))
