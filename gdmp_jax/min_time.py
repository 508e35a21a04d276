"""Minimum-time phase (Sect. 5, eq. 23-26): exact by reachability without jerk, else by gradient descent with optax.

Formulation
-----------
The phase is written in normalised time ``tau = t / T_f in [0, 1]`` as

    s(tau) = s_f * int_0^tau v / int_0^1 v,

where ``v >= 0`` is a uniform B-spline with ``n_cells`` cells and positive control points
``c = exp(theta)``; the two end control points (``degree = 1``) or the two at each end
(``degree = 2``) are zero. So ``s(0) = 0``, ``s(T_f) = s_f``, ``sdot = 0`` at both ends and
``sdot >= 0`` hold by construction, and with ``degree = 2`` (chosen whenever a jerk limit is
given) also ``sddot = 0`` at both ends and a bounded jerk. With ``degree = 1`` ``sddot`` is
piecewise constant and jumps at the ends: the infimum of problem (23), which without a jerk
limit is not attained by any profile with ``sddot(0) = 0``.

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

Constraint groups (columns of :attr:`MinTimePhase.ratios`): phase velocity, acceleration and
jerk (24); the norms of the task-space velocity and acceleration of the scaled path ``E y*(s)``
(25); per-coordinate velocity and acceleration of a second path ``q*(s)`` (26): the Panda joint
path of :func:`gdmp_jax.robot.panda.fit_joint_path`, or any vector path with box limits.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gdmp_jax import _validation
from gdmp_jax.hermite import HermiteTable, hermite_table, interpolate
from gdmp_jax.path import GeometricPath, evaluate
from gdmp_jax.phase import Phase

__all__ = [
    "CONSTRAINTS", "Limits", "MinTimePhase", "Schedule", "binding", "derivative_ratios", "limits", "min_time_phase",
    "phase_ratios",
]

CONSTRAINTS = ("sdot", "sddot", "sdddot", "task_v", "task_a", "joint_v", "joint_a")


class Limits(NamedTuple):
    """Limits of eq. (24)-(26); ``inf`` switches one off. Leading batch dimensions allowed.

    Attributes
    ----------
    sdot, sddot, sdddot : (...) phase velocity [m/s], acceleration, jerk (24).
    task_v, task_a : (...) norm of the task-space velocity and acceleration (25).
    joint_v, joint_a : (..., n) per-coordinate velocity and acceleration of the joint path (26).
    """

    sdot: jax.Array
    sddot: jax.Array
    sdddot: jax.Array
    task_v: jax.Array
    task_a: jax.Array
    joint_v: jax.Array
    joint_a: jax.Array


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
    solution of the problem without its jerk limit (:mod:`gdmp_jax.topp`) instead of a constant
    ``v``.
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


class MinTimePhase(NamedTuple):
    """A minimum-time phase on a uniform time grid.

    Attributes
    ----------
    t, s, sdot, sddot, sdddot : (..., M) time and phase derivatives, ``M = n_cells * oversample + 1``.
    T_f : (...) duration.
    ratios : (..., M, 7) each constraint group's largest ratio to its limit (order of ``CONSTRAINTS``).
    max_ratio : (...) the largest of all ratios (1 for a converged, finished solution).
    """

    t: jax.Array
    s: jax.Array
    sdot: jax.Array
    sddot: jax.Array
    sdddot: jax.Array
    T_f: jax.Array
    ratios: jax.Array
    max_ratio: jax.Array

    @property
    def phase(self) -> Phase:
        """The phase as a :class:`~gdmp_jax.phase.Phase` (uniform grid) for :func:`gdmp_jax.dmp.rollout`."""
        return Phase(t=self.t, s=self.s, sdot=self.sdot, sddot=self.sddot)


def limits(sdot=np.inf, sddot=np.inf, sdddot=np.inf, task_v=np.inf, task_a=np.inf, joint_v=np.inf, joint_a=np.inf,
           n_joints: int = 7) -> Limits:
    """Build :class:`Limits`, checking that each is > 0 (``inf`` = off) and at least one is set.

    Raises
    ------
    ValueError
        A limit is NaN or <= 0, or no limit bounds the motion (the minimum time would be 0).
    """
    values = {}
    for name, value in zip(CONSTRAINTS, (sdot, sddot, sdddot, task_v, task_a, joint_v, joint_a)):
        arr = np.asarray(value, dtype=float)
        if np.any(np.isnan(arr)) or np.any(arr <= 0):
            raise ValueError(f"limit {name} must be > 0 (inf switches it off), got {arr.ravel()[np.argmax(~(arr > 0))]:g}")
        if name.startswith("joint") and arr.ndim == 0:
            arr = np.full(n_joints, float(arr))
        values[name] = arr
    if all(np.all(np.isinf(v)) for v in values.values()):
        raise ValueError("no finite limit given: the minimum time is 0 (set at least one of the limits)")
    return Limits(**{name: jnp.asarray(v) for name, v in values.items()})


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


def _cell_samples(theta, s_f, degree: int, oversample: int):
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


def _output_grid(cells, combine=None):
    """(n_cells, oversample + 1, ...) cell samples to the M = n_cells oversample + 1 output samples.

    At an interior knot the output takes the right-hand cell's value, or ``combine`` of both
    one-sided values when given (e.g. ``jnp.maximum`` for constraint ratios).
    """
    inner = cells[:, :-1]
    if combine is not None:
        inner = inner.at[1:, 0].set(combine(inner[1:, 0], cells[:-1, -1]))
    return jnp.concatenate([inner.reshape((-1,) + cells.shape[2:]), cells[-1:, -1]])


def _path_derivatives(path, eta, joint_path, s, order: int, task: bool = True):
    """``[eta y*^(k)(s), q*^(k)(s)]`` for k = 1 .. ``order``: a list of (M, d + n) arrays.

    The task columns are left out when ``task`` is false, the joint columns when ``joint_path``
    is None.
    """
    parts = []
    if task:
        parts.append([eta * x for x in evaluate(path, s, order=order)[1:]])
    if joint_path is not None:
        parts.append(list(evaluate(joint_path, s, order=order)[1:]))
    if not parts:
        return [jnp.zeros(s.shape + (0,), s.dtype)] * order
    return [jnp.concatenate(columns, -1) for columns in zip(*parts)]


def _path_table(path, eta, joint_path, n_knots: int, task: bool) -> HermiteTable:
    """Hermite table of the first and second path derivatives ``[eta y*, q*]``: C = 2 (d + n)."""

    def fn(s):
        d1, d2, d3 = _path_derivatives(path, eta, joint_path, s, 3, task)
        return jnp.concatenate([d1, d2], -1), jnp.concatenate([d2, d3], -1)

    return hermite_table(fn, path.s_f, n_knots)


_ORDERS = {"sdot": 1, "sddot": 2, "sdddot": 3, "task_v": 1, "task_a": 2, "joint_v": 1, "joint_a": 2}


def _squared_ratios(theta, geometry, s_f, n_task: int, lim: Limits, active, degree: int, oversample: int):
    """Squared ratio of every constrained quantity to its limit at each cell sample, for ``T_f = 1``.

    ``geometry(s)`` returns the first and second path derivatives ``[eta y*, q*]`` (M, d + n)
    at the samples (exact, :func:`_path_derivatives`, or from a :func:`_path_table`);
    the first ``n_task`` columns are the task path. ``active`` names the groups to compute.

    Returns
    -------
    dict group -> (n_cells (oversample + 1), k) at the :func:`_cell_samples`: one column for
    the phase limits and the task norms, one per joint for the joint groups (so that the smooth
    maximum sees no inner ``max``).
    """
    s, a1, a2, a3 = (x.reshape(-1) for x in _cell_samples(theta, s_f, degree, oversample))
    first, second = geometry(s)
    velocity = first * a1[:, None]
    acceleration = second * a1[:, None] ** 2 + first * a2[:, None]
    sq = lambda x: jnp.sum(x**2, axis=-1, keepdims=True)  # noqa: E731  (squared norms: smooth where x vanishes)
    columns = {"sdot": lambda: ((a1 / lim.sdot) ** 2)[:, None], "sddot": lambda: ((a2 / lim.sddot) ** 2)[:, None],
               "sdddot": lambda: ((a3 / lim.sdddot) ** 2)[:, None],
               "task_v": lambda: sq(velocity[:, :n_task]) / lim.task_v**2,
               "task_a": lambda: sq(acceleration[:, :n_task]) / lim.task_a**2,
               "joint_v": lambda: (velocity[:, n_task:] / lim.joint_v) ** 2,
               "joint_a": lambda: (acceleration[:, n_task:] / lim.joint_a) ** 2}
    return {name: columns[name]() for name in active}


def _log_required(squared: dict):
    """``log`` of the duration each constrained quantity needs at each cell sample: (N, columns).

    ``squared`` are the :func:`_squared_ratios`; ``T = ratio^(1/p)``. A squared ratio below
    1e-30 never binds (it would ask for ``T_f < 1e-5`` s); the floor keeps the logarithm and its
    gradient finite where a quantity vanishes (path ends).
    """
    return jnp.concatenate([jnp.log(x + 1e-30) / (2 * _ORDERS[name]) for name, x in squared.items()], -1)


def _group_ratios(squared: dict, T_f, n_cells: int):
    """(M, 7) each group's largest ratio to its limit at duration ``T_f`` on the output grid.

    At a knot the larger of the two one-sided values counts; inactive groups read 0.
    """
    some = next(iter(squared.values()))
    zero = jnp.zeros(some.shape[0], some.dtype)
    cells = jnp.stack([jnp.max(jnp.sqrt(squared[name]), -1) / T_f ** _ORDERS[name] if name in squared else zero
                       for name in CONSTRAINTS], -1)
    return _output_grid(cells.reshape(n_cells, -1, len(CONSTRAINTS)), jnp.maximum)


def _subdivide(theta, degree: int):
    """The same B-spline on half the knot spacing (midpoints for degree 1, Chaikin for degree 2)."""
    c = _control_points(theta, degree)
    if degree == 1:
        finer = jnp.stack([c[:-1], 0.5 * (c[:-1] + c[1:])], -1).reshape(-1)[1:]
    else:
        finer = jnp.stack([0.75 * c[:-1] + 0.25 * c[1:], 0.25 * c[:-1] + 0.75 * c[1:]], -1).reshape(-1)[2:-2]
    return jnp.log(finer)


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
    dtype = path.weights.dtype
    temperatures = np.geomspace(schedule.temperature_start, schedule.temperature_end,
                                schedule.levels * schedule.stages_per_level).reshape(schedule.levels, -1)
    coarsest = n_cells // 2 ** (schedule.levels - 1)
    theta = jnp.zeros(coarsest - degree, dtype)
    if schedule.warm_start:
        theta = _warm_theta(path, eta, joint_path, lim, active, degree, coarsest)
    task = "task_v" in active or "task_a" in active
    joint_path = joint_path if "joint_v" in active or "joint_a" in active else None
    table = _path_table(path, eta, joint_path, schedule.knots, task)
    problem = (path.s_f, path.weights.shape[-1] if task else 0, lim, active, degree, oversample)
    interpolated = lambda s: jnp.split(interpolate(table, s), 2, axis=-1)  # noqa: E731
    required = lambda x: _log_required(_squared_ratios(x, interpolated, *problem))  # noqa: E731
    for level, level_temperatures in enumerate(temperatures):
        if level:
            theta = _subdivide(theta, degree)
        iterations = schedule.iterations[level]
        stage = lambda x, eps: (_minimise(x, required, eps, iterations, schedule.memory,  # noqa: E731
                                          linesearch, schedule.trial_steps), None)
        theta, _ = jax.lax.scan(stage, theta, jnp.asarray(level_temperatures, dtype))
    exact = lambda s: _path_derivatives(path, eta, joint_path, s, 2, task)  # noqa: E731
    squared = _squared_ratios(theta, exact, *problem)
    T_f = jnp.exp(jnp.max(_log_required(squared)))
    s, a1, a2, a3 = (_output_grid(x) for x in _cell_samples(theta, path.s_f, degree, oversample))
    ratios = _group_ratios(squared, T_f, n_cells)
    t = T_f * jnp.linspace(0.0, 1.0, s.shape[0], dtype=dtype)
    return MinTimePhase(t=t, s=s, sdot=a1 / T_f, sddot=a2 / T_f**2, sdddot=a3 / T_f**3, T_f=T_f, ratios=ratios,
                        max_ratio=jnp.max(ratios))


def _warm_theta(path, eta, joint_path, lim, active, degree: int, n_cells: int, n_intervals: int = 2000):
    """A level's ``theta`` from the exact solution of the problem without its jerk limit:
    ``v(tau) = T ds/dt`` at the control points' Greville abscissae ``(j + 1/2 - degree/2) / n_cells``."""
    from gdmp_jax.topp import evaluate_at, topp

    second_order = tuple(name for name in active if name != "sdddot")
    solution = topp(path, lim, eta, joint_path if "joint_v" in active or "joint_a" in active else None,
                    n_intervals, second_order)
    j = jnp.arange(degree, n_cells, dtype=path.weights.dtype)
    tau = jnp.clip((j + 0.5 - 0.5 * degree) / n_cells, 0.0, 1.0)
    _, sdot, _ = evaluate_at(solution, tau * solution.T_f)
    v = solution.T_f * sdot
    return jnp.log(jnp.maximum(v, 1e-6 * jnp.max(v)))


