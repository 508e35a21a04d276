"""The GDMP as a primitive: the arc-length path of spatial sampling (Alg. 1, eq. 10-16).

The reference is the scaled path ``y_ref(s) = g + E (y*(s) - g_r)`` with ``y_ref' = E y*' s'``
and ``y_ref'' = E (y*'' s'^2 + y*' s'')`` (eq. 12, 14); the transformation system has
``K = A B`` and ``D = A`` (eq. 15, 28). Its own clock is the demonstration's smoothed timing law
``gamma(t)`` (:func:`gdmp_jax.phase.original_phase`); any other timing law drives it too.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax.path import GeometricPath, evaluate
from gdmp_jax.primitives._base import PhaseState, Primitive, Reference, Task, step_count
from gdmp_jax.primitives.timing import tabulated
from gdmp_jax.scaling import Gains, default_gains, scaling

__all__ = ["path_reference", "path_task", "check_path_task", "stretched_law", "path_primitive", "gdmp_primitive"]


def path_reference(path: GeometricPath, phase: PhaseState, task: Task, stiffness, damping) -> Reference:
    """The scaled path at ``phase`` (eq. 9, 12, 14): shared by every path-based primitive.

    ``E = (g - y0) / (g_r - y0_r)`` per axis (:func:`gdmp_jax.dmp.scaling`); the RDMP's ``K_s``
    is the same matrix.
    """
    eta = scaling(path, task.start, task.goal)
    y, dy, ddy = evaluate(path, phase.x, order=2)
    tangent = eta * dy
    return Reference(
        y=task.goal + eta * (y - path.goal),
        ydot=tangent * phase.xdot,
        yddot=eta * (ddy * phase.xdot**2 + dy * phase.xddot),
        stiffness=jnp.broadcast_to(stiffness, y.shape),
        damping=jnp.broadcast_to(damping, y.shape),
        tangent=tangent,
    )


def path_task(path: GeometricPath) -> Task:
    """The demonstrated start and goal of a path."""
    return Task(start=path.start, goal=path.goal)


def check_path_task(path: GeometricPath, task: Task) -> None:
    """Host-side check that ``eta`` is defined (raises ``ValueError``; skipped under ``jit``)."""
    scaling(path, task.start, task.goal)


def stretched_law(t_demo, x_demo, duration_demo, dt, duration=None, settle: float = 0.0, dtype=None):
    """A tabulated law from a phase known at times ``t_demo``, time-scaled to ``duration``.

    Parameters
    ----------
    t_demo, x_demo : (n,) the phase on a uniform grid of step ``t_demo[1] - t_demo[0]``.
    duration_demo : the demonstrated duration; ``duration`` the wanted one (default the same).
    settle : extra seconds at the final phase, at rest.

    Returns
    -------
    (TimingLaw, n_points).
    """
    factor = 1.0 if duration is None else float(duration) / float(duration_demo)
    length = float(t_demo[-1] - t_demo[0]) * factor + settle
    n_points = step_count(length, dt)
    t = jnp.arange(n_points, dtype=dtype) * dt
    source = (jnp.asarray(t_demo) - t_demo[0]) * factor
    x = jnp.interp(t, source, jnp.asarray(x_demo, dtype))
    xdot = jnp.gradient(x, dt)
    return tabulated(x, xdot, jnp.gradient(xdot, dt)), n_points


def path_primitive(gains: Gains) -> Primitive:
    """The GDMP reference over a bare :class:`~gdmp_jax.path.GeometricPath` (no fit, no clock):
    what :func:`gdmp_jax.dmp.rollout` drives with a given phase."""
    return Primitive(
        name="gdmp",
        fit=None,
        reference=lambda path, phase, task: path_reference(path, phase, task, gains.alpha * gains.beta, gains.alpha),
        clock=None,
        demonstrated=path_task,
        check_task=check_path_task,
        reversible=True,
        params_type=GeometricPath,
    )


def gdmp_primitive(gains: Gains | None = None) -> Primitive:
    """The GDMP primitive with transformation gains ``gains`` (default alpha = 40, beta = 10)."""
    from gdmp_jax.io import GDMPModel, fit_model
    from gdmp_jax.phase import original_phase

    on_path = path_primitive(default_gains(3) if gains is None else gains)

    def clock(model, task, dt, duration=None, settle: float = 0.0):
        # Host arrays: the grid length is read off the samples, also when called under jit.
        phase = original_phase(jax.tree.map(np.asarray, model.samples), dt=dt)
        n = int(phase.s.shape[0])
        if duration is None and settle == 0.0:
            return tabulated(phase.s, phase.sdot, phase.sddot), n
        return stretched_law(np.arange(n) * dt, phase.s, (n - 1) * dt, dt, duration, settle, dtype=phase.s.dtype)

    return Primitive(
        name="gdmp",
        fit=lambda t, y, delta=0.006, n_basis=22, append_last=False: fit_model(t, y, delta, n_basis, append_last),
        reference=lambda model, phase, task: on_path.reference(model.path, phase, task),
        clock=clock,
        demonstrated=lambda model: path_task(model.path),
        check_task=lambda model, task: check_path_task(model.path, task),
        reversible=True,
        params_type=GDMPModel,
    )
