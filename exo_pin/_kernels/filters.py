"""Kernels of the differentiators (:mod:`exo_pin.control.differentiator`).

:func:`filter_step` is :meth:`~exo_pin.control.differentiator.StateVariableFilter.update`'s
first-order-hold step (``G @ Z`` written as loops: the same products, summed in another order
than numpy's BLAS, so the two agree to round-off); :func:`filtered_difference` is
:class:`~exo_pin.control.differentiator.FilteredDifference`'s update (the same operations).
"""

from __future__ import annotations

from .jit import kernel

__all__ = ["filter_step", "filtered_difference"]


@kernel
def filter_step(G, Z, x, X):
    """One first-order-hold step of a state-variable filter, in place.

    G (n, n + 2): ``[Phi, B0, B1]``; Z (n + 2, size): [state (n rows); previous input; input];
    x (size,): the new input sample. Writes the new state into X (n, size) and Z.
    """
    order = G.shape[0]
    size = x.shape[0]
    for i in range(size):
        Z[order + 1, i] = x[i]
    for a in range(order):
        for i in range(size):
            acc = 0.0
            for b in range(order + 2):
                acc += G[a, b] * Z[b, i]
            X[a, i] = acc
    for a in range(order):
        for i in range(size):
            Z[a, i] = X[a, i]
    for i in range(size):
        Z[order, i] = Z[order + 1, i]


@kernel
def filtered_difference(v, x_prev, x, a, c):
    """FilteredDifference.update in place: ``v = a v + c (x - x_prev)``, ``x_prev = x``."""
    for i in range(v.shape[0]):
        v[i] = v[i] * a + c * (x[i] - x_prev[i])
        x_prev[i] = x[i]
