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

from gdmp_jax.min_time.limits import Limits, broadcast_problem
from gdmp_jax.min_time.ratios import MinTimePhase, derivative_ratios
from gdmp_jax.min_time.topp import sample_uniform, topp
from gdmp_jax.orientation import evaluate_orientation
from gdmp_jax.path import GeometricPath, evaluate

__all__ = ["GRID_TURN_MAX", "angular_cap", "check_grid", "grid_turn", "solve"]

#: The largest turn of a path's tangent between two grid points of the exact method, relative
#: to its largest norm: above it the grid cannot resolve the path's curvature.
GRID_TURN_MAX = 0.1


def grid_turn(path: GeometricPath, n_intervals: int):
    """The largest turn of ``path``'s tangent between two of ``n_intervals + 1`` uniform grid
    points of ``s``, relative to its largest norm (the largest over a batch of paths); traceable."""
    lead = path.weights.ndim - 2
    flat = jax.tree_util.tree_map(lambda a: jnp.reshape(a, (-1,) + jnp.shape(a)[lead:]), path)
    s = jnp.linspace(0.0, 1.0, n_intervals + 1)[None] * flat.s_f[:, None]
    slope = jax.vmap(lambda q, x: evaluate(q, x, order=1)[1])(flat, s)
    scale = jnp.max(jnp.linalg.norm(slope, axis=-1), axis=-1, keepdims=True)
    return jnp.max(jnp.linalg.norm(jnp.diff(slope, axis=-2), axis=-1) / jnp.maximum(scale, 1e-300))


def check_grid(turns: dict, n_intervals: int) -> None:
    """``ValueError`` when ``n_intervals`` is too coarse for the curvature of the path(s):
    ``turns`` maps ``"path"``/``"joint_path"`` to its :func:`grid_turn`."""
    for name, turn in turns.items():
        turn = float(turn)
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


@functools.partial(jax.jit, static_argnames=("batch_shape", "shared", "active", "n_intervals", "n_samples", "x_cap"))
def _solve(path, eta, joint_path, lim, batch_shape, shared, active, n_intervals, n_samples, x_cap=None):
    """The problem broadcast to ``batch_shape`` (:func:`~gdmp_jax.min_time.limits.broadcast_problem`),
    :func:`~gdmp_jax.min_time.topp.topp` over the batch (one ``vmap``), sampled uniformly in
    time, and the paths' :func:`grid_turn`: ``(MinTimePhase, {name: turn})``, one dispatch."""
    lim, eta = broadcast_problem(path, lim, eta, joint_path, batch_shape)

    def single(path_, eta_, joint_path_, lim_):
        solution = topp(path_, lim_, eta_, joint_path_, n_intervals, active, x_cap=x_cap)
        t, s, sdot, sddot = sample_uniform(solution, n_samples)
        sdddot = jnp.zeros_like(sddot)
        ratios = derivative_ratios(s, sdot, sddot, sdddot, path_, lim_, eta_, joint_path_)
        return MinTimePhase(t=t, s=s, sdot=sdot, sddot=sddot, sdddot=sdddot, T_f=solution.T_f, ratios=ratios,
                            max_ratio=jnp.max(ratios))

    fn = single
    for _ in range(len(batch_shape)):
        fn = jax.vmap(fn, in_axes=tuple(None if sh else 0 for sh in shared))
    turns = {name: grid_turn(p, n_intervals) for name, p in (("path", path), ("joint_path", joint_path)) if p is not None}
    return fn(path, eta, joint_path, lim), turns


def solve(path, eta, joint_path, lim: Limits, batch_shape: tuple, shared: tuple, active: tuple, n_intervals: int,
          n_samples: int, concrete: bool, x_cap=None) -> MinTimePhase:
    """The exact method on checked inputs (``eta`` None for ones), one compiled call; with
    concrete inputs the grid (:func:`check_grid`) and the result are checked after it, from one
    transfer.

    Raises
    ------
    ValueError
        ``n_intervals`` too coarse for the path, or limits that admit no motion.
    """
    out, turns = _solve(path, eta, joint_path, lim, batch_shape=batch_shape, shared=shared, active=active,
                        n_intervals=n_intervals, n_samples=n_samples, x_cap=x_cap)
    if concrete:
        turns, T_f = jax.device_get((turns, out.T_f))
        check_grid(turns, n_intervals)
        if not np.all(np.asarray(T_f) < 1e100):
            raise ValueError("the limits admit no motion along the path (the controllable sets shrink to rest): "
                             "check that every limit is consistent with standing still and moving")
    return out
