"""The GDMP transformation system (eq. 9, 13-16, 28) and its integrators.

Per axis, with ``A = diag(alpha)``, ``B = diag(beta)`` and ``E = diag(eta)``::

    y'' + A y' + A B (y - g) = E [y*'' sdot^2 + y*' sddot + A y*' sdot + A B (y* - g_r)]
                               + C(y) + F_h                                    (15), (28)

``C`` is a coupling term (the repulsive potential of spherical obstacles, Fig. 3c) and
``F_h`` an external force per unit mass (the human of eq. 28). Writing
``y_ref(s) = g + E (y*(s) - g_r)`` the system is ``e'' + A e' + A B e = C + F_h`` for the error
``e = y - y_ref`` (eq. 31): without coupling and force the output is exactly the scaled path,
up to the integration error.

The scaling ``eta`` of eq. (9) is per axis (:mod:`gdmp_jax.scaling`). :func:`rollout` is the
generic rollout of :mod:`gdmp_jax.primitives` with the GDMP primitive and a tabulated phase.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from gdmp_jax.path import GeometricPath, evaluate
from gdmp_jax.phase import Phase
from gdmp_jax.primitives import rollout as primitive_rollout
from gdmp_jax.primitives.gdmp import path_primitive
from gdmp_jax.primitives.timing import tabulated
from gdmp_jax.primitives._base import Task, Trajectory
from gdmp_jax.scaling import Gains, default_gains, scaled_path, scaled_path_table, scaling

__all__ = [
    "Gains",
    "SphereObstacles",
    "Trajectory",
    "default_gains",
    "scaling",
    "scaled_path",
    "scaled_path_table",
    "reference",
    "obstacle_acceleration",
    "rollout",
]


class SphereObstacles(NamedTuple):
    """Spherical obstacles with a repulsive potential (Fig. 3c).

    Attributes
    ----------
    centres : (K, d) sphere centres [m]. radii : (K,) radii [m].
    gain : scalar strength [m^3/s^2]. influence : scalar distance from the surface beyond
        which the potential vanishes [m].
    """

    centres: jax.Array
    radii: jax.Array
    gain: jax.Array
    influence: jax.Array


def reference(path: GeometricPath, s, sdot, sddot, eta, goal):
    """The scaled path ``y_ref = g + E (y*(s) - g_r)`` and its time derivatives (eq. 12, 14).

    Parameters
    ----------
    s, sdot, sddot : (...) phase. eta, goal : (d,).

    Returns
    -------
    y_ref, ydot_ref, yddot_ref : (..., d); also ``dy_ref/ds = E y*'(s)`` as a fourth output.
    """
    y_ref, dy, ddy = scaled_path(path, s, eta, goal, order=2)
    sdot, sddot = sdot[..., None], sddot[..., None]
    return y_ref, dy * sdot, ddy * sdot**2 + dy * sddot, dy


def obstacle_acceleration(obstacles: SphereObstacles | None, y) -> jax.Array:
    """Repulsive acceleration ``-grad U`` of the FIRAS potential around each sphere.

    ``U = gain/2 (1/rho - 1/rho_0)^2`` for a distance ``rho`` from the surface below the
    influence distance ``rho_0``, else 0. ``rho`` is floored at 1e-6 m so the term stays finite.

    Parameters
    ----------
    y : (d,) position. Returns (d,).
    """
    if obstacles is None:
        return jnp.zeros_like(y)
    offset = y - obstacles.centres
    dist = jnp.linalg.norm(offset, axis=-1)
    direction = offset / jnp.maximum(dist, 1e-12)[:, None]
    rho = jnp.maximum(dist - obstacles.radii, 1e-6)
    magnitude = obstacles.gain * (1.0 / rho - 1.0 / obstacles.influence) / rho**2
    magnitude = jnp.where(rho < obstacles.influence, magnitude, 0.0)
    return jnp.sum(magnitude[:, None] * direction, axis=0)


def rollout(
    path: GeometricPath,
    phase: Phase,
    start=None,
    goal=None,
    *,
    gains: Gains | None = None,
    obstacles: SphereObstacles | None = None,
    external=None,
    method: str = "rk4",
    final_only: bool = False,
    unroll: int = 1,
) -> Trajectory:
    """Integrate the transformation system (15)/(28) along a given phase, as one ``lax.scan``.

    :func:`gdmp_jax.primitives.rollout` with the GDMP primitive of ``path`` and the phase as a
    tabulated timing law. The forcing term is evaluated inside the scan, step by step, so memory
    is O(n_steps * d) for the trajectory (O(d) with ``final_only``), never O(n_steps * n_basis).

    Parameters
    ----------
    path : GeometricPath of one demonstration (``jax.vmap`` for batches).
    phase : Phase with arrays ``(n,)`` on a uniform grid.
    start, goal : (d,) new start ``y(0)`` and goal ``g``; default the demonstrated ones.
    gains : Gains; default :func:`default_gains`.
    obstacles : optional SphereObstacles coupling term.
    external : optional (n, d) external force per unit mass ``F_h`` of eq. (28).
    method : ``"rk4"`` (classical Runge-Kutta; the phase and ``F_h`` are linearly interpolated
        at the half steps) or ``"euler"`` (semi-implicit Euler: velocity first, then position).
    final_only : return only the final state (arrays of shape ``(1,)`` and ``(1, d)``).
    unroll : loop unrolling of the scan (a speed knob; results do not change).

    Returns
    -------
    Trajectory with ``t = phase.t``; ``y(0) = start`` and ``ydot(0) = E y*'(s_0) sdot_0``.
    """
    d = path.weights.shape[-1]
    task = Task(start=path.start if start is None else jnp.asarray(start), goal=path.goal if goal is None else jnp.asarray(goal))
    coupling = None if obstacles is None else (lambda y: obstacle_acceleration(obstacles, y))
    traj = primitive_rollout(
        path_primitive(default_gains(d) if gains is None else gains), path, tabulated(phase.s, phase.sdot, phase.sddot),
        phase.s.shape[-1], phase.t[1] - phase.t[0], task, force=external, coupling=coupling, method=method,
        final_only=final_only, unroll=unroll,
    )
    return traj._replace(t=phase.t[-1:] if final_only else phase.t)
