"""The rollout: the transformation system (31) of a primitive along a timing law, one ``lax.scan``.

The timing law advances first over each step (it reads the state at the step's start); the
:class:`~gdmp_jax.primitives._integrators.Integrator` then integrates ``(y, y')`` with the phase
at the step's start and end.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp

from gdmp_jax import programs
from gdmp_jax.primitives._base import (
    LawInputs,
    Primitive,
    Task,
    TimingLaw,
    Trajectory,
    acceleration,
)
from gdmp_jax.primitives._integrators import Integrator, integrator

__all__ = ["rollout"]


def _forces(force, n_points: int, dtype):
    """The force at each step's start and end, ``(n - 1, d)`` each, and ``at``: the term to add.

    Without a force both are of zero width, added as 0 (no work in the scan).
    """
    if force is None:
        return (jnp.zeros((n_points - 1, 0), dtype),) * 2, (lambda f: 0.0 if f.shape[-1] == 0 else f)
    force = jnp.asarray(force, dtype)
    return (force[:-1], force[1:]), (lambda f: f)


def _phase_stepper(law: TimingLaw, n_points: int, dt, d: int, dtype, forces, at):
    """The scanned inputs ``xs`` and ``advance(state, k, y, ydot, ref, x) -> (state, phase)``.

    An open-loop law with a table is scanned over (same values, no gather per step); any other
    is stepped with the step's :class:`LawInputs`.
    """
    if law.table is not None:
        def column(v):
            v = jnp.asarray(v, dtype)
            return jnp.broadcast_to(v if v.ndim == 0 else v[:n_points], (n_points,))

        tab = jax.tree.map(column, law.table)
        xs = (jax.tree.map(lambda v: v[:-1], tab), jax.tree.map(lambda v: v[1:], tab), *forces)
        return xs, lambda state, k, y, ydot, ref, x: (state, x[1])
    steps = jnp.arange(n_points - 1)
    zero_force = jnp.zeros(d, dtype)

    def advance(state, k, y, ydot, ref, x):
        f = zero_force + at(x[2])
        new_state = law.step(state, LawInputs(t=k * dt, y=y, ydot=ydot, reference=ref, force=f), dt)
        return new_state, law.phase(new_state)

    return (steps, steps, *forces), advance


def _scan_step(reference: Callable, accel: Callable, advance: Callable, method: Integrator, dt, final_only: bool):
    """The scan's body over the carry ``(y, ydot, law state, phase, k, reference or None)``."""

    def step(carry, x):
        y, ydot, state, ph0, k, kept = carry
        ref0 = kept if method.keeps_reference else reference(ph0)
        new_state, ph1 = advance(state, k, y, ydot, ref0, x)
        new_y, new_ydot, ref1 = method.step(reference, accel, y, ydot, ph0, ph1, ref0, x[2], x[3], dt)
        out = None if final_only else (new_y, new_ydot, ph1)
        return (new_y, new_ydot, new_state, ph1, k + 1, ref1), out

    return step


def _assemble(final, history, phase0, y0, ydot0, force, n_points: int, dt, dtype, final_only: bool):
    """The time points, states, phases and forces of the trajectory from the scan's output."""
    if final_only:
        phases = jax.tree.map(lambda v: v[None], final[3])
        t = (n_points - 1) * dt * jnp.ones(1, dtype)
        forces = jnp.zeros((1, 0), dtype) if force is None else force[-1:]
        return t, final[0][None], final[1][None], phases, forces
    phases = jax.tree.map(lambda a, h: jnp.concatenate([a[None], h]), phase0, history[2])
    y = jnp.concatenate([y0[None], history[0]])
    ydot = jnp.concatenate([ydot0[None], history[1]])
    forces = jnp.zeros((n_points, 0), dtype) if force is None else force
    return dt * jnp.arange(n_points, dtype=dtype), y, ydot, phases, forces


def rollout(primitive: Primitive, params, law: TimingLaw, n_points: int, dt, task: Task | None = None, *, force=None,
            coupling: Callable | None = None, method: Integrator | str = "rk4", final_only: bool = False,
            unroll: int = 1, initial=None) -> Trajectory:
    """Integrate the transformation system (31) of ``primitive`` along ``law``, one ``lax.scan``.

    Parameters
    ----------
    primitive, params : the primitive and its fitted parameters.
    law : TimingLaw. n_points : number of time points (``n_points - 1`` steps). dt : step [s].
    task : Task; default the demonstrated one.
    force : optional (n_points, d) external force per unit mass at the time points.
    coupling : optional ``y (d,) -> (d,)`` acceleration (e.g. obstacles, Fig. 3c).
    method : an :class:`~gdmp_jax.primitives._integrators.Integrator` or its name, ``"rk4"``
        (:data:`RK4`) or ``"euler"`` (:data:`SemiImplicitEuler`).
    final_only : return only the final point (arrays ``(1,)`` and ``(1, d)``).
    unroll : loop unrolling of the scan (speed only).
    initial : (d,) ``y(0)``; default ``task.start``.

    Returns
    -------
    Trajectory starting at ``y(0) = initial``, ``y'(0) = y_ref'(0)``.
    """
    method = integrator(method)
    n_points = int(n_points)
    if n_points < 2:
        raise ValueError(f"n_points must be >= 2, got {n_points}")
    task = primitive.demonstrated(params) if task is None else Task(jnp.asarray(task.start), jnp.asarray(task.goal))
    primitive.check_task(params, task)
    integrate = programs.jit(functools.partial(_integrate, primitive, law, coupling, method, n_points, final_only, unroll))
    return integrate(params, task, force, initial, dt)


def _integrate(primitive: Primitive, law: TimingLaw, coupling, method: Integrator, n_points: int, final_only: bool,
               unroll: int, params, task: Task, force, initial, dt) -> Trajectory:
    """The rollout of :func:`rollout` from checked arguments: one program (stored where an entry
    point keeps programs, :mod:`gdmp_jax.programs`)."""
    reference = lambda ph: primitive.reference(params, ph, task)  # noqa: E731
    d, dtype = task.start.shape[-1], task.start.dtype
    dt = jnp.asarray(dt, dtype)
    couple = (lambda y: 0.0) if coupling is None else coupling  # noqa: E731
    forces, at = _forces(force, n_points, dtype)

    def accel(ref, y, ydot, f):
        return acceleration(ref, y, ydot, at(f) + couple(y))

    xs, advance = _phase_stepper(law, n_points, dt, d, dtype, forces, at)
    state0 = law.init()
    phase0 = law.phase(state0)
    ref0 = reference(phase0)
    y0, ydot0 = (task.start if initial is None else jnp.asarray(initial, dtype)), ref0.ydot
    carry0 = (y0, ydot0, state0, phase0, jnp.int32(0), ref0 if method.keeps_reference else None)
    final, history = jax.lax.scan(_scan_step(reference, accel, advance, method, dt, final_only), carry0, xs,
                                  unroll=unroll)
    t, y, ydot, phases, all_forces = _assemble(final, history, phase0, y0, ydot0, force, n_points, dt, dtype,
                                               final_only)
    refs = jax.vmap(reference)(phases)
    yddot = jax.vmap(accel)(refs, y, ydot, all_forces)
    return Trajectory(t=t, y=y, ydot=ydot, yddot=yddot, x=phases.x)
