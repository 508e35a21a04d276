"""The phase of the gradient solver as a uniform B-spline of its speed in normalised time.

``s(tau) = s_f * int_0^tau v / int_0^1 v`` with ``v`` a uniform B-spline of ``n_cells`` cells,
control points ``exp(theta)`` and ``degree`` zeros at each end (see
:mod:`gdmp_jax.min_time.gradient`). Every function here is exact (no quadrature).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["cell_samples", "output_grid", "subdivide"]


def _bspline_tables(degree: int, oversample: int):
    """Uniform B-spline basis, its u-derivatives and its running integral at ``u = i / oversample``.

    Returns a (4, oversample + 1, degree + 1) array: value, d/du, d2/du2, int_0^u.
    """
    u = np.arange(oversample + 1) / oversample
    if degree == 1:
        tables = [np.stack([1 - u, u], -1), np.stack([-np.ones_like(u), np.ones_like(u)], -1),
                  np.zeros((len(u), 2)), np.stack([u - u**2 / 2, u**2 / 2], -1)]
    elif degree == 2:
        tables = [np.stack([(1 - u) ** 2 / 2, 0.5 + u - u**2, u**2 / 2], -1),
                  np.stack([u - 1, 1 - 2 * u, u], -1),
                  np.broadcast_to([1.0, -2.0, 1.0], (len(u), 3)),
                  np.stack([(1 - (1 - u) ** 3) / 6, u / 2 + u**2 / 2 - u**3 / 3, u**3 / 6], -1)]
    else:
        raise ValueError(f"degree must be 1 or 2, got {degree}")
    return np.stack(tables)


def _control_points(theta, degree: int):
    """``n_cells + degree`` control points: ``degree`` zeros at each end, ``exp(theta)`` between."""
    zeros = jnp.zeros(degree, theta.dtype)
    return jnp.concatenate([zeros, jnp.exp(theta), zeros])


def cell_samples(theta, s_f, degree: int, oversample: int):
    """Phase ``s`` and ``alpha_k = d^k s / d tau^k`` (k = 1, 2, 3) at ``u = i / oversample``,
    ``i = 0 .. oversample``, of every cell: 4 x (n_cells, oversample + 1).

    Each cell has its own samples at both of its knots, so where a derivative jumps at a knot
    (``alpha_2`` for degree 1, ``alpha_3`` for degree 2) both one-sided values are present.
    """
    c = _control_points(theta, degree)
    n_cells = c.shape[0] - degree
    tables = jnp.asarray(_bspline_tables(degree, oversample), theta.dtype)
    windows = jnp.stack([c[j: j + n_cells] for j in range(degree + 1)], -1)  # (n_cells, degree + 1)
    value, d1, d2, integral = (windows @ tab.T for tab in tables)
    h = 1.0 / n_cells
    cell_integral = h * integral[:, -1]
    before = jnp.concatenate([jnp.zeros(1, c.dtype), jnp.cumsum(cell_integral)[:-1]])
    scale = s_f / jnp.sum(cell_integral)
    return scale * (before[:, None] + h * integral), scale * value, scale * n_cells * d1, scale * n_cells**2 * d2


def output_grid(cells, combine=None):
    """(n_cells, oversample + 1, ...) cell samples to the M = n_cells oversample + 1 output samples.

    At an interior knot the output takes the right-hand cell's value, or ``combine`` of both
    one-sided values when given (e.g. ``jnp.maximum`` for constraint ratios).
    """
    inner = cells[:, :-1]
    if combine is not None:
        inner = inner.at[1:, 0].set(combine(inner[1:, 0], cells[:-1, -1]))
    return jnp.concatenate([inner.reshape((-1,) + cells.shape[2:]), cells[-1:, -1]])


def subdivide(theta, degree: int):
    """The same B-spline on half the knot spacing (midpoints for degree 1, Chaikin for degree 2)."""
    c = _control_points(theta, degree)
    if degree == 1:
        finer = jnp.stack([c[:-1], 0.5 * (c[:-1] + c[1:])], -1).reshape(-1)[1:]
    else:
        finer = jnp.stack([0.75 * c[:-1] + 0.25 * c[1:], 0.25 * c[:-1] + 0.75 * c[1:]], -1).reshape(-1)[2:-2]
    return jnp.log(finer)
