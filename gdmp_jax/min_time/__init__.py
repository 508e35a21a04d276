"""Minimum-time phase (Sect. 5, eq. 23-26): exact by reachability without jerk, else by gradient descent with optax.

Modules: :mod:`~gdmp_jax.min_time.limits` (:class:`Limits`, :func:`limits`, ``CONSTRAINTS``, the
host checks), :mod:`~gdmp_jax.min_time.ratios` (:class:`MinTimePhase` and the diagnostics),
:mod:`~gdmp_jax.min_time.topp` (the exact second-order reachability solver) and
:mod:`~gdmp_jax.min_time.exact` (it over a batch, sampled in time), and the gradient solver:
:mod:`~gdmp_jax.min_time.spline` (the phase as a B-spline), :mod:`~gdmp_jax.min_time.objective`
(the minimax objective) and :mod:`~gdmp_jax.min_time.gradient` (optax L-BFGS, :class:`Schedule`).
Here: :func:`min_time_phase`, which checks a problem on the host and dispatches it.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax.min_time import exact as _exact
from gdmp_jax.min_time import gradient as _gradient
from gdmp_jax.min_time.exact import GRID_TURN_MAX
from gdmp_jax.min_time.gradient import Schedule
from gdmp_jax.min_time.limits import (CONSTRAINTS, Limits, active_groups, broadcast_problem, check_problem, limits,
                                      shared_inputs)
from gdmp_jax.min_time.ratios import MinTimePhase, binding, derivative_ratios, phase_ratios
from gdmp_jax.path import GeometricPath

__all__ = [
    "CONSTRAINTS", "GRID_TURN_MAX", "Limits", "MinTimePhase", "Schedule", "binding", "derivative_ratios", "limits",
    "min_time_phase", "phase_ratios",
]

METHODS = ("auto", "exact", "gradient")


def min_time_phase(path: GeometricPath, lim: Limits, eta=None, joint_path: GeometricPath | None = None,
                   n_cells: int = 512, oversample: int = 2, degree: int | None = None,
                   schedule: Schedule = Schedule(), lanes: int | None = None, method: str = "auto",
                   n_intervals: int = 2000, orientation=None, angular_v: float = np.inf) -> MinTimePhase:
    """Minimum-time rest-to-rest phase along ``path`` under the limits (eq. 23-26).

    ``method="exact"`` solves the second-order problem (no jerk limit) exactly by reachability
    (:mod:`gdmp_jax.min_time.topp`, on ``n_intervals`` intervals of ``s``); ``"gradient"`` runs
    the optax solver of :mod:`gdmp_jax.min_time.gradient` (any limits, the jerk included);
    ``"auto"`` (default) takes the exact method when no jerk limit is set (traced: when
    ``degree=1``), else the gradient one. With the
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
        the user asked for float64 and cast it), no finite limit, joint limits without a joint path,
        a jerk limit with ``degree = 1``, a non-positive ``s_f``, or bad grid sizes.
    """
    _validation.require_float64("min_time_phase")
    batch_shape = jnp.broadcast_shapes(path.weights.shape[:-2], *(jnp.shape(x) for x in lim[:5]),
                                       *(jnp.shape(x)[:-1] for x in lim[5:]))
    concrete = _validation.is_concrete(lim, path, joint_path, eta)
    degree = check_problem(path, lim, joint_path, degree, concrete)
    exact, angular = _choose_method(method, degree, n_intervals, orientation, angular_v, batch_shape)
    schedule = _check_sizes(degree, n_cells, oversample, schedule)
    active = active_groups(lim, joint_path is not None, concrete)
    shared = shared_inputs(path, joint_path)
    if exact:  # one compiled call from here: the broadcast, the solver, the sampling, the grid check
        x_cap = _exact.angular_cap(orientation, angular_v) if angular else None
        return _exact.solve(path, eta, joint_path, lim, batch_shape=tuple(batch_shape), shared=shared, active=active,
                            n_intervals=int(n_intervals), n_samples=n_cells * oversample + 1, concrete=concrete,
                            x_cap=x_cap)
    lim, eta = broadcast_problem(path, lim, eta, joint_path, tuple(batch_shape))
    return _gradient.solve(path, eta, joint_path, lim, tuple(batch_shape), shared, lanes, concrete, active=active,
                           degree=degree, n_cells=n_cells, oversample=oversample, schedule=schedule)


def _choose_method(method: str, degree: int, n_intervals, orientation, angular_v, batch_shape) -> tuple[bool, bool]:
    """``(exact, angular)``: whether the exact method solves the problem, and whether an
    angular-velocity limit is set; ``ValueError`` where the method cannot take the problem."""
    if method not in METHODS:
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
    return exact, angular


def _check_sizes(degree: int, n_cells: int, oversample: int, schedule: Schedule) -> Schedule:
    """Check the degree, the output grid of ``n_cells * oversample + 1`` samples and the schedule
    (:func:`~gdmp_jax.min_time.gradient.check_schedule`, whichever the method); return the schedule."""
    if degree not in (1, 2):
        raise ValueError(f"degree must be 1 or 2, got {degree}")
    if not 0 < n_cells * oversample <= _validation.MAX_STEPS:
        raise ValueError(f"n_cells * oversample = {n_cells * oversample:,} output samples must lie in "
                         f"[1, {_validation.MAX_STEPS:,}]")
    return _gradient.check_schedule(schedule, n_cells, oversample)
