"""Minimum-time phase by gradient descent with optax (Sect. 5, eq. 23-26): any limits, the jerk included.

Formulation
-----------
The phase is written in normalised time ``tau = t / T_f in [0, 1]`` as

    s(tau) = s_f * int_0^tau v / int_0^1 v,

where ``v >= 0`` is a uniform B-spline with ``n_cells`` cells and positive control points
``c = exp(theta)`` (:mod:`gdmp_jax.min_time.spline`); the two end control points
(``degree = 1``) or the two at each end (``degree = 2``) are zero. So ``s(0) = 0``,
``s(T_f) = s_f``, ``sdot = 0`` at both ends and ``sdot >= 0`` hold by construction, and with
``degree = 2`` (chosen whenever a jerk limit is given) also ``sddot = 0`` at both ends and a
bounded jerk. With ``degree = 1`` ``sddot`` is piecewise constant and jumps at the ends: the
infimum of problem (23), which without a jerk limit is not attained by any profile with
``sddot(0) = 0``.

With ``alpha_k = d^k s / d tau^k`` the k-th time derivative is ``alpha_k / T_f^k``. Every limit
of (24), (25) and (26) has the form ``|g(s, alpha)| / T_f^p <= limit`` with ``p`` = 1
(velocities), 2 (accelerations) or 3 (jerk), so for a given shape the smallest feasible
duration is closed-form,

    T_f(theta) = max over constraints and samples of (|g| / limit)^(1/p),

and the problem (23) becomes the unconstrained minimax ``min_theta log T_f(theta)``. Optax L-BFGS
minimises a log-sum-exp smoothing of it whose temperature decays geometrically from stage to
stage (a continuation towards the exact maximum), on a spline refined coarse-to-fine by exact
subdivision (:class:`Schedule`). The finishing step sets ``T_f`` to the exact maximum over the
samples and both one-sided values at every knot, so the returned phase meets every limit there
(largest ratio exactly 1) and, being smooth within each cell, between samples; it is feasible,
not merely penalised. Any positive limits are feasible for a rest-to-rest motion.

Constraint groups (columns of :attr:`~gdmp_jax.min_time.MinTimePhase.ratios`): phase velocity,
acceleration and jerk (24); the norms of the task-space velocity and acceleration of the scaled
path ``E y*(s)`` (25); per-coordinate velocity and acceleration of a second path ``q*(s)`` (26):
the Panda joint path of :func:`gdmp_jax.robot.panda.fit_joint_path`, or any vector path with box
limits. The joint torques (the last column) are the exact method's alone: here they read 0.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import programs
from gdmp_jax.hermite import interpolate
from gdmp_jax.min_time.limits import Limits
from gdmp_jax.min_time.objective import group_ratios, log_required, path_derivatives, path_table, squared_ratios
from gdmp_jax.min_time.ratios import MinTimePhase
from gdmp_jax.min_time.spline import cell_samples, output_grid, subdivide
from gdmp_jax.min_time.topp import evaluate_at, topp

__all__ = ["Schedule", "check_schedule", "solve"]


class Schedule(NamedTuple):
    """Optimiser settings: coarse-to-fine levels, smoothing stages, L-BFGS iterations.

    The spline starts with ``n_cells / 2**(levels - 1)`` cells and is subdivided exactly (the
    same curve on half the knot spacing) after each level. The smoothing temperature decays
    geometrically from ``temperature_start`` to ``temperature_end`` over all
    ``levels * stages_per_level`` stages; each stage runs ``iterations`` L-BFGS steps (memory
    ``memory``; one count for all levels or one per level, coarsest first: the coarse levels
    converge in a few dozen steps, the fine ones keep improving) warm-started from the previous
    one (continuation). The optimiser sees the path
    derivatives through a cubic Hermite table on ``knots`` uniform intervals of ``s`` (relative
    error about 1e-9); the finishing step evaluates the path exactly. ``linesearch`` is
    ``"zoom"`` (optax's, about 1.2 trials a step), ``"parallel"`` (the values at ``trial_steps``
    times the last accepted step size at once, then one gradient; no ``while`` loop: for
    vmapped batches, see :func:`_minimise`) or ``"auto"`` (parallel for a vmapped batch, zoom
    for a single problem). ``warm_start``: the coarsest level starts from the exact second-order
    solution of the problem without its jerk limit (:mod:`gdmp_jax.min_time.topp`) instead of a
    constant ``v``.
    """

    levels: int = 5
    stages_per_level: int = 4
    iterations: int | tuple[int, ...] = (40, 40, 60, 100, 100)
    temperature_start: float = 3e-2
    temperature_end: float = 1e-4
    memory: int = 10
    knots: int = 1024
    linesearch: str = "auto"
    trial_steps: tuple[float, ...] = (4.0, 2.0, 1.0, 0.25)
    warm_start: bool = False


def check_schedule(schedule: Schedule, n_cells: int, oversample: int) -> Schedule:
    """Check ``schedule`` against the grid on the host; return it with tuples (hashable, static).

    Raises
    ------
    ValueError
        ``n_cells`` not a multiple of ``2**(levels - 1)`` with >= 8 coarsest cells,
        ``oversample < 1``, or bad iterations, line search or trial steps.
    """
    coarsest = n_cells / 2 ** (schedule.levels - 1)
    if coarsest < 8 or coarsest != int(coarsest) or oversample < 1:
        raise ValueError(f"n_cells must be a multiple of 2**(levels - 1) with at least 8 cells on the coarsest level, "
                         f"and oversample >= 1; got n_cells={n_cells}, levels={schedule.levels}, oversample={oversample}")
    iterations = (schedule.iterations,) * schedule.levels if isinstance(schedule.iterations, int) else schedule.iterations
    if len(iterations) != schedule.levels or min(iterations) < 1:
        raise ValueError(f"schedule.iterations must be a positive int or one per level ({schedule.levels}), "
                         f"got {schedule.iterations}")
    if schedule.linesearch not in ("auto", "zoom", "parallel"):
        raise ValueError(f"schedule.linesearch must be 'auto', 'zoom' or 'parallel', got {schedule.linesearch!r}")
    if not schedule.trial_steps or not 0 < min(schedule.trial_steps) < 1 < max(schedule.trial_steps):
        raise ValueError(f"schedule.trial_steps must be > 0 with one > 1 and one < 1 (the step size must be able "
                         f"to grow and to shrink), got {schedule.trial_steps}")
    return schedule._replace(iterations=tuple(iterations), trial_steps=tuple(map(float, schedule.trial_steps)))


def _minimise(theta, required, eps, iterations: int, memory: int, linesearch: str, trial_steps: tuple):
    """``iterations`` L-BFGS steps (optax) on ``eps * logsumexp(required / eps)`` (a smooth max).

    ``linesearch = "zoom"``: optax's zoom line search. The value and gradient at the point it
    accepts are carried to the next step, not looked up with ``optax.value_and_grad_from_state``,
    whose ``cond`` becomes a select under ``vmap`` and would evaluate the gradient again.

    ``linesearch = "parallel"``, for vmapped batches, where a ``while`` loop runs until its
    slowest lane is done (up to ~17 zoom trials against a mean of 1.2): every step evaluates the
    value alone at ``trial_steps`` times the last accepted step size, all at once, takes the
    lowest among those meeting sufficient decrease (Armijo, c1 = 1e-4), or else stays put and
    next time scales the trials by the smallest one squared, and then evaluates the gradient
    at the point it has. Where the L-BFGS direction is not a descent direction (a curvature
    pair with ``s . y < 0``, which no curvature condition rules out) it takes the negative
    gradient. No data-dependent loop remains, and a step costs ``len(trial_steps)`` values and
    one gradient, not a gradient per trial: on the GPU the strong Wolfe test on every trial's
    gradient gave the same T_f at twice the time (README).
    """
    import optax  # here: its import (0.25 s) is paid by the gradient solver alone, not by every plan

    objective = lambda x: eps * jax.nn.logsumexp(required(x) / eps)  # noqa: E731
    value_and_grad = jax.value_and_grad(objective)
    value, grad = value_and_grad(theta)
    if linesearch == "zoom":
        optimiser = optax.lbfgs(memory_size=memory)

        def zoom_step(carry, _):
            x, value, grad, state = carry
            updates, state = optimiser.update(grad, state, x, value=value, grad=grad, value_fn=objective)
            accepted = state[-1]
            return (optax.apply_updates(x, updates), accepted.value, accepted.grad, state), None

        (theta, *_), _ = jax.lax.scan(zoom_step, (theta, value, grad, optimiser.init(theta)), None, length=iterations)
        return theta

    direction = optax.scale_by_lbfgs(memory_size=memory)
    factors = jnp.asarray(trial_steps, theta.dtype)
    shrink = min(trial_steps) ** 2

    def parallel_step(carry, _):
        x, value, grad, state, last = carry
        d, state = direction.update(grad, state, x)  # the step is -size * d
        descent = jnp.vdot(grad, d) > 0  # else (curvature pairs with s.y < 0) steepest descent
        d = jnp.where(descent, d, grad)
        slope = -jnp.vdot(grad, d)
        sizes = last * factors
        values = jax.vmap(objective)(x[None] - sizes[:, None] * d)
        decrease = (values <= value + 1e-4 * sizes * slope) & jnp.isfinite(values)
        best = jnp.argmin(jnp.where(decrease, values, jnp.inf))
        accepted = jnp.any(decrease)
        x = jnp.where(accepted, x - sizes[best] * d, x)
        value, grad = value_and_grad(x)
        last = jnp.clip(jnp.where(accepted, sizes[best], last * shrink), 1e-12, 1.0)
        return (x, value, grad, state, last), None

    init = (theta, value, grad, direction.init(theta), jnp.ones((), theta.dtype))
    (theta, *_), _ = jax.lax.scan(parallel_step, init, None, length=iterations)
    return theta


def _solve_single(path, eta, joint_path, lim, active, degree, n_cells, oversample, schedule: Schedule,
                  linesearch: str):
    """One problem: the continuation over levels and stages, then the exact finishing step."""
    dtype = path.weights.dtype
    temperatures = np.geomspace(schedule.temperature_start, schedule.temperature_end,
                                schedule.levels * schedule.stages_per_level).reshape(schedule.levels, -1)
    coarsest = n_cells // 2 ** (schedule.levels - 1)
    theta = jnp.zeros(coarsest - degree, dtype)
    if schedule.warm_start:
        theta = _warm_theta(path, eta, joint_path, lim, active, degree, coarsest)
    task = "task_v" in active or "task_a" in active
    joint_path = joint_path if "joint_v" in active or "joint_a" in active else None
    table = path_table(path, eta, joint_path, schedule.knots, task)
    problem = (path.s_f, path.weights.shape[-1] if task else 0, lim, active, degree, oversample)
    interpolated = lambda s: jnp.split(interpolate(table, s), 2, axis=-1)  # noqa: E731
    required = lambda x: log_required(squared_ratios(x, interpolated, *problem))  # noqa: E731
    for level, level_temperatures in enumerate(temperatures):
        if level:
            theta = subdivide(theta, degree)
        iterations = schedule.iterations[level]
        stage = lambda x, eps: (_minimise(x, required, eps, iterations, schedule.memory,  # noqa: E731
                                          linesearch, schedule.trial_steps), None)
        theta, _ = jax.lax.scan(stage, theta, jnp.asarray(level_temperatures, dtype))
    exact = lambda s: path_derivatives(path, eta, joint_path, s, 2, task)  # noqa: E731
    squared = squared_ratios(theta, exact, *problem)
    T_f = jnp.exp(jnp.max(log_required(squared)))
    s, a1, a2, a3 = (output_grid(x) for x in cell_samples(theta, path.s_f, degree, oversample))
    ratios = group_ratios(squared, T_f, n_cells)
    t = T_f * jnp.linspace(0.0, 1.0, s.shape[0], dtype=dtype)
    return MinTimePhase(t=t, s=s, sdot=a1 / T_f, sddot=a2 / T_f**2, sdddot=a3 / T_f**3, T_f=T_f, ratios=ratios,
                        max_ratio=jnp.max(ratios))


def _warm_theta(path, eta, joint_path, lim, active, degree: int, n_cells: int, n_intervals: int = 2000):
    """A level's ``theta`` from the exact solution of the problem without its jerk limit:
    ``v(tau) = T ds/dt`` at the control points' Greville abscissae ``(j + 1/2 - degree/2) / n_cells``."""
    second_order = tuple(name for name in active if name != "sdddot")
    solution = topp(path, lim, eta, joint_path if "joint_v" in active or "joint_a" in active else None,
                    n_intervals, second_order)
    j = jnp.arange(degree, n_cells, dtype=path.weights.dtype)
    tau = jnp.clip((j + 0.5 - 0.5 * degree) / n_cells, 0.0, 1.0)
    _, sdot, _ = evaluate_at(solution, tau * solution.T_f)
    v = solution.T_f * sdot
    return jnp.log(jnp.maximum(v, 1e-6 * jnp.max(v)))


