"""Timing helpers for the benchmark suite: median and spread over repeated runs after warm-up.

Speed is reported as ratios against an anchor measured in the same run (the machine is
shared and noisy), never asserted in tests.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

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

    def spread(self) -> dict:
        """The figures as plain data [µs], for JSON."""
        return {
            "median_us": self.median_us,
            "p10_us": self.p10_us,
            "p90_us": self.p90_us,
            "p99_us": self.p99_us,
            "samples": self.samples,
        }


def summarize(samples_us) -> Timing:
    """Median, p10, p90 and p99 of per-call times [µs] (one sample per batch or per call)."""
    samples = np.asarray(samples_us, dtype=float)
    p10, p50, p90, p99 = np.percentile(samples, [10, 50, 90, 99])
    return Timing(float(p50), float(p10), float(p90), float(p99), int(samples.size))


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
    return summarize(per_call)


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
    return summarize(t)


class PairTiming(NamedTuple):
    """A figure and its anchor timed in interleaved batches, and their ratio.

    ``ratio`` is the median over batches of (figure's batch / the anchor's batch right after
    it), with its 10th and 90th percentiles: a burst of machine noise that slows both
    members of a pair cancels out, where the ratio of the two medians would keep it.
    """

    fn: Timing
    anchor: Timing
    ratio: float
    ratio_p10: float
    ratio_p90: float

    def ratio_str(self) -> str:
        return f"{self.ratio:6.2f}x [{self.ratio_p10:.2f} .. {self.ratio_p90:.2f}]"

    def spread(self) -> dict:
        return {"ratio": self.ratio, "ratio_p10": self.ratio_p10, "ratio_p90": self.ratio_p90}


def time_pair_ratio(fn, anchor, *, repeats: int = 30, number: int = 200, warmup: int = 200) -> PairTiming:
    """Time ``fn`` and its ``anchor`` in interleaved batches (``repeats`` batches of ``number``
    calls each, after ``warmup`` calls of each), so machine noise hits both alike."""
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
    p10, p50, p90 = np.percentile(out[0] / out[1], [10, 50, 90])
    return PairTiming(summarize(out[0]), summarize(out[1]), float(p50), float(p10), float(p90))


def time_pair(
    fn, anchor, *, repeats: int = 30, number: int = 200, warmup: int = 200
) -> tuple[Timing, Timing]:
    """Time ``fn`` and its ``anchor`` in interleaved batches, so machine noise hits both alike
    (:func:`time_pair_ratio` without the ratio)."""
    pair = time_pair_ratio(fn, anchor, repeats=repeats, number=number, warmup=warmup)
    return pair.fn, pair.anchor
