"""Cubic Hermite tables of smooth functions of the arc length, for inner loops.

Evaluating ``y*(s)`` (eq. 10) costs ``n_basis`` exponentials per point and derivative order.
Where a loop evaluates the same path at millions of points (the min-time optimiser, the
closed-loop simulation), a table of the values and slopes at uniform knots followed by cubic
Hermite interpolation costs two row gathers and a few multiply-adds instead. The interpolant is
C1 in ``s``, exact for cubics, and its error is below ``h^4 max|f''''| / 384`` for knot spacing
``h``: with 1,024 knots on the authors' 22 Gaussians about 2e-9 of the largest value for the
second derivative of the path, far below float32 rounding.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["HermiteTable", "hermite_table", "hermite_weights", "interpolate"]


class HermiteTable(NamedTuple):
    """Values and slopes of ``C`` functions at ``n_knots + 1`` uniform knots on ``[0, s_f]``.

    Attributes
    ----------
    values, slopes : (n_knots + 1, C) ``f(s_j)`` and ``f'(s_j)``, ``s_j = j s_f / n_knots``.
    s_f : () end of the interval. One table; ``vmap`` for a batch of tables.
    """

    values: jax.Array
    slopes: jax.Array
    s_f: jax.Array


def hermite_table(fn: Callable, s_f, n_knots: int = 1024) -> HermiteTable:
    """Tabulate ``fn(s) -> (f (K, C), f' (K, C))`` at ``n_knots + 1`` uniform knots of ``[0, s_f]``."""
    if int(n_knots) != n_knots or n_knots < 1:
        raise ValueError(f"n_knots must be a positive integer, got {n_knots}")
    values, slopes = fn(jnp.linspace(0.0, s_f, int(n_knots) + 1))
    return HermiteTable(values=values, slopes=slopes, s_f=jnp.asarray(s_f))


def hermite_weights(n_knots: int, s_f, s):
    """The interval ``j`` (int32) of ``s`` and the four cubic Hermite weights of its end values
    and slopes, ``(j, w_0, w_0', w_1, w_1')``, elementwise over ``s`` (...,): the interpolant is
    ``w_0 f_j + w_0' f'_j + w_1 f_(j+1) + w_1' f'_(j+1)``. Shared by :func:`interpolate` and the
    fused closed-loop kernel (:mod:`gdmp_jax.fused_loop`), which gathers the rows itself."""
    h = s_f / n_knots
    x = s / h
    j = jnp.clip(jnp.floor(x), 0, n_knots - 1).astype(jnp.int32)
    u = x - j
    return j, (1 + 2 * u) * (1 - u) ** 2, u * (1 - u) ** 2 * h, u**2 * (3 - 2 * u), u**2 * (u - 1) * h


def interpolate(table: HermiteTable, s) -> jax.Array:
    """The tabulated functions at ``s`` (...,) by cubic Hermite interpolation: (..., C).

    Outside ``[0, s_f]`` the end intervals' cubics extrapolate. Differentiable in ``s``.
    """
    j, w0, w0s, w1, w1s = hermite_weights(table.values.shape[-2] - 1, table.s_f, jnp.asarray(s))
    w0, w0s, w1, w1s = (w[..., None] for w in (w0, w0s, w1, w1s))
    return w0 * table.values[j] + w0s * table.slopes[j] + w1 * table.values[j + 1] + w1s * table.slopes[j + 1]
