"""The per-axis gains of the transformation system, the start/goal scaling ``eta`` (eq. 9, 15)
and the scaled path ``y_ref(s) = g + E (y*(s) - g_r)`` (eq. 14), also as a Hermite table.

An axis whose demonstration does not move from start to goal (``|g_r - y_r(0)| <= tol``) cannot
be scaled: if the new start and goal are also equal on that axis, ``eta = 1`` there (the path
keeps its shape, shifted); if they differ, :func:`scaling` raises ``ValueError`` (under ``jit``
the fallback ``eta = 1`` is used).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax.hermite import HermiteTable, hermite_table
from gdmp_jax.path import GeometricPath, evaluate

__all__ = ["Gains", "default_gains", "scaling", "check_scaling", "scaled_path", "scaled_path_table"]


class Gains(NamedTuple):
    """Per-axis gains ``alpha`` and ``beta`` of the transformation system, shape ``(d,)``."""

    alpha: jax.Array
    beta: jax.Array


def default_gains(d: int = 3, alpha: float = 40.0, beta: float | None = None) -> Gains:
    """Critically damped gains: ``alpha = 40``, ``beta = alpha / 4`` on every axis."""
    beta = alpha / 4.0 if beta is None else beta
    if alpha <= 0 or beta <= 0:
        raise ValueError(f"alpha and beta must be > 0, got alpha={alpha}, beta={beta}")
    return Gains(alpha=jnp.full(d, float(alpha)), beta=jnp.full(d, float(beta)))


def scaling(path: GeometricPath, start, goal, tol: float = 1e-9) -> jax.Array:
    """Per-axis scaling ``eta = (g - y(0)) / (g_r - y_r(0))`` of eq. (9).

    Parameters
    ----------
    path : GeometricPath. start, goal : (..., d) new start ``y(s(0))`` and goal ``g``.
    tol : an axis with ``|g_r - y_r(0)| <= tol`` is degenerate (see the module docstring).

    Returns
    -------
    eta : (..., d).
    """
    if _validation.is_concrete(path.start, path.goal, start, goal):
        check_scaling(path, start, goal, tol)
    demo = path.goal - path.start
    wanted = jnp.asarray(goal) - jnp.asarray(start)
    degenerate = jnp.abs(demo) <= tol
    return jnp.where(degenerate, 1.0, wanted / jnp.where(degenerate, 1.0, demo))


def check_scaling(path: GeometricPath, start, goal, tol: float = 1e-9) -> None:
    """``ValueError`` where :func:`scaling` is undefined: an axis with ``g_r = y_r(0)`` (within
    ``tol``) asked to move (``|g - y(0)| > tol``), or a start or goal not finite. On the host;
    :func:`scaling` runs it for concrete arguments, a program that calls it must run it first."""
    wanted = _validation.as_finite("goal", goal) - _validation.as_finite("start", start)
    bad = (np.abs(np.asarray(path.goal) - np.asarray(path.start)) <= tol) & (np.abs(wanted) > tol)
    if np.any(bad):
        index = tuple(np.argwhere(bad)[0])
        raise ValueError(
            f"goal - start = {wanted[index]:g} on axis {index[-1]}, "
            f"but the demonstration has g_r = y_r(0) there: the scaling eta (eq. 9) is undefined"
        )


def scaled_path(path: GeometricPath, s, eta, goal, order: int = 2) -> tuple[jax.Array, ...]:
    """The scaled path ``y_ref(s) = g + E (y*(s) - g_r)`` and its s-derivatives ``E y*^(k)(s)`` (eq. 14).

    Parameters
    ----------
    s : (...) phase. eta, goal : (d,). order : highest derivative, 0 to 3.

    Returns
    -------
    tuple of ``order + 1`` arrays of shape ``(..., d)``.
    """
    values = evaluate(path, s, order=order)
    return (goal + eta * (values[0] - path.goal),) + tuple(eta * v for v in values[1:])


def scaled_path_table(path: GeometricPath, eta, goal, n_knots: int = 1024) -> HermiteTable:
    """:func:`scaled_path` to second order as a cubic Hermite table (:mod:`gdmp_jax.hermite`).

    Columns ``[y_ref, E y*', E y*'']`` (3 d), for inner loops that evaluate one path at many
    phases; read back with ``jnp.split(interpolate(table, s), 3, axis=-1)``.
    """

    def fn(s):
        y_ref, dy, ddy, dddy = scaled_path(path, s, eta, goal, order=3)
        return jnp.concatenate([y_ref, dy, ddy], -1), jnp.concatenate([dy, ddy, dddy], -1)

    return hermite_table(fn, path.s_f, n_knots)
