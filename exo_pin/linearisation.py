"""The plant's small-signal model in left support: the resting state that balances gravity
and the valves' null leakage, and the linearisation of the plant's derivative around it.

The model's floating base is the left sole, locked in left support (LSP), so the
independent states are the six joint angles and rates and the twelve chamber pressures
(:func:`independent_states`). Used by the stance-mode test (the linearised damping ratios
against the nonlinear free response) and ``scripts/c1_derivative_modes.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .exceptions import ParameterError
from .plant import Plant, static_initial_state

__all__ = ["Linearisation", "RestingState", "independent_states", "linearise", "resting_state"]


@dataclass(frozen=True)
class RestingState:
    """A state at rest and the valve command that holds it.

    Attributes:
        state: the plant's state (n,): q at the given configuration, v = 0, the chamber
            pressures of the balance.
        command: the valve command [V] (6,) (the null leakage needs a small opening).
        residual: the largest scaled residual of the balance (joint accelerations x 1e3
            [rad/s^2], pressure rates x 1e-6 [MPa/s]); near 0 when a balance was found.
    """

    state: np.ndarray
    command: np.ndarray
    residual: float


@dataclass(frozen=True)
class Linearisation:
    """``dx/dt ~ A dx + B du`` over the independent states.

    Attributes:
        A: (24, 24). B: (24, 6) [per V]. states: the state indices of the rows and columns (24,).
    """

    A: np.ndarray
    B: np.ndarray
    states: np.ndarray


def independent_states(plant: Plant) -> np.ndarray:
    """The indices (24,) of the six joint angles [rad], their rates [rad/s] and P1, P2 [Pa]
    in the state of a left-support plant (the last six coordinates of q and v are the joints);
    ParameterError for another phase."""
    L = plant.layout
    if plant.phase.name != "LSP":
        raise ParameterError(f"linearisation: expected a plant in left support (LSP), got {plant.phase.name}")
    return np.r_[L.nq - 6 : L.nq, L.nq + L.nv - 6 : L.nq + L.nv, L.P1, L.P2]


def resting_state(plant: Plant, q: np.ndarray) -> RestingState:
    """The chamber pressures and valve openings [V] for which the joints' accelerations and
    the pressure rates vanish at q (nq,), v = 0: least squares on ``plant.derivative`` from
    :func:`~exo_pin.plant.static_initial_state`."""
    x0 = static_initial_state(plant, q)
    L = plant.layout

    def residual(z):
        x = x0.copy()
        x[L.P1], x[L.P2] = z[:6], z[6:12]
        dx = plant.derivative(0.0, x, z[12:])
        return np.concatenate([dx[L.v][3:] * 1e3, dx[L.P1] * 1e-6, dx[L.P2] * 1e-6])

    z0 = np.concatenate([x0[L.P1], x0[L.P2], np.zeros(6)])
    scale = np.concatenate([np.full(12, 1e6), np.full(6, 0.1)])
    sol = least_squares(residual, z0, x_scale=scale, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    x = x0.copy()
    x[L.P1], x[L.P2] = sol.x[:6], sol.x[6:12]
    return RestingState(x, sol.x[12:], float(np.abs(sol.fun).max()))


def linearise(plant: Plant, state: np.ndarray, command: np.ndarray) -> Linearisation:
    """A and B by central differences of ``plant.derivative`` at (state, command): steps
    1e-7 rad and rad/s, 10 Pa, 1e-4 V."""
    idx = independent_states(plant)
    steps = np.concatenate([np.full(12, 1e-7), np.full(12, 10.0)])
    A = np.empty((idx.size, idx.size))
    for k, (i, h) in enumerate(zip(idx, steps, strict=True)):
        xp, xm = state.copy(), state.copy()
        xp[i] += h
        xm[i] -= h
        A[:, k] = (plant.derivative(0.0, xp, command)[idx] - plant.derivative(0.0, xm, command)[idx]) / (
            2 * h
        )
    B = np.empty((idx.size, 6))
    for j in range(6):
        du = np.zeros(6)
        du[j] = 1e-4
        B[:, j] = (
            plant.derivative(0.0, state, command + du)[idx] - plant.derivative(0.0, state, command - du)[idx]
        ) / 2e-4
    return Linearisation(A, B, idx)
