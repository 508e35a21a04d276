"""The exact method of :func:`~gdmp_jax.min_time.min_time_phase`: second-order limits only (no jerk).

:func:`gdmp_jax.min_time.topp.topp` solves each problem by reachability on ``n_intervals``
intervals of ``s``; here it runs over the batch (one ``vmap``) and its solution is sampled
uniformly in time as a :class:`~gdmp_jax.min_time.MinTimePhase`, with its constraint ratios
(eq. 24-26). ``sddot`` is piecewise constant and ``sdddot`` reads 0 (the jerk is impulsive).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax.min_time.limits import Limits
from gdmp_jax.min_time.ratios import MinTimePhase, derivative_ratios
from gdmp_jax.min_time.topp import sample_uniform, topp
from gdmp_jax.orientation import evaluate_orientation
from gdmp_jax.path import GeometricPath, evaluate

__all__ = ["GRID_TURN_MAX", "angular_cap", "check_grid", "solve"]

#: The largest turn of a path's tangent between two grid points of the exact method, relative
#: to its largest norm: above it the grid cannot resolve the path's curvature.
GRID_TURN_MAX = 0.1


def check_grid(path: GeometricPath, joint_path, n_intervals: int) -> None:
    """``ValueError`` when ``n_intervals`` is too coarse for the curvature of the path(s)."""
    for name, p in (("path", path), ("joint_path", joint_path)):
        if p is None:
            continue
        lead = p.weights.ndim - 2
        flat = jax.tree_util.tree_map(lambda a: jnp.reshape(a, (-1,) + jnp.shape(a)[lead:]), p)
        s = jnp.linspace(0.0, 1.0, n_intervals + 1)[None] * flat.s_f[:, None]
        slope = np.asarray(jax.vmap(lambda q, x: evaluate(q, x, order=1)[1])(flat, s))
        scale = np.max(np.linalg.norm(slope, axis=-1), axis=-1, keepdims=True)
        turn = float(np.max(np.linalg.norm(np.diff(slope, axis=-2), axis=-1) / np.maximum(scale, 1e-300)))
        if turn > GRID_TURN_MAX:
            needed = int(np.ceil(n_intervals * turn / GRID_TURN_MAX))
            raise ValueError(f"n_intervals={n_intervals} is too coarse for the curvature of {name}: its tangent turns by "
                             f"{turn:.2f} of its norm between grid points (at most {GRID_TURN_MAX}); use n_intervals >= {needed}")


def angular_cap(orientation, angular_v):
    """``s -> angular_v^2 / ||omega*(s)||^2``, the angular-velocity limit as a bound on ``sdot^2``."""

    def cap(s):
        omega2 = jnp.sum(evaluate_orientation(orientation, s)[1] ** 2, axis=-1)
        return jnp.where(omega2 > 1e-20, angular_v**2 / jnp.maximum(omega2, 1e-20), jnp.inf)

    return cap


@functools.partial(jax.jit, static_argnames=("batch_dims", "shared", "active", "n_intervals", "n_samples", "x_cap"))
def _solve(path, eta, joint_path, lim, batch_dims, shared, active, n_intervals, n_samples, x_cap=None) -> MinTimePhase:
    """:func:`~gdmp_jax.min_time.topp.topp` over the batch (one ``vmap``), sampled uniformly in time."""

    def single(path_, eta_, joint_path_, lim_):
        solution = topp(path_, lim_, eta_, joint_path_, n_intervals, active, x_cap=x_cap)
        t, s, sdot, sddot = sample_uniform(solution, n_samples)
        sdddot = jnp.zeros_like(sddot)
        ratios = derivative_ratios(s, sdot, sddot, sdddot, path_, lim_, eta_, joint_path_)
        return MinTimePhase(t=t, s=s, sdot=sdot, sddot=sddot, sdddot=sdddot, T_f=solution.T_f, ratios=ratios,
                            max_ratio=jnp.max(ratios))

    fn = single
    for _ in range(batch_dims):
        fn = jax.vmap(fn, in_axes=tuple(None if sh else 0 for sh in shared))
    return fn(path, eta, joint_path, lim)


def solve(path, eta, joint_path, lim: Limits, batch_dims: int, shared: tuple, active: tuple, n_intervals: int,
          n_samples: int, concrete: bool, x_cap=None) -> MinTimePhase:
    """The exact method on prepared, broadcast inputs; with concrete inputs the grid is checked
    first (:func:`check_grid`) and the result after.

    Raises
    ------
    ValueError
        ``n_intervals`` too coarse for the path, or limits that admit no motion.
    """
    if concrete:
        check_grid(path, joint_path, n_intervals)
    out = _solve(path, eta, joint_path, lim, batch_dims=batch_dims, shared=shared, active=active,
                 n_intervals=n_intervals, n_samples=n_samples, x_cap=x_cap)
    if concrete and not np.all(np.asarray(out.T_f) < 1e100):
        raise ValueError("the limits admit no motion along the path (the controllable sets shrink to rest): "
                         "check that every limit is consistent with standing still and moving")
    return out
