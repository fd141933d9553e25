"""Differentiators for measured signals.

:class:`FilteredDifference` is the C1 baseline's velocity estimate: a backward difference
passed through a first-order low-pass filter (bandwidth a parameter).
:class:`StateVariableFilter` is the linear differentiator of the high-level controller
(DESIGN.md section 7): a 4th-order state-variable filter that gives the desired motion and
its first three derivatives. :class:`BumplessFilter` is the same filter that takes the jump of
its input at a phase switch out and blends it back in (the walk's).

FARC takes its differentiator as a constructor argument (a factory, see
:data:`DifferentiatorFactory`); what it needs of one is the :class:`Differentiator` protocol.
Its compiled backend also calls ``update_compiled`` (the same step in a compiled kernel),
which both filters here have; a differentiator without it takes FARC's reference backend.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np

from .._kernels.filters import filter_step, filtered_difference
from .._validate import positive
from ..exceptions import ParameterError

__all__ = [
    "BumplessFilter",
    "Derivatives",
    "Differentiator",
    "DifferentiatorFactory",
    "FilteredDifference",
    "StateVariableFilter",
]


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
        if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == self.v.shape and x.ndim == 1:
            filtered_difference(self.v, self.x_prev, x, a, (1.0 - a) / self.dt)  # same operations, compiled
            return self.v
        self.v *= a
        self.v += (1.0 - a) / self.dt * (x - self.x_prev)
        self.x_prev[:] = x
        return self.v


class Derivatives(NamedTuple):
    """Output of :meth:`StateVariableFilter.update`: the filtered signal and its derivatives.

    Each has shape (size,) [signal units times s^-k]; new arrays each update.
    """

    value: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    d3: np.ndarray


class Differentiator(Protocol):
    """What FARC needs of its differentiator (:class:`StateVariableFilter` is one).

    ``reset(x0, d1, d2, d3)`` seeds it; ``update(x) -> Derivatives`` feeds the next sample and
    returns the filtered signal and its first three derivatives; ``phase_switched(name)`` is
    called by the owner when its phase changes (before the next update), so that a
    differentiator may treat a jump of its input there. ``dt`` [s] is its sampling period.
    """

    dt: float

    def reset(self, x0, d1=0.0, d2=0.0, d3=0.0) -> None: ...

    def update(self, x) -> Derivatives: ...

    def phase_switched(self, name: str) -> None: ...


#: Builds a differentiator: ``factory(size, order, bandwidth [rad/s], dt [s])``. The class
#: :class:`StateVariableFilter` itself is one (FARC's default); ``BumplessFilter.factory(blend)``
#: another.
DifferentiatorFactory = Callable[[int, int, float, float], Differentiator]


class StateVariableFilter:
    """Linear differentiator: the state-variable filter ``w^n / (s + w)^n`` (default n = 4).

    The filter's states are the filtered signal y and its first n - 1 derivatives:

        y^(n) = w^n (x - y) - sum_{i=1}^{n-1} C(n, i) w^(n-i) y^(i),

    whose characteristic polynomial is ``(s + w)^n`` (all poles at -w, critically damped): no
    overshoot, a monotone step response, unit DC gain. Compared with Butterworth poles of the
    same bandwidth it lags a little more but never rings, which a trajectory fed to a tracking
    controller should not. For a sinusoid of frequency Omega the output (and every derivative)
    has gain ``(1 + (Omega/w)^2)^(-n/2)`` and lags by ``n atan(Omega/w)`` (group delay n / w
    at low frequency); the first three derivatives are exact derivatives of y.

    Discretisation: exact for a first-order-hold input (the samples joined by straight lines,
    the "triangle hold"), from one matrix exponential at construction. The filter is causal
    (the segment ending at the new sample is integrated) and adds no hold delay, unlike a
    zero-order hold (dt / 2). Per update: one ``(n, n + 2) @ (n + 2, size)`` product.

    Args:
        size: number of channels.
        order: n >= 4 (the first three derivatives are returned).
        bandwidth: w [rad/s] (default 2 pi 20 Hz).
        dt: sampling period [s] (default 1e-4, DESIGN.md section 7).
    """

    def __init__(self, size: int, order: int = 4, bandwidth: float = 2 * math.pi * 20.0, dt: float = 1e-4):
        if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 4:
            raise ParameterError(f"StateVariableFilter: order: expected an integer >= 4, got {order!r}")
        if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 1:
            raise ParameterError(f"StateVariableFilter: size: expected an integer >= 1, got {size!r}")
        self.size, self.order = int(size), int(order)
        self.bandwidth = positive("bandwidth", bandwidth)
        self.dt = positive("dt", dt)
        self.G = _first_order_hold(self.order, self.bandwidth, self.dt)  # [Phi, B0, B1], (n, n + 2)
        n = self.order
        self._Z = np.zeros((n + 2, self.size))  # [state (n rows); previous input; input]

    @property
    def state(self) -> np.ndarray:
        """The filter state [y, y', ..., y^(n-1)], shape (order, size) (a view)."""
        return self._Z[: self.order]

    def reset(self, x0, d1=0.0, d2=0.0, d3=0.0) -> None:
        """Seed the state (bumpless transfer): y = x0, y' = d1, y'' = d2, y''' = d3, higher 0.

        ``x0`` is also taken as the previous input sample. Each argument has shape (size,) or
        is a scalar.
        """
        Z, n = self._Z, self.order
        Z[:] = 0.0
        Z[0], Z[1], Z[2], Z[3] = x0, d1, d2, d3
        Z[n] = x0

    def reset_on_ramp(self, x0, v0) -> None:
        """Seed the state where a ramp input ``x0 + v0 t`` keeps it (bumpless for a signal
        already moving): y = x0 - (n / w) v0 (the filter's steady lag behind a ramp), y' = v0,
        higher derivatives 0, previous input x0. x0, v0: shape (size,)."""
        Z, n = self._Z, self.order
        v0 = np.asarray(v0, dtype=float)
        Z[:] = 0.0
        Z[0] = np.asarray(x0, dtype=float) - (n / self.bandwidth) * v0
        Z[1] = v0
        Z[n] = x0

    def update(self, x) -> Derivatives:
        """Feed the next sample x (size,); returns the filter state at that sample.

        Not checked (hot path); a wrong shape raises numpy's broadcasting error.
        """
        Z, n = self._Z, self.order
        Z[n + 1] = x
        X = self.G @ Z  # exact FOH step from the previous sample to this one
        Z[:n] = X
        Z[n] = Z[n + 1]
        return Derivatives(X[0], X[1], X[2], X[3])

    def update_compiled(self, x: np.ndarray) -> Derivatives:
        """:meth:`update` in a compiled kernel (:func:`exo_pin._kernels.filters.filter_step`):
        the same products summed in another order (agrees to round-off). x: float64 (size,)."""
        X = np.empty((self.order, self.size))
        filter_step(self.G, self._Z, x, X)
        return Derivatives(X[0], X[1], X[2], X[3])

    def kernel_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G (n, n + 2), Z (n + 2, size), X (n, size)): :func:`~exo_pin._kernels.filters.filter_step`'s
        arrays, Z the filter's state (updated in place by the compiled loop), X a buffer that
        receives the filter state at each sample."""
        return self.G, self._Z, np.zeros((self.order, self.size))

    @property
    def previous_input(self) -> np.ndarray:
        """The last input sample fed (size,) (a view)."""
        return self._Z[self.order]

    def phase_switched(self, name: str) -> None:
        """Nothing: this filter's input may jump at a phase switch (see :class:`BumplessFilter`)."""