@functools.partial(programs.jit, static_argnames=("active", "degree", "n_cells", "oversample", "schedule", "batch_dims",
                                             "shared"))
def _solve(path, eta, joint_path, lim, active, degree, n_cells, oversample, schedule, batch_dims, shared):
    """``_solve_single`` vmapped over ``batch_dims`` leading dimensions; ``shared[k]`` marks an
    unbatched argument, which every lane reads (one path table for the batch, not one per lane)."""
    linesearch = schedule.linesearch
    if linesearch == "auto":
        linesearch = "parallel" if batch_dims else "zoom"
    fn = functools.partial(_solve_single, active=active, degree=degree, n_cells=n_cells, oversample=oversample,
                           schedule=schedule, linesearch=linesearch)
    for _ in range(batch_dims):
        fn = jax.vmap(fn, in_axes=tuple(None if one else 0 for one in shared))
    return fn(path, eta, joint_path, lim)


def _solve_in_chunks(problem, batch_shape, lanes: int, shared, **static):
    """``_solve`` over the flattened batch, ``lanes`` problems per vmapped call (the last one padded).

    With ``lanes = 1`` each problem is solved unbatched, with the zoom line search (about 1.2
    objective evaluations a step): a vmap, even of one lane, would take the parallel line search
    (a value per trial step and a gradient), or with ``linesearch="zoom"`` turn its ``cond``
    branches into selects that evaluate both sides.
    """
    size = int(np.prod(batch_shape))
    flatten = lambda x: x.reshape((size,) + x.shape[len(batch_shape):])  # noqa: E731
    flat = [arg if one else jax.tree_util.tree_map(flatten, arg) for arg, one in zip(problem, shared)]
    take = lambda index: [arg if one else jax.tree_util.tree_map(lambda x: x[index], arg)  # noqa: E731
                          for arg, one in zip(flat, shared)]
    chunks = []
    for start in range(0, size, lanes):
        if lanes == 1:
            solved = _solve(*take(start), batch_dims=0, shared=shared, **static)
            chunks.append(jax.tree_util.tree_map(lambda x: x[None], solved))
            continue
        index = np.minimum(np.arange(start, start + lanes), size - 1)
        solved = _solve(*take(index), batch_dims=1, shared=shared, **static)
        chunks.append(jax.tree_util.tree_map(lambda x: x[: size - start], solved))
    out = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *chunks)
    return jax.tree_util.tree_map(lambda x: x.reshape(batch_shape + x.shape[1:]), out)


def solve(path, eta, joint_path, lim: Limits, batch_shape: tuple, shared: tuple, lanes: int | None, concrete: bool,
          **static) -> MinTimePhase:
    """The gradient method of :func:`~gdmp_jax.min_time.min_time_phase` on prepared, broadcast inputs.

    ``shared`` marks the unbatched arguments; ``static`` holds ``active, degree, n_cells,
    oversample, schedule`` (a checked :class:`Schedule`). ``lanes`` problems run side by side
    (default: the whole batch on a GPU/TPU, 1 on the CPU); a concrete batch larger than that is
    solved in chunks, a traced one in one ``vmap``.
    """
    if lanes is None:
        lanes = 1 if jax.default_backend() == "cpu" else max(1, int(np.prod(batch_shape)))
    if concrete and batch_shape and lanes < int(np.prod(batch_shape)):
        return _solve_in_chunks((path, eta, joint_path, lim), tuple(batch_shape), lanes, shared, **static)
    return _solve(path, eta, joint_path, lim, batch_dims=len(batch_shape), shared=shared, **static)
