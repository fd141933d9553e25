"""Projection-type parameter adaptation (paper Eq. 36 ``Proj``, Eq. 44).

The adaptive robust controllers update each estimate by ``theta' = Proj(Gamma tau)``, where

    Proj_i(r_i) = 0    if theta_i = theta_max,i and r_i > 0,
                  0    if theta_i = theta_min,i and r_i < 0,
                  r_i  otherwise,                                                  (Eq. 36)

so that an estimate never leaves its known bounds (the premise of the ARC stability proofs).
:func:`project_rate` is that map; :class:`ProjectedEstimate` integrates it at the sampling
period with forward Euler and clips into ``[lower, upper]`` after each step: in discrete time a
step from the interior can overshoot a bound, the clip restores the guarantee
``lower <= theta <= upper`` at every sample (the "at the bound" test uses ``>=``/``<=`` for the
same reason).
"""

from __future__ import annotations

import numpy as np

from ..exceptions import ParameterError, ShapeError

__all__ = ["ProjectedEstimate", "project_rate"]


def project_rate(theta, rate, lower, upper) -> np.ndarray:
    """The projected rate ``Proj(rate)`` of Eq. 36, shape of ``theta``.

    Zero in a component whose estimate is at (or beyond) its upper bound with a positive rate,
    or at (or beyond) its lower bound with a negative rate; the rate itself otherwise.

    Args:
        theta: current estimates, shape (n,).
        rate: unprojected rate (e.g. ``Gamma Y^T z``), shape (n,) [units of theta per s].
        lower, upper: bounds, shape (n,) or scalars (``-inf``/``inf`` for unbounded).
    Returns:
        a new array, shape (n,).
    """
    theta = np.asarray(theta, dtype=float)
    rate = np.asarray(rate, dtype=float)
    outward = ((theta >= upper) & (rate > 0.0)) | ((theta <= lower) & (rate < 0.0))
    return np.where(outward, 0.0, rate)


class ProjectedEstimate:
    """Bounded parameter estimate ``theta`` with ``theta' = Proj(gains * term)`` (Eqs. 36, 44).

    Args:
        initial: initial estimate theta(0), shape (n,).
        lower, upper: bounds theta_min, theta_max, shape (n,) or scalars;
            ``lower <= initial <= upper`` (``-inf``/``inf`` allowed).
        gains: adaptation rates Gamma (diagonal), shape (n,) or a scalar, >= 0
            (0 freezes a component).

    Attributes:
        theta: the estimate, shape (n,); updated in place (``value`` is the same array).
        lower, upper: the bounds, shape (n,).
        gains: the adaptation rates, shape (n,); may be reassigned (e.g. on a phase switch).

    Raises:
        ParameterError: a bound is crossed by ``initial``, ``lower > upper``, a gain is negative
            or not finite, or a value is NaN.
        ShapeError: the arrays do not broadcast to ``initial``'s shape.
    """

    def __init__(self, initial, lower, upper, gains):
        theta = np.array(initial, dtype=float, ndmin=1)
        if theta.ndim != 1:
            raise ShapeError(f"ProjectedEstimate: initial: expected shape (n,), got {theta.shape}")
        n = theta.shape[0]
        self.lower = _broadcast("lower", lower, n)
        self.upper = _broadcast("upper", upper, n)
        self.gains = _broadcast("gains", gains, n)
        if np.isnan(theta).any() or np.isnan(self.lower).any() or np.isnan(self.upper).any():
            raise ParameterError(
                f"ProjectedEstimate: expected no NaN, got initial {theta.tolist()}, "
                f"lower {self.lower.tolist()}, upper {self.upper.tolist()}"
            )
        bad = np.flatnonzero(self.lower > self.upper)
        if bad.size:
            i = int(bad[0])
            raise ParameterError(
                f"ProjectedEstimate: lower[{i}] = {self.lower[i]:.6g} > upper[{i}] = {self.upper[i]:.6g}"
            )
        bad = np.flatnonzero((theta < self.lower) | (theta > self.upper) | ~np.isfinite(theta))
        if bad.size:
            i = int(bad[0])
            raise ParameterError(
                f"ProjectedEstimate: initial[{i}] = {theta[i]:.6g} outside "
                f"[{self.lower[i]:.6g}, {self.upper[i]:.6g}]"
            )
        bad = np.flatnonzero(~(np.isfinite(self.gains) & (self.gains >= 0.0)))
        if bad.size:
            i = int(bad[0])
            raise ParameterError(
                f"ProjectedEstimate: gains[{i}]: expected a finite rate >= 0, got {float(self.gains[i])!r}"
            )
        self.theta = theta
        self._rate = np.empty(n)

    @property
    def value(self) -> np.ndarray:
        """The estimate theta, shape (n,) (the live array: copy it to keep a snapshot)."""
        return self.theta

    def update(self, regressor_term, dt: float) -> np.ndarray:
        """One step ``theta += dt Proj(gains * regressor_term)``, then clip into the bounds.

        Args:
            regressor_term: the adaptation function, e.g. ``-Y^T z1`` (Eq. 36) or
                ``phi3 z3 + phi4 z4`` (Eq. 44), shape (n,) or a scalar.
            dt: step [s], > 0.
        Returns:
            theta (the live array).
        """
        r, theta = self._rate, self.theta
        np.multiply(self.gains, regressor_term, out=r)
        r *= dt
        # theta += dt Proj(r) (Eq. 36), then the clip. This equals clip(theta + dt r): where
        # Proj zeroes r_i, theta_i is at or past the bound r_i points to, and both forms end on
        # that bound. Computed that way (cheaper); a test holds it to the explicit form.
        theta += r
        np.maximum(theta, self.lower, out=theta)
        np.minimum(theta, self.upper, out=theta)  # discrete-time guarantee
        return theta

    def reset(self, value) -> None:
        """Set the estimate (clipped into the bounds), e.g. on a phase switch."""
        v = _broadcast("value", value, self.theta.shape[0])
        if np.isnan(v).any():
            raise ParameterError(f"ProjectedEstimate.reset: expected no NaN, got {v.tolist()}")
        np.clip(v, self.lower, self.upper, out=self.theta)

    def __repr__(self) -> str:
        return f"ProjectedEstimate(n={self.theta.shape[0]}, theta={np.round(self.theta, 6).tolist()})"


def _broadcast(name: str, value, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    try:
        return np.array(np.broadcast_to(arr, (n,)))
    except ValueError:
        raise ShapeError(
            f"ProjectedEstimate: {name}: expected shape ({n},) or a scalar, got {arr.shape}"
        ) from None