class BumplessFilter(StateVariableFilter):
    """A :class:`StateVariableFilter` that does not step its output at a phase switch.

    On the first update after :meth:`phase_switched`, the jump of the input
    ``Delta = x - x_prev - dt y'`` is taken out and blended back in over ``blend_time``: the
    filter is fed ``x - Delta (1 - s(tau / blend_time))`` with s the quintic smoothstep, so the
    output stays continuous and its derivatives stay of order ``|Delta| / blend_time^k``
    instead of ``|Delta| w^k``. Several blends may overlap (phase switches closer than
    ``blend_time``).

    Args:
        size, order, bandwidth, dt: as :class:`StateVariableFilter`.
        blend_time: [s], > 0 (default 0.1).

    Attributes:
        jumps: (phase name, max |Delta| [rad or m]) per phase switch.
    """

    def __init__(
        self,
        size: int,
        order: int = 4,
        bandwidth: float = 2 * math.pi * 20.0,
        dt: float = 1e-4,
        *,
        blend_time: float = 0.1,
    ):
        super().__init__(size, order, bandwidth, dt)
        self.blend_time = positive("blend_time", blend_time)
        self._offsets: list[list] = []  # [Delta (size,), elapsed time [s]]
        self._switched: str | None = None
        self.jumps: list[tuple[str, float]] = []

    @classmethod
    def factory(cls, blend_time: float = 0.1) -> DifferentiatorFactory:
        """A :data:`DifferentiatorFactory` making bumpless filters with this blend time [s]."""
        positive("blend_time", blend_time)

        def make(size: int, order: int, bandwidth: float, dt: float) -> BumplessFilter:
            return cls(size, order, bandwidth, dt, blend_time=blend_time)

        return make

    def reset(self, x0, d1=0.0, d2=0.0, d3=0.0) -> None:
        self._offsets = []
        self._switched = None
        super().reset(x0, d1, d2, d3)

    def phase_switched(self, name: str) -> None:
        """Treat the next input's jump (the owner entered phase ``name``)."""
        self._switched = name

    def update(self, x) -> Derivatives:
        return super().update(self._shaped(x))

    def update_compiled(self, x: np.ndarray) -> Derivatives:
        return super().update_compiled(self._shaped(x))

    def _shaped(self, x):
        """The input with the blended jumps taken out (and a new jump recorded)."""
        if self._switched is not None:
            previous = self.previous_input + self._offset()  # the raw input of the last sample
            jump = x - previous - self.dt * self.state[1]
            self._offsets.append([jump.copy(), 0.0])
            self.jumps.append((self._switched, float(np.abs(jump).max())))
            self._switched = None
        for item in self._offsets:
            item[1] += self.dt
        self._offsets = [item for item in self._offsets if item[1] < self.blend_time]
        return x - self._offset()

    def _offset(self):
        total = 0.0
        for jump, elapsed in self._offsets:
            u = min(elapsed / self.blend_time, 1.0)
            total = total + jump * (1.0 - u * u * u * (u * (6.0 * u - 15.0) + 10.0))
        return total


