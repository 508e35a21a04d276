"""Shared fixtures. Importing gdmp_jax first sets the XLA flags; the tests compute in float64."""

import os

import gdmp_jax  # noqa: F401  (the XLA flags, before jax)
import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)
# JAX's backend starts here, so that an in-process main() compiles with XLA's defaults in every
# test process whatever the order of the tests (cli.SIZE_FLAGS are set only before it starts).
jax.devices()
# The command line's in-process calls (main()) leave the persistent compilation cache off in the
# test processes; tests/test_cli.py checks the cache in subprocesses of its own.
os.environ["GDMP_NO_CACHE"] = "1"


@pytest.fixture(scope="session")
def insertion_demo():
    return gdmp_jax.make_demo("insertion", seed=0)


@pytest.fixture(scope="session")
def insertion_model(insertion_demo):
    from gdmp_jax.primitives.gdmp import fit_model

    return fit_model(insertion_demo.t, insertion_demo.y, 0.006)


def random_walk(rng: np.random.Generator, n: int, step: float = 1e-3, d: int = 3):
    """A raw demonstration with random speed, occasional stops and 1 kHz sampling."""
    steps = rng.normal(size=(n - 1, d)) * step
    steps[rng.random(n - 1) < 0.2] = 0.0  # repeated samples
    y = np.concatenate([np.zeros((1, d)), np.cumsum(steps, axis=0)], axis=0) + rng.normal(size=d)
    t = np.cumsum(np.concatenate([[0.0], rng.uniform(0.5e-3, 1.5e-3, n - 1)]))
    return t, y


@pytest.fixture(scope="session")
def insertion_joint_path(insertion_model):
    """The Panda joint path q*(s) of the insertion demonstration (IK at the spatial samples)."""
    from gdmp_jax.robot.panda import fit_joint_path

    return fit_joint_path(insertion_model.samples, insertion_model.path)


def s_curve_duration(length: float, v: float, a: float, j: float = np.inf) -> float:
    """Rest-to-rest minimum time on a straight line under |sdot| <= v, |sddot| <= a, |sdddot| <= j.

    The closed form of facts.md section 5: the acceleration phase lasts v/a + a/j when v j >= a^2,
    else 2 sqrt(v/j) (a is not reached); when the line is too short to reach v, the peak velocity
    is lowered (bisection) until the two phases fit.
    """

    def ramp(peak):
        if np.isinf(j):
            return peak / a
        return peak / a + a / j if peak * j >= a * a else 2 * np.sqrt(peak / j)

    if length >= v * ramp(v):
        return 2 * ramp(v) + (length - v * ramp(v)) / v
    lo, hi = 0.0, v
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid * ramp(mid) < length else (lo, mid)
    return 2 * ramp(lo)
