"""Timing helpers for the benchmark suite: median and spread over repeated runs after warm-up.

Speed is reported as ratios against an anchor measured in the same run (the machine is
shared and noisy), never asserted in tests.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Timing:
    """Per-call time [µs]: median, 10th and 90th percentiles, and p99 over the samples."""

    median_us: float
    p10_us: float
    p90_us: float
    p99_us: float
    samples: int

    def __str__(self) -> str:
        return f"{self.median_us:9.2f} µs  [{self.p10_us:.2f} .. {self.p90_us:.2f}]"


def time_call(fn: Callable[[], object], *, repeats: int = 30, number: int = 200, warmup: int = 200) -> Timing:
    """Time ``fn()``: ``repeats`` batches of ``number`` calls, per-call µs statistics over batches."""
    for _ in range(warmup):
        fn()
    per_call = np.empty(repeats)
    for r in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        per_call[r] = (time.perf_counter() - t0) / number * 1e6
    p10, p50, p90, p99 = np.percentile(per_call, [10, 50, 90, 99])
    return Timing(float(p50), float(p10), float(p90), float(p99), repeats)


def time_each(fn: Callable[[], object], *, samples: int = 5000, warmup: int = 200) -> Timing:
    """Time single calls of ``fn()`` (for tail latency, e.g. the controller tick)."""
    for _ in range(warmup):
        fn()
    t = np.empty(samples)
    clock = time.perf_counter_ns
    for i in range(samples):
        t0 = clock()
        fn()
        t[i] = clock() - t0
    t *= 1e-3
    p10, p50, p90, p99 = np.percentile(t, [10, 50, 90, 99])
    return Timing(float(p50), float(p10), float(p90), float(p99), samples)


def time_pair(
    fn, anchor, *, repeats: int = 30, number: int = 200, warmup: int = 200
) -> tuple[Timing, Timing]:
    """Time ``fn`` and its ``anchor`` in interleaved batches, so machine noise hits both alike."""
    for _ in range(warmup):
        fn()
        anchor()
    out = np.empty((2, repeats))
    for r in range(repeats):
        for i, f in enumerate((fn, anchor)):
            t0 = time.perf_counter()
            for _ in range(number):
                f()
            out[i, r] = (time.perf_counter() - t0) / number * 1e6
    stats = []
    for row in out:
        p10, p50, p90, p99 = np.percentile(row, [10, 50, 90, 99])
        stats.append(Timing(float(p50), float(p10), float(p90), float(p99), repeats))
    return stats[0], stats[1]