def _first_order_hold(n: int, w: float, dt: float) -> np.ndarray:
    """``[Phi, B0, B1]`` (n, n + 2) with ``z_{k+1} = Phi z_k + B0 x_k + B1 x_{k+1}``.

    Exact for x linear between samples: expm of the (n + 2) augmented generator
    ``[[A dt, B dt, 0], [0, 0, 1], [0, 0, 0]]`` (states z, x, and the step x_{k+1} - x_k).
    Computed on the scaled states y^(i) / w^i (entries of order w dt) and scaled back.
    """
    from scipy.linalg import expm

    A = np.zeros((n, n))
    A[np.arange(n - 1), np.arange(1, n)] = 1.0
    A[n - 1] = [-math.comb(n, i) for i in range(n)]  # (s + 1)^n in the scaled states
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A * (w * dt)
    M[n - 1, n] = w * dt
    M[n, n + 1] = 1.0
    E = expm(M)
    Phi, G1, G2 = E[:n, :n], E[:n, n], E[:n, n + 1]
    scale = w ** np.arange(n)  # z_i = w^i zeta_i
    out = np.empty((n, n + 2))
    out[:, :n] = Phi * scale[:, None] / scale[None, :]
    out[:, n] = (G1 - G2) * scale
    out[:, n + 1] = G2 * scale
    return out
