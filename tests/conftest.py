"""Shared fixtures: the packaged model, a seeded generator, random admissible states."""

from __future__ import annotations

import numpy as np
import pytest

import exo_pin


@pytest.fixture(scope="session")
def exo() -> exo_pin.ExoModel:
    return exo_pin.ExoModel.from_urdf()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def random_joints(exo: exo_pin.ExoModel, rng: np.random.Generator, margin: float = 0.1) -> np.ndarray:
    """Six joint angles [rad] drawn uniformly inside the joint limits (minus ``margin``)."""
    return rng.uniform(exo.lower_limits + margin, exo.upper_limits - margin)


def random_state(exo: exo_pin.ExoModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random configuration (base pose and joints within limits) and velocity, shapes (9,)."""
    q = exo.configuration(random_joints(exo, rng), base=rng.uniform([-0.5, -0.2, -0.5], [0.5, 0.2, 0.5]))
    v = rng.uniform(-1.0, 1.0, 9)
    return q, v
