"""The GDMP transformation system (eq. 9, 13-16, 28) and its integrators.

Per axis, with ``A = diag(alpha)``, ``B = diag(beta)`` and ``E = diag(eta)``::

    y'' + A y' + A B (y - g) = E [y*'' sdot^2 + y*' sddot + A y*' sdot + A B (y* - g_r)]
                               + C(y) + F_h                                    (15), (28)

``C`` is a coupling term (the repulsive potential of spherical obstacles, Fig. 3c) and
``F_h`` an external force per unit mass (the human of eq. 28). Writing
``y_ref(s) = g + E (y*(s) - g_r)`` the system is ``e'' + A e' + A B e = C + F_h`` for the error
``e = y - y_ref`` (eq. 31): without coupling and force the output is exactly the scaled path,
up to the integration error.

The scaling ``eta`` of eq. (9) is per axis. An axis whose demonstration does not move from
start to goal (``|g_r - y_r(0)| <= tol``) cannot be scaled: if the new start and goal are also
equal on that axis, ``eta = 1`` there (the path keeps its shape, shifted); if they differ,
:func:`scaling` raises ``ValueError`` (under ``jit`` the fallback ``eta = 1`` is used).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax.hermite import HermiteTable, hermite_table
from gdmp_jax.path import GeometricPath, evaluate
from gdmp_jax.phase import Phase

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


class Gains(NamedTuple):
    """Per-axis gains ``alpha`` and ``beta`` of the transformation system, shape ``(d,)``."""

    alpha: jax.Array
    beta: jax.Array


def default_gains(d: int = 3, alpha: float = 40.0, beta: float | None = None) -> Gains:
    """Critically damped gains: ``alpha = 40``, ``beta = alpha / 4`` on every axis."""
    beta = alpha / 4.0 if beta is None else beta
    if alpha <= 0 or beta <= 0:
        raise ValueError(f"alpha and beta must be > 0, got alpha={alpha}, beta={beta}")
    return Gains(alpha=jnp.full(d, float(alpha)), beta=jnp.full(d, float(beta)))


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


class Trajectory(NamedTuple):
    """Output of :func:`rollout`: ``t (n,)``, ``y, ydot, yddot (n, d)``."""

    t: jax.Array
    y: jax.Array
    ydot: jax.Array
    yddot: jax.Array


def scaling(path: GeometricPath, start, goal, tol: float = 1e-9) -> jax.Array:
    """Per-axis scaling ``eta = (g - y(0)) / (g_r - y_r(0))`` of eq. (9).

    Parameters
    ----------
    path : GeometricPath. start, goal : (..., d) new start ``y(s(0))`` and goal ``g``.
    tol : an axis with ``|g_r - y_r(0)| <= tol`` is degenerate (see the module docstring).

    Returns
    -------
    eta : (..., d).
    """
    if _validation.is_concrete(path.start, path.goal, start, goal):
        wanted_np = _validation.as_finite("goal", goal) - _validation.as_finite("start", start)
        bad = (np.abs(np.asarray(path.goal) - np.asarray(path.start)) <= tol) & (np.abs(wanted_np) > tol)
        if np.any(bad):
            index = tuple(np.argwhere(bad)[0])
            raise ValueError(
                f"goal - start = {wanted_np[index]:g} on axis {index[-1]}, "
                f"but the demonstration has g_r = y_r(0) there: the scaling eta (eq. 9) is undefined"
            )
    demo = path.goal - path.start
    wanted = jnp.asarray(goal) - jnp.asarray(start)
    degenerate = jnp.abs(demo) <= tol
    return jnp.where(degenerate, 1.0, wanted / jnp.where(degenerate, 1.0, demo))


def scaled_path(path: GeometricPath, s, eta, goal, order: int = 2) -> tuple[jax.Array, ...]:
    """The scaled path ``y_ref(s) = g + E (y*(s) - g_r)`` and its s-derivatives ``E y*^(k)(s)`` (eq. 14).

    Parameters
    ----------
    s : (...) phase. eta, goal : (d,). order : highest derivative, 0 to 3.

    Returns
    -------
    tuple of ``order + 1`` arrays of shape ``(..., d)``.
    """
    values = evaluate(path, s, order=order)
    return (goal + eta * (values[0] - path.goal),) + tuple(eta * v for v in values[1:])


def scaled_path_table(path: GeometricPath, eta, goal, n_knots: int = 1024) -> HermiteTable:
    """:func:`scaled_path` to second order as a cubic Hermite table (:mod:`gdmp_jax.hermite`).

    Columns ``[y_ref, E y*', E y*'']`` (3 d), for inner loops that evaluate one path at many
    phases; read back with ``jnp.split(interpolate(table, s), 3, axis=-1)``.
    """

    def fn(s):
        y_ref, dy, ddy, dddy = scaled_path(path, s, eta, goal, order=3)
        return jnp.concatenate([y_ref, dy, ddy], -1), jnp.concatenate([dy, ddy, dddy], -1)

    return hermite_table(fn, path.s_f, n_knots)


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


def _drive(path, s, sdot, sddot, eta, goal, gains):
    """The part of the right-hand side of (15) that depends on time only: ``A B g + E f*(s)``."""
    y, dy, ddy = evaluate(path, s, order=2)
    sdot, sddot = sdot[..., None], sddot[..., None]
    a, ab = gains.alpha, gains.alpha * gains.beta
    forcing = ddy * sdot**2 + dy * sddot + a * dy * sdot + ab * (y - path.goal)
    return ab * goal + eta * forcing


def _midpoint(x):
    return 0.5 * (x[1:] + x[:-1])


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

    The forcing term is evaluated inside the scan, step by step, so memory is
    O(n_steps * d) for the trajectory (O(d) with ``final_only``), never O(n_steps * n_basis).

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
    start = path.start if start is None else jnp.asarray(start)
    goal = path.goal if goal is None else jnp.asarray(goal)
    gains = default_gains(d) if gains is None else gains
    if method not in ("rk4", "euler"):
        raise ValueError(f"method must be 'rk4' or 'euler', got {method!r}")
    eta = scaling(path, start, goal)
    n = phase.s.shape[-1]
    dt = phase.t[1] - phase.t[0]
    external = jnp.zeros((n, d), path.weights.dtype) if external is None else jnp.asarray(external)
    a, ab = gains.alpha, gains.alpha * gains.beta
    drive = lambda s, sdot, sddot: _drive(path, s, sdot, sddot, eta, goal, gains)  # noqa: E731

    def accel(y, ydot, u, force):
        return u - a * ydot - ab * y + obstacle_acceleration(obstacles, y) + force

    knots = (phase.s, phase.sdot, phase.sddot, external)
    if method == "euler":
        inputs = jax.tree.map(lambda x: x[:-1], knots)

        def step(state, inp):
            y, ydot = state
            s, sdot, sddot, force = inp
            ydot = ydot + dt * accel(y, ydot, drive(s, sdot, sddot), force)
            y = y + dt * ydot
            return (y, ydot), None if final_only else (y, ydot)
    else:
        inputs = (jax.tree.map(_midpoint, knots), jax.tree.map(lambda x: x[1:], knots))

        def step(state, inp):
            y, ydot, u0, f0 = state
            (sm, sdm, sddm, fm), (s1, sd1, sdd1, f1) = inp
            um, u1 = drive(sm, sdm, sddm), drive(s1, sd1, sdd1)
            k1v, k1a = ydot, accel(y, ydot, u0, f0)
            k2v, k2a = ydot + 0.5 * dt * k1a, accel(y + 0.5 * dt * k1v, ydot + 0.5 * dt * k1a, um, fm)
            k3v, k3a = ydot + 0.5 * dt * k2a, accel(y + 0.5 * dt * k2v, ydot + 0.5 * dt * k2a, um, fm)
            k4v, k4a = ydot + dt * k3a, accel(y + dt * k3v, ydot + dt * k3a, u1, f1)
            y = y + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
            ydot = ydot + dt / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a)
            return (y, ydot, u1, f1), None if final_only else (y, ydot)

    _, dy0, _ = evaluate(path, phase.s[0], order=2)
    ydot0 = eta * dy0 * phase.sdot[0]
    carry0 = (start, ydot0)
    if method == "rk4":  # the drive at the step's start is carried from the previous step
        carry0 = carry0 + (drive(phase.s[0], phase.sdot[0], phase.sddot[0]), external[0])
    final, history = jax.lax.scan(step, carry0, inputs, unroll=unroll)
    if final_only:
        y, ydot = final[0][None], final[1][None]
        u, force, t = drive(phase.s[-1:], phase.sdot[-1:], phase.sddot[-1:]), external[-1:], phase.t[-1:]
    else:
        y = jnp.concatenate([start[None], history[0]], axis=0)
        ydot = jnp.concatenate([ydot0[None], history[1]], axis=0)
        u, force, t = drive(phase.s, phase.sdot, phase.sddot), external, phase.t
    return Trajectory(t=t, y=y, ydot=ydot, yddot=jax.vmap(accel)(y, ydot, u, force))
