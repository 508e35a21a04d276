"""Shared fixtures. Importing gdmp_jax first sets the XLA flags and enables float64."""

import numpy as np
import pytest

import gdmp_jax  # noqa: F401


@pytest.fixture(scope="session")
def insertion_demo():
    return gdmp_jax.make_demo("insertion", seed=0)


@pytest.fixture(scope="session")
def insertion_model(insertion_demo):
    from gdmp_jax.io import fit_model

    return fit_model(insertion_demo.t, insertion_demo.y, 0.006)


def random_walk(rng: np.random.Generator, n: int, step: float = 1e-3, d: int = 3):
    """A raw demonstration with random speed, occasional stops and 1 kHz sampling."""
    steps = rng.normal(size=(n - 1, d)) * step
    steps[rng.random(n - 1) < 0.2] = 0.0  # repeated samples
    y = np.concatenate([np.zeros((1, d)), np.cumsum(steps, axis=0)], axis=0) + rng.normal(size=d)
    t = np.cumsum(np.concatenate([[0.0], rng.uniform(0.5e-3, 1.5e-3, n - 1)]))
    return t, y
