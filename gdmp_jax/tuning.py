"""Gradient tuning of the admittance (m, b) through the differentiable closed loop (Sect. 7.2).

The paper tunes ``m`` and ``b`` by hand from user trials and a margin map. Here the choice is
an optimisation over a batch of humans, delays and tasks (domain randomisation)::

    J(m, b) = w_effort  mean ||F_h||                 (user effort)
            + w_time    mean progress_lag            (smooth stand-in for the completion time)
            + w_osc     mean sdot_RMSD               (oscillation)
            + w_margin  mean max(0, PM_floor - PM)^2 (phase margin of eq. 41 below the floor)

``(m, b) = exp(theta)`` stay positive; ``theta`` is optimised with optax (Adam). The gradient is
``jax.grad`` through the ``lax.scan`` of :func:`gdmp_jax.loop.simulate` (reverse mode, the scan
body rematerialised), with the pure-JAX robot by default. A robot must be differentiable (its
``differentiable`` attribute): through MJX (``robot=PandaRobot``) reverse mode works with the
constraint solver off (free space, no joint-limit constraints; with the solver on, its
while-loop cannot be reverse-differentiated, and MuJoCo Warp has no reverse mode); it agrees
with finite differences but compiles and runs far slower, so it is not the default.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gdmp_jax import programs
from gdmp_jax.loop.params import (
    Admittance,
    LoopConfig,
    LoopParams,
    loop_params,
    validate_params,
)
from gdmp_jax.loop.scan import run
from gdmp_jax.path import GeometricPath
from gdmp_jax.sharding import spread_batch
from gdmp_jax.stability import margins

__all__ = ["Weights", "TuningResult", "humans_by_delays", "admittance_objective", "minimise_log", "tune_admittance", "grid_search"]


class Weights(NamedTuple):
    """Weights of the terms of the objective and the phase-margin floor [deg]."""

    effort: float = 0.1
    time: float = 1.0
    oscillation: float = 10.0
    margin: float = 0.1
    pm_floor: float = 30.0


class TuningResult(NamedTuple):
    """``m, b``: the tuned admittance; ``objective``: J there; ``history``: (steps, 3) rows
    of (m, b, J) along the optimisation; ``evaluations``: objective+gradient evaluations."""

    m: float
    b: float
    objective: float
    history: np.ndarray
    evaluations: int


def humans_by_delays(path: GeometricPath, humans, delays, **task) -> LoopParams:
    """A tuning batch: every human ``(K_h, B_h)`` with every delay, each loop its own tremor seed.

    Parameters
    ----------
    humans : (H, 2) stiffness [N/m] and damping [N s/m]. delays : (D,) robot delays [s].
    **task : further :func:`~gdmp_jax.loop.loop_params` arguments (speed, s_stop, tremor, ...).
    """
    humans = np.asarray(humans, dtype=float).reshape(-1, 2)
    delays = np.asarray(delays, dtype=float).ravel()
    h, d = np.meshgrid(np.arange(len(humans)), np.arange(len(delays)), indexing="ij")
    return loop_params(path, k_h=humans[h.ravel(), 0], b_h=humans[h.ravel(), 1], t0=delays[d.ravel()],
                       seed=np.arange(h.size), **task)


def admittance_objective(
    path: GeometricPath, batch: LoopParams, config: LoopConfig, weights: Weights = Weights(), robot=None
) -> Callable:
    """``J(log_mb)`` for a batch of loops (leading axis); its ``admittance`` group is ignored.

    Returns a pure function of ``log_mb (2,)`` that ``jit``, ``grad`` and ``vmap`` apply to. The
    batch is spread over all local devices (:func:`gdmp_jax.sharding.spread_batch`). ``robot``
    is passed to :func:`~gdmp_jax.loop.simulate` (e.g. a :class:`~gdmp_jax.robot.panda.PandaRobot`)
    and must be differentiable (``robot.differentiable``; robots without the attribute are taken to be).
    The batch is checked here, once.
    """
    validate_params(batch, config)
    if not getattr(robot, "differentiable", True):
        raise ValueError(f"robot {getattr(robot, 'name', type(robot).__name__)!r} is not differentiable: gradients "
                         "through the Panda need PandaRobot(impl='jax', joint_limits=False): MuJoCo Warp has no "
                         "reverse mode, nor has MJX's constraint solver")

    def objective(log_mb):
        m, b = jnp.exp(log_mb[0]), jnp.exp(log_mb[1])
        params, weight = spread_batch(batch)  # over all local devices
        adm = params.admittance
        params = params._replace(admittance=Admittance(m=jnp.full_like(adm.m, m), b=jnp.full_like(adm.b, b)))
        out = jax.vmap(lambda p: run(path, p, config, robot=robot, remat=True))(params)
        pm = margins(m, b, params.robot.t0, params.human.k_h, params.human.b_h).phase_margin
        shortfall = jnp.maximum(weights.pm_floor - jnp.where(jnp.isfinite(pm), pm, 180.0), 0.0)
        mean = lambda x: jnp.sum(weight * x) / jnp.sum(weight)  # noqa: E731
        return (
            weights.effort * mean(out.effort)
            + weights.time * mean(out.progress_lag)
            + weights.oscillation * mean(out.sdot_rmsd)
            + weights.margin * mean(shortfall**2)
        )

    return objective


def minimise_log(objective: Callable, start, steps: int = 60, learning_rate: float = 0.1, progress: bool = False, bounds=None):
    """Projected Adam (cosine-decayed step) on ``objective(theta)`` from ``theta = log(start)``; returns the best point seen.

    ``bounds`` : optional ``(k, 2)`` box on ``exp(theta)``; after each step ``theta`` is clipped to it.

    Returns
    -------
    theta_best : (k,) array; history : (steps + 1, k + 1) rows of (exp(theta), J).
    """
    theta = jnp.log(jnp.asarray(start, dtype=float))
    low, high = (-jnp.inf, jnp.inf) if bounds is None else jnp.log(jnp.asarray(bounds, dtype=float)).T
    optimiser = optax.adam(optax.cosine_decay_schedule(learning_rate, max(steps, 1), alpha=0.05))
    state = optimiser.init(theta)

    def step(theta, state):  # J, its gradient and the projected Adam step: one program
        value, grad = jax.value_and_grad(objective)(theta)
        updates, new_state = optimiser.update(grad, state)
        return value, grad, jnp.clip(optax.apply_updates(theta, updates), low, high), new_state

    step = programs.jit(step)  # stored, where an entry point keeps programs
    rows, best = [], (np.inf, theta)
    steps_iter = range(steps + 1)
    if progress:
        from tqdm.auto import tqdm

        steps_iter = tqdm(steps_iter, desc="tuning", unit="step")
    for _ in steps_iter:
        value, grad, new_theta, state = step(theta, state)
        if not (np.isfinite(float(value)) and np.all(np.isfinite(np.asarray(grad)))):
            raise ValueError(f"the objective or its gradient is not finite at {np.exp(np.asarray(theta)).tolist()}")
        rows.append([*np.exp(np.asarray(theta)).tolist(), float(value)])
        if float(value) < best[0]:
            best = (float(value), theta)
        theta = new_theta  # the last step's update is not taken
    return best[1], np.asarray(rows)


def tune_admittance(
    path: GeometricPath,
    batch: LoopParams,
    config: LoopConfig,
    weights: Weights = Weights(),
    start=(2.0, 17.0),
    steps: int = 60,
    learning_rate: float = 0.1,
    progress: bool = False,
    bounds=((0.2, 4.0), (1.7, 34.0)),
) -> TuningResult:
    """Tune (m, b) by gradient descent on :func:`admittance_objective` (optax Adam).

    Parameters
    ----------
    path : GeometricPath. batch : LoopParams with a leading batch axis (humans, delays, tasks).
    config : LoopConfig. weights : Weights. start : initial (m, b), default the paper's (2, 17).
    steps : Adam steps. learning_rate : step size in log-space.
    bounds : box on (m, b), default the paper's swept ranges m in [0.2, 4], b in [1.7, 34].
    """
    if bounds is not None and not all(lo <= x <= hi for x, (lo, hi) in zip(start, bounds)):
        raise ValueError(f"start={tuple(start)} lies outside bounds={tuple(map(tuple, bounds))}")
    objective = admittance_objective(path, batch, config, weights)
    theta, history = minimise_log(objective, start, steps, learning_rate, progress, bounds)
    m, b = np.exp(np.asarray(theta))
    # J at the best point is the history's least value (the compiled evaluation that chose it):
    # evaluating the objective once more, outside jit, would cost a second lowering of the loops
    return TuningResult(float(m), float(b), float(np.min(history[:, -1])), history, steps + 1)


def grid_search(objective: Callable, m_values, b_values, progress: bool = False):
    """Brute force: ``J`` on the product of ``m_values x b_values`` (one batched evaluation per row).

    Returns
    -------
    values : (len(m), len(b)) objective; best : (m, b) of the smallest value.
    """
    rows = jax.jit(jax.vmap(objective))
    b_log = jnp.log(jnp.asarray(b_values, dtype=float))
    m_iter = list(m_values)
    if progress:
        from tqdm.auto import tqdm

        m_iter = tqdm(m_iter, desc="grid", unit="row")
    values = np.stack([np.asarray(rows(jnp.stack([jnp.full_like(b_log, np.log(m)), b_log], axis=1))) for m in m_iter])
    i, j = np.unravel_index(np.argmin(values), values.shape)
    return values, (float(m_values[i]), float(b_values[j]))
