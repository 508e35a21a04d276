"""The forcing term of the classical DMP family and its kernels (eq. 5), shared by the
primitives (:mod:`~gdmp_jax.primitives.classical`) and the TCDMP timing law
(:func:`~gdmp_jax.primitives.timing.temporal_coupling`)::

    f(x) = sum_i psi_i(x) w_i / sum_i psi_i(x) * x (g - y0),   psi_i = exp(-h_i (x - c_i)^2)   (5)

An axis on which the demonstration ends where it starts (``|g_d - y0_d| <= DEGENERATE``) is not
scaled: ``g - y0`` is replaced by 1 there.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["DEGENERATE", "goal_scale", "kernels", "forcing"]

#: The demonstrated span ``|g_d - y0_d|`` [m] at or below which an axis is not scaled.
DEGENERATE = 1e-9


def goal_scale(start, goal, demo_start, demo_goal):
    """``g - y0`` per axis (d,), or 1 on an axis where the demonstration does not move."""
    degenerate = jnp.abs(demo_goal - demo_start) <= DEGENERATE
    return jnp.where(degenerate, 1.0, goal - start)


def kernels(params, x):
    """The normalised kernels ``psi_i(x) / sum_j psi_j(x)``, (..., N), of ``params.centres`` and ``params.widths``."""
    psi = jnp.exp(-params.widths * (jnp.asarray(x)[..., None] - params.centres) ** 2)
    return psi / jnp.maximum(jnp.sum(psi, axis=-1, keepdims=True), 1e-300)


def forcing(params, x, task):
    """``f(x)`` (eq. 5) of DMPParams ``params`` for the task's start and goal, (d,)."""
    phi = kernels(params, x)
    return (phi @ params.weights) * x * goal_scale(task.start, task.goal, params.start, params.goal)
