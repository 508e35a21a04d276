"""The exact method of :func:`~gdmp_jax.min_time.min_time_phase`: second-order limits only (no jerk).

:func:`gdmp_jax.min_time.topp.topp` solves each problem by reachability on ``n_intervals``
intervals of ``s``; here it runs over the batch (one ``vmap``) and its solution is sampled
uniformly in time as a :class:`~gdmp_jax.min_time.MinTimePhase`, with its constraint ratios
(eq. 24-26, joint torques), from the boundary states (:class:`~gdmp_jax.min_time.limits.Boundary`).
``sddot`` is piecewise constant and ``sdddot`` reads 0 (the jerk is impulsive).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import programs
from gdmp_jax.min_time.limits import Boundary, Limits, broadcast_problem
from gdmp_jax.min_time.ratios import MinTimePhase, derivative_ratios
from gdmp_jax.min_time.topp import sample_uniform, topp
from gdmp_jax.orientation import evaluate_orientation
from gdmp_jax.path import GeometricPath, evaluate

__all__ = ["GRID_TURN_MAX", "angular_cap", "check_boundary_states", "check_grid", "grid_turn", "solve"]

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


@functools.partial(programs.jit, static_argnames=("batch_shape", "shared", "active", "n_intervals", "n_samples", "x_cap",
                                             "dynamics"))
def _solve(path, eta, joint_path, lim, boundary, batch_shape, shared, active, n_intervals, n_samples, x_cap=None,
           dynamics=None):
    """The problem broadcast to ``batch_shape`` (:func:`~gdmp_jax.min_time.limits.broadcast_problem`),
    :func:`~gdmp_jax.min_time.topp.topp` over the batch (one ``vmap``), sampled uniformly in
    time, and the paths' :func:`grid_turn`: ``(MinTimePhase, {name: turn}, (K_0, x_N))``, one
    dispatch (``K_0``, ``x_N``: the solutions' ``K[0]`` and ``x[-1]``, for the boundary checks)."""
    lim, eta = broadcast_problem(path, lim, eta, joint_path, batch_shape)
    boundary = Boundary(*(jnp.broadcast_to(x, batch_shape) for x in boundary))

    def single(path_, eta_, joint_path_, lim_, boundary_):
        solution = topp(path_, lim_, eta_, joint_path_, n_intervals, active, x_cap=x_cap, dynamics=dynamics,
                        sdot_start=boundary_.sdot_start, sdot_end=boundary_.sdot_end)
        t, s, sdot, sddot = sample_uniform(solution, n_samples)
        sdddot = jnp.zeros_like(sddot)
        ratios = derivative_ratios(s, sdot, sddot, sdddot, path_, lim_, eta_, joint_path_, dynamics)
        return (MinTimePhase(t=t, s=s, sdot=sdot, sddot=sddot, sdddot=sdddot, T_f=solution.T_f, ratios=ratios,
                             max_ratio=jnp.max(ratios)), (solution.K[0], solution.x[-1]))

    fn = single
    for _ in range(len(batch_shape)):
        fn = jax.vmap(fn, in_axes=tuple(None if sh else 0 for sh in shared) + (0,))
    turns = {name: grid_turn(p, n_intervals) for name, p in (("path", path), ("joint_path", joint_path)) if p is not None}
    out, ends = fn(path, eta, joint_path, lim, boundary)
    return out, turns, ends


def check_boundary_states(boundary: Boundary, K_0, x_N) -> None:
    """``ValueError`` naming the largest feasible value when a boundary state cannot be met:
    ``sdot_start^2 > K_0`` (too fast to meet the limits and ``sdot_end``) or ``x_N < sdot_end^2``
    (``sdot_end`` not reachable from ``sdot_start``); ``K_0``, ``x_N`` of every problem."""
    start, end = (np.broadcast_to(np.asarray(x, float), np.shape(K_0)) for x in boundary)
    K_0, x_N = np.asarray(K_0, float), np.asarray(x_N, float)
    for bad, name, largest in ((start**2 > K_0 * (1 + 1e-9), "sdot_start", K_0),
                               (x_N < end**2 * (1 - 1e-9), "sdot_end", x_N)):
        if np.any(bad):
            k = np.unravel_index(np.argmax(bad), bad.shape)
            lane = f" (problem {k})" if bad.ndim else ""
            raise ValueError(f"boundary {name}={(start if name == 'sdot_start' else end)[k]:.6g} is infeasible{lane} "
                             f"from sdot_start={start[k]:.6g} to sdot_end={end[k]:.6g} under these limits: the largest "
                             f"feasible {name} is {np.sqrt(max(largest[k], 0.0)):.6g}")


def solve(path, eta, joint_path, lim: Limits, batch_shape: tuple, shared: tuple, active: tuple, n_intervals: int,
          n_samples: int, concrete: bool, x_cap=None, dynamics=None, boundary: Boundary = Boundary()) -> MinTimePhase:
    """The exact method on checked inputs (``eta`` None for ones), one compiled call; with
    concrete inputs the grid (:func:`check_grid`), the boundary states
    (:func:`check_boundary_states`) and the result are checked after it, from one transfer.

    Raises
    ------
    ValueError
        ``n_intervals`` too coarse for the path, infeasible boundary states, or limits that
        admit no motion.
    """
    states = tuple(jnp.asarray(x, path.weights.dtype) for x in boundary)  # arrays: one compilation for any values
    out, turns, ends = _solve(path, eta, joint_path, lim, states, batch_shape=batch_shape, shared=shared,
                              active=active, n_intervals=n_intervals, n_samples=n_samples, x_cap=x_cap,
                              dynamics=dynamics)
    if concrete:
        turns, T_f, ends = jax.device_get((turns, out.T_f, ends))
        check_grid(turns, n_intervals)
        if not np.all(np.asarray(T_f) < 1e100):
            raise ValueError("the limits admit no motion along the path (the controllable sets shrink to rest, or "
                             "standing still breaks a limit somewhere, e.g. gravity above a joint torque limit): "
                             "check that every limit is consistent with standing still and moving")
        check_boundary_states(boundary, *ends)
    return out
