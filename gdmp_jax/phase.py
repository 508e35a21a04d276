"""Timing laws ``s(t)`` for a geometric path: the original one, given arrays, clamping.

A :class:`Phase` holds ``s``, ``sdot`` and ``sddot`` on a uniform time grid. The admittance
phase of eq. (27) is a dynamical system integrated inside the closed loop instead.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation, programs
from gdmp_jax.sampling import SpatialSamples

__all__ = ["SMOOTHING", "Phase", "original_phase", "phase_from_arrays", "clamp_phase"]

#: The standard deviation [s] of the Gaussian that smooths the original timing law by default.
SMOOTHING = 0.05


class Phase(NamedTuple):
    """A phase trajectory on a uniform grid.

    Attributes
    ----------
    t : (..., n) time [s], uniform step ``dt = t[1] - t[0]``.
    s, sdot, sddot : (..., n) phase [m], its rate [m/s] and acceleration [m/s^2].
    """

    t: jax.Array
    s: jax.Array
    sdot: jax.Array
    sddot: jax.Array


def _gaussian_kernels(sigma: float, dt: float):
    """Discrete Gaussian kernel and its first two derivatives, exact on polynomials of degree 2
    (a ``sigma`` below the grid step ``dt`` is widened to one step)."""
    sigma = max(sigma, dt)
    radius = max(1, int(math.ceil(4.0 * sigma / dt)))
    x = np.arange(-radius, radius + 1) * dt
    g = np.exp(-0.5 * (x / sigma) ** 2)
    g /= g.sum()
    # Applied as sum_j f(t - x_j) k_j; normalised so that f = t gives 1 and f = t^2/2 gives 1.
    d1 = -x * g
    d1 /= np.sum(-x * d1)
    d2 = (x**2 / sigma**4 - 1.0 / sigma**2) * g
    d2 -= g * d2.sum()
    d2 /= np.sum(0.5 * x**2 * d2)
    return radius, g, d1, d2


def original_phase(samples: SpatialSamples, dt: float = 1e-3, smoothing: float = SMOOTHING, n_steps: int | None = None) -> Phase:
    """The demonstration's own timing law ``s = gamma(t)`` (eq. 20), smoothed.

    ``gamma`` is known at the spatial samples ``(t_Delta,k, s_k)``; between them it is linear
    (strictly increasing, Fig. 4d). The piecewise-linear law is sampled on a uniform grid and
    filtered with a Gaussian of standard deviation ``smoothing`` seconds; ``sdot`` and ``sddot``
    are the same signal filtered with the Gaussian's derivatives. Filtering a non-decreasing
    function with a positive kernel keeps it non-decreasing, so ``sdot >= 0`` exactly. Before
    the first sample the law is 0, after the last it is ``s_f``; the grid runs from
    ``t_Delta,0`` to ``t_Delta,M + 4 smoothing`` so that it ends at rest.

    Parameters
    ----------
    samples : SpatialSamples of one demonstration.
    dt : grid step [s].
    smoothing : Gaussian standard deviation [s], > 0.
    n_steps : grid length; default from the sample times (required under ``jit``).

    Returns
    -------
    Phase with arrays of shape ``(n_steps,)``, ``s`` clamped to ``[0, s_f]``.
    """
    dt = float(_validation.positive("dt", dt))
    smoothing = float(_validation.positive("smoothing", smoothing))
    if n_steps is None:
        if not _validation.is_concrete(samples):
            raise ValueError("n_steps must be given when original_phase is traced (jit/vmap/grad)")
        times = np.asarray(samples.t)
        n_steps = _validation.step_count(float(times[int(samples.count) - 1] - times[0]) + 4.0 * smoothing, dt)
    return _original_phase(samples, dt, smoothing, int(n_steps))


@functools.partial(programs.jit, static_argnames=("dt", "smoothing", "n_steps"))
def _original_phase(samples: SpatialSamples, dt: float, smoothing: float, n_steps: int) -> Phase:
    """:func:`original_phase` after its checks, as one compiled program."""
    last = samples.count - 1
    t0 = samples.t[0]
    radius, g, d1, d2 = _gaussian_kernels(smoothing, dt)
    t = t0 + dt * jnp.arange(n_steps, dtype=samples.s.dtype)
    s_f = samples.s[last]
    law = jnp.interp(t, samples.t, samples.s)
    padded = jnp.concatenate([jnp.zeros(radius, law.dtype), law, jnp.full(radius, s_f, law.dtype)])

    def filt(kernel):
        return jnp.convolve(padded, jnp.asarray(kernel, law.dtype), mode="valid")

    return clamp_phase(Phase(t=t, s=filt(g), sdot=filt(d1), sddot=filt(d2)), s_f)


def phase_from_arrays(t, s, sdot=None, sddot=None) -> Phase:
    """A phase given as arrays; missing derivatives by second-order finite differences.

    Parameters
    ----------
    t : (n,) uniform, strictly increasing time grid. s : (..., n) phase values.
    sdot, sddot : optional (..., n) derivatives.
    """
    if _validation.is_concrete(t, s, sdot, sddot):
        t_np = _validation.as_finite("t", t, ndim=1)
        _validation.as_finite("s", s, min_ndim=1)
        steps = np.diff(t_np)
        if len(t_np) < 3 or np.any(steps <= 0):
            raise ValueError("t must be strictly increasing with at least 3 samples")
        if not np.allclose(steps, steps[0], rtol=1e-6, atol=0):
            raise ValueError("t must be uniformly spaced")
    t = jnp.asarray(t)
    s = jnp.asarray(s, dtype=t.dtype)
    dt = t[1] - t[0]
    if sdot is None:
        sdot = jnp.gradient(s, dt, axis=-1)
    if sddot is None:
        sddot = jnp.gradient(jnp.asarray(sdot, dtype=t.dtype), dt, axis=-1)
    return Phase(t=t, s=s, sdot=jnp.asarray(sdot, dtype=t.dtype), sddot=jnp.asarray(sddot, dtype=t.dtype))


def clamp_phase(phase: Phase, s_f) -> Phase:
    """Clamp ``s`` to ``[0, s_f]``; where it is clamped, ``sdot`` and ``sddot`` are zero."""
    s_f = jnp.asarray(s_f)[..., None] if jnp.ndim(s_f) else s_f
    inside = (phase.s >= 0) & (phase.s <= s_f)
    return Phase(
        t=phase.t,
        s=jnp.clip(phase.s, 0.0, s_f),
        sdot=jnp.where(inside, phase.sdot, 0.0),
        sddot=jnp.where(inside, phase.sddot, 0.0),
    )
