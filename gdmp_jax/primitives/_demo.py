"""Demonstration pre-processing shared by the time-driven baselines (classical family, RDMP,
DMP*_p, ALDMP): a uniform grid, a Gaussian low-pass filter, derivatives by central differences."""

from __future__ import annotations

import math

import numpy as np

from gdmp_jax import _validation
from gdmp_jax.phase import _gaussian_kernels

__all__ = ["smoothed_demo"]


def smoothed_demo(t, y, smoothing: float = 0.02):
    """Resample ``(t, y)`` on a uniform grid (the median step) and filter it with a Gaussian.

    Parameters
    ----------
    t : (N,) strictly increasing times [s], N >= 4. y : (N, d) positions.
    smoothing : standard deviation of the Gaussian [s] (0: no filter).

    Returns
    -------
    t (n,), y, ydot, yddot (n, d): the derivatives by central differences of the filtered signal.
    The ends are padded with the end values, so a demonstration at rest stays at rest.
    """
    t = _validation.as_finite("t", t, ndim=1)
    y = _validation.as_finite("y", y, ndim=2)
    if len(t) != len(y) or len(t) < 4:
        raise ValueError(f"t and y must have the same length >= 4, got {len(t)} and {len(y)}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    dt = float(np.median(np.diff(t)))
    grid = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
    y = np.column_stack([np.interp(grid, t, col) for col in y.T])
    if smoothing > 0:
        radius, kernel, _, _ = _gaussian_kernels(smoothing, dt)
        padded = np.concatenate([np.repeat(y[:1], radius, 0), y, np.repeat(y[-1:], radius, 0)])
        y = np.column_stack([np.convolve(col, kernel, mode="valid") for col in padded.T])
    ydot = np.gradient(y, dt, axis=0)
    return grid, y, ydot, np.gradient(ydot, dt, axis=0)