@functools.partial(jax.jit, static_argnames=("active", "degree", "n_cells", "oversample", "schedule", "batch_dims",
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


def min_time_phase(path: GeometricPath, lim: Limits, eta=None, joint_path: GeometricPath | None = None,
                   n_cells: int = 512, oversample: int = 2, degree: int | None = None,
                   schedule: Schedule = Schedule(), lanes: int | None = None, method: str = "auto",
                   n_intervals: int = 2000, orientation=None, angular_v: float = np.inf) -> MinTimePhase:
    """Minimum-time rest-to-rest phase along ``path`` under the limits (eq. 23-26).

    ``method="exact"`` solves the second-order problem (no jerk limit) exactly by reachability
    (:mod:`gdmp_jax.topp`, on ``n_intervals`` intervals of ``s``); ``"gradient"`` runs the optax
    solver of this module (any limits, the jerk included); ``"auto"`` (default) takes the exact
    method when no jerk limit is set (traced: when ``degree=1``), else the gradient one. With the
    exact method the output is sampled uniformly in time on ``n_cells * oversample + 1`` points,
    ``sddot`` is piecewise constant and ``sdddot`` is reported as 0 (the jerk is impulsive).

    Parameters
    ----------
    path : GeometricPath ``y*(s)``; a leading batch dimension on its arrays solves a batch.
    lim : Limits (see :func:`limits`); its leading dimensions are the batch dimensions, and
        every other argument is broadcast to them.
    eta : (..., d) scaling ``E`` of eq. (9), (25); default ones.
    joint_path : GeometricPath ``q*(s)`` over the same ``s`` (needed for finite joint limits).
    n_cells : B-spline cells in normalised time. With degree 1 the error in ``T_f`` is first
        order in the cell size (``sddot`` is constant on a cell while the acceleration bound it
        tracks varies): about 0.4 % above TOPP-RA at 512 cells on the Panda joint path.
    oversample : output samples per cell. The limits are enforced at these samples and at both
        one-sided limits at every knot, where ``sddot`` (degree 1) or ``sdddot`` (degree 2)
        jumps; within a cell every constrained quantity is smooth, so between samples the
        excess is second order in the sample spacing.
    degree : 1 (piecewise-constant ``sddot``) or 2 (continuous ``sddot``, bounded jerk);
        default 2 when a jerk limit is finite, else 1. Pass it explicitly under ``jit``.
    schedule : Schedule of the optimiser.
    orientation, angular_v : an OrientationPath ``R*(s)`` (:mod:`gdmp_jax.orientation`) over
        the same ``s`` and a limit [rad/s] on the norm of its angular velocity,
        ``||omega*(s)|| sdot <= angular_v`` (linear in ``sdot^2``, like the task speed of (25));
        the exact method only, unbatched. It is enforced at the grid points.
    lanes : problems solved side by side in one vmapped call; further chunks of ``lanes``
        follow one after another. A vmapped batch takes the parallel line search by default
        (``schedule.linesearch``), which costs a value per trial step (four by default) and a
        gradient against about 1.2 value-and-gradient evaluations for a single problem's zoom
        search, so wide lanes pay off only where the hardware runs them in parallel. Default:
        the whole batch on a GPU/TPU, 1 on the CPU. Ignored when traced (then one ``vmap``).

    Returns
    -------
    MinTimePhase with leading dimensions those of ``lim``.

    Raises
    ------
    ValueError
        JAX without float64 (``jax_enable_x64``; a float32 path is solved in float32 only when
        the user asked for float64 and cast it), no finite limit, joint limits without a joint path, a jerk limit with ``degree = 1``,
        a non-positive ``s_f``, or bad grid sizes.
    """
    _validation.require_float64("min_time_phase")
    batch_shape = jnp.broadcast_shapes(path.weights.shape[:-2], *(jnp.shape(x) for x in lim[:5]),
                                       *(jnp.shape(x)[:-1] for x in lim[5:]))
    concrete = _validation.is_concrete(lim, path, joint_path, eta)
    if concrete:
        joint_limited = np.any(np.isfinite(np.asarray(lim.joint_v))) or np.any(np.isfinite(np.asarray(lim.joint_a)))
        if joint_path is None and joint_limited:
            raise ValueError("joint limits (joint_v, joint_a) are set but no joint_path q*(s) is given")
        if np.any(np.asarray(path.s_f) <= 0):
            raise ValueError(f"path.s_f must be > 0, got {np.min(np.asarray(path.s_f)):g}")
        jerk_limited = bool(np.any(np.isfinite(np.asarray(lim.sdddot))))
        degree = (2 if jerk_limited else 1) if degree is None else degree
        if jerk_limited and degree == 1:
            raise ValueError("a jerk limit (sdddot) needs degree=2: with degree=1 sddot jumps")
    elif degree is None:
        raise ValueError("degree must be given when min_time_phase is traced (1 without a jerk limit, 2 with one)")
    if method not in ("auto", "exact", "gradient"):
        raise ValueError(f"method must be 'auto', 'exact' or 'gradient', got {method!r}")
    if method == "exact" and degree == 2:
        raise ValueError("method='exact' takes no jerk limit (sdddot): use method='gradient' or 'auto'")
    exact = method == "exact" or (method == "auto" and degree == 1)
    angular = orientation is not None and np.isfinite(angular_v)
    if angular and (not exact or batch_shape):
        raise ValueError("an angular-velocity limit needs the exact method (no jerk limit) and one problem (no batch)")
    if angular:
        _validation.positive("angular_v", angular_v)
    if exact and (int(n_intervals) != n_intervals or n_intervals < 2):
        raise ValueError(f"n_intervals must be an integer >= 2, got {n_intervals}")
    if degree not in (1, 2):
        raise ValueError(f"degree must be 1 or 2, got {degree}")
    if not 0 < n_cells * oversample <= _validation.MAX_STEPS:
        raise ValueError(f"n_cells * oversample = {n_cells * oversample:,} output samples must lie in "
                         f"[1, {_validation.MAX_STEPS:,}]")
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
    schedule = schedule._replace(iterations=tuple(iterations), trial_steps=tuple(map(float, schedule.trial_steps)))
    if joint_path is None:
        lim = lim._replace(joint_v=jnp.ones(1), joint_a=jnp.ones(1))
    dtype = path.weights.dtype
    eta = jnp.ones(path.weights.shape[-1], dtype) if eta is None else jnp.asarray(eta, dtype)
    lim = Limits(*(_broadcast(jnp.asarray(x, dtype), batch_shape, core) for x, core in zip(lim, (0,) * 5 + (1, 1))))
    eta = _broadcast(eta, batch_shape, 1)
    # a path without batch dimensions is shared by all lanes, not broadcast: one table per batch
    shared = (path.weights.ndim == 2, False, joint_path is None or joint_path.weights.ndim == 2, False)
    static = {"active": _active_groups(lim, joint_path is not None, concrete), "degree": degree, "n_cells": n_cells,
              "oversample": oversample, "schedule": schedule}
    if exact:
        if concrete:
            _check_grid(path, joint_path, int(n_intervals))
        out = _exact(path, eta, joint_path, lim, batch_dims=len(batch_shape), shared=shared, active=static["active"],
                     n_intervals=int(n_intervals), n_samples=n_cells * oversample + 1,
                     x_cap=_angular_cap(orientation, angular_v) if angular else None)
        if concrete and not np.all(np.asarray(out.T_f) < 1e100):
            raise ValueError("the limits admit no motion along the path (the controllable sets shrink to rest): "
                             "check that every limit is consistent with standing still and moving")
        return out
    if lanes is None:
        lanes = 1 if jax.default_backend() == "cpu" else max(1, int(np.prod(batch_shape)))
    if concrete and batch_shape and lanes < int(np.prod(batch_shape)):
        return _solve_in_chunks((path, eta, joint_path, lim), tuple(batch_shape), lanes, shared, **static)
    return _solve(path, eta, joint_path, lim, batch_dims=len(batch_shape), shared=shared, **static)


#: The largest turn of a path's tangent between two grid points of the exact method, relative
#: to its largest norm: above it the grid cannot resolve the path's curvature.
GRID_TURN_MAX = 0.1


def _check_grid(path: GeometricPath, joint_path, n_intervals: int) -> None:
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


def _angular_cap(orientation, angular_v):
    """``s -> angular_v^2 / ||omega*(s)||^2``, the angular-velocity limit as a bound on ``sdot^2``."""
    from gdmp_jax.orientation import evaluate_orientation

    def cap(s):
        omega2 = jnp.sum(evaluate_orientation(orientation, s)[1] ** 2, axis=-1)
        return jnp.where(omega2 > 1e-20, angular_v**2 / jnp.maximum(omega2, 1e-20), jnp.inf)

    return cap


@functools.partial(jax.jit, static_argnames=("batch_dims", "shared", "active", "n_intervals", "n_samples", "x_cap"))
def _exact(path, eta, joint_path, lim, batch_dims, shared, active, n_intervals, n_samples, x_cap=None) -> MinTimePhase:
    """:func:`gdmp_jax.topp.topp` over the batch (one ``vmap``), sampled uniformly in time."""
    from gdmp_jax.topp import sample_uniform, topp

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


def _active_groups(lim: Limits, has_joint_path: bool, concrete: bool) -> tuple[str, ...]:
    """The constraint groups to evaluate: those with a finite limit somewhere in the batch.

    When traced every group is kept (an ``inf`` limit then gives a ratio of 0); the joint groups
    need a joint path.
    """
    groups = CONSTRAINTS if has_joint_path else CONSTRAINTS[:5]
    if not concrete:
        return groups
    return tuple(name for name in groups if np.any(np.isfinite(np.asarray(getattr(lim, name)))))


def _broadcast(x, batch_shape, core_ndim: int):
    return jnp.broadcast_to(x, batch_shape + jnp.shape(x)[jnp.ndim(x) - core_ndim:])


def derivative_ratios(s, sdot, sddot, sdddot, path: GeometricPath, lim: Limits, eta=None,
                      joint_path: GeometricPath | None = None):
    """(M, 7) ratio of every constraint group to its limit for a phase given with its derivatives.

    Parameters
    ----------
    s, sdot, sddot, sdddot : (M,) the phase and its time derivatives. Other arguments as
    :func:`min_time_phase` (one problem). Groups without a joint path read 0.
    """
    eta = jnp.ones(path.weights.shape[-1], s.dtype) if eta is None else jnp.asarray(eta, s.dtype)
    _, dy, ddy = evaluate(path, s, order=2)
    dy, ddy = eta * dy, eta * ddy
    cols = [jnp.abs(sdot) / lim.sdot, jnp.abs(sddot) / lim.sddot, jnp.abs(sdddot) / lim.sdddot,
            jnp.linalg.norm(dy * sdot[:, None], axis=-1) / lim.task_v,
            jnp.linalg.norm(ddy * sdot[:, None] ** 2 + dy * sddot[:, None], axis=-1) / lim.task_a]
    if joint_path is None:
        cols += [jnp.zeros_like(sdot)] * 2
    else:
        _, dq, ddq = evaluate(joint_path, s, order=2)
        cols += [jnp.max(jnp.abs(dq * sdot[:, None]) / lim.joint_v, -1),
                 jnp.max(jnp.abs(ddq * sdot[:, None] ** 2 + dq * sddot[:, None]) / lim.joint_a, -1)]
    return jnp.stack(cols, -1)


def phase_ratios(t, s, path: GeometricPath, lim: Limits, eta=None, joint_path: GeometricPath | None = None):
    """Constraint ratios of a sampled phase ``s(t)``, by finite differences of ``s`` alone.

    An independent check of a planned phase: ``sdot``, ``sddot``, ``sdddot`` are central finite
    differences of ``s`` on the uniform grid ``t``, not the planner's own derivatives.

    Parameters
    ----------
    t : (M,) uniform time grid. s : (M,) phase. Other arguments as :func:`min_time_phase`
    (one problem, no batch dimensions).

    Returns
    -------
    (M - 4, 7) ratios at the interior samples (order of ``CONSTRAINTS``).
    """
    t, s = np.asarray(t, float), np.asarray(s, float)
    dt = t[1] - t[0]
    sd = (s[3:-1] - s[1:-3]) / (2 * dt)
    sdd = (s[3:-1] - 2 * s[2:-2] + s[1:-3]) / dt**2
    sddd = (s[4:] - 2 * s[3:-1] + 2 * s[1:-3] - s[:-4]) / (2 * dt**3)
    lim = Limits(*(jnp.asarray(x, float) for x in lim))
    ratios = derivative_ratios(*(jnp.asarray(x) for x in (s[2:-2], sd, sdd, sddd)), path, lim, eta, joint_path)
    return np.asarray(ratios, float)


def binding(result: MinTimePhase, threshold: float = 0.99) -> dict:
    """Where each constraint group binds (ratio >= ``threshold``) on one planned phase.

    Returns
    -------
    dict: group name -> ``{"fraction": share of the samples, "intervals_s": [[t_start, t_end], ...]}``
    for the groups that bind somewhere, plus ``"any": share of the samples where some group binds``.
    """
    t, ratios = np.asarray(result.t), np.asarray(result.ratios)
    active = ratios >= threshold
    out = {}
    for k, name in enumerate(CONSTRAINTS):
        if not active[:, k].any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], active[:, k].astype(int), [0]])))
        intervals = [[float(t[a]), float(t[b - 1])] for a, b in zip(edges[::2], edges[1::2])]
        out[name] = {"fraction": float(active[:, k].mean()), "intervals_s": intervals}
    out["any"] = float(active.any(axis=1).mean())
    return out
