"""Differentiators for measured signals.

:class:`FilteredDifference` is the C1 baseline's velocity estimate: a backward difference
passed through a first-order low-pass filter (bandwidth a parameter).
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import positive


class FilteredDifference:
    """Velocity estimate ``v_k = a v_{k-1} + (1 - a) (x_k - x_{k-1}) / dt``, ``a = exp(-w dt)``.

    Args:
        size: number of channels.
        dt: sampling period [s].
        bandwidth: filter corner [rad/s] (default 2 pi 50 Hz).
    """

    def __init__(self, size: int, dt: float, bandwidth: float = 2 * math.pi * 50.0):
        self.dt = positive("dt", dt)
        self.alpha = math.exp(-positive("bandwidth", bandwidth) * self.dt)
        self.x_prev = np.zeros(size)
        self.v = np.zeros(size)

    def reset(self, x0, v0=None) -> None:
        """Start from the value x0 (and rate v0, default zero)."""
        self.x_prev[:] = x0
        self.v[:] = 0.0 if v0 is None else v0

    def update(self, x) -> np.ndarray:
        """Feed the next sample; returns the rate estimate (a view, updated in place)."""
        a = self.alpha
        self.v *= a
        self.v += (1.0 - a) / self.dt * (x - self.x_prev)
        self.x_prev[:] = x
        return self.v
