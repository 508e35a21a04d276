"""The GDMP as a primitive: the arc-length path of spatial sampling (Alg. 1, eq. 10-16).

The reference is the scaled path ``y_ref(s) = g + E (y*(s) - g_r)`` with ``y_ref' = E y*' s'``
and ``y_ref'' = E (y*'' s'^2 + y*' s'')`` (eq. 12, 14); the transformation system has
``K = A B`` and ``D = A`` (eq. 15, 28). Its own clock is the demonstration's smoothed timing law
``gamma(t)`` (:func:`gdmp_jax.phase.original_phase`); any other timing law drives it too. Per
axis, with ``A = diag(alpha)``, ``B = diag(beta)`` and ``E = diag(eta)``::

    y'' + A y' + A B (y - g) = E [y*'' sdot^2 + y*' sddot + A y*' sdot + A B (y* - g_r)]
                               + C(y) + F_h                                    (15), (28)

``C`` is a coupling term (the repulsive potential of spherical obstacles, Fig. 3c) and ``F_h``
an external force per unit mass (the human of eq. 28). For the error ``e = y - y_ref`` the
system is ``e'' + A e' + A B e = C + F_h`` (eq. 31): without coupling and force the output is
the scaled path, up to the integration error. :func:`rollout` drives it along a given phase.

The model and its fit live in :mod:`gdmp_jax.primitives._gdmp_model` and are re-exported here
(:class:`GDMPModel`, :func:`fit_model`, :func:`with_joint_path`); the fit to several
demonstrations, its conditioning on via-points and its samples in
:mod:`gdmp_jax.primitives._gdmp_skill` (:func:`fit_skill`, :func:`condition_skill`,
:func:`sample_skill`, :func:`skill_model`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation, programs
from gdmp_jax._options import Option
from gdmp_jax.path import GeometricPath, evaluate
from gdmp_jax.phase import SMOOTHING, Phase, original_phase
from gdmp_jax.primitives._base import PhaseState, Primitive, Reference, Task, Trajectory, check_resolved, step_count
from gdmp_jax.primitives._checks import check_n_basis
from gdmp_jax.primitives._gdmp_model import (
    GDMPModel,
    check_model,
    describe_model,
    fit_model,
    quality_summary,
    with_joint_path,
)
from gdmp_jax.primitives._gdmp_skill import condition_skill, fit_skill, sample_skill, skill_model, via_distances
from gdmp_jax.primitives._rollout import rollout as primitive_rollout
from gdmp_jax.primitives.timing import tabulated
from gdmp_jax.scaling import Gains, check_scaling, default_gains, scaled_path, scaling

__all__ = [
    "GDMPModel",
    "SphereObstacles",
    "fit_model",
    "with_joint_path",
    "fit_skill",
    "condition_skill",
    "sample_skill",
    "skill_model",
    "via_distances",
    "quality_summary",
    "path_reference",
    "path_task",
    "check_path_task",
    "stretched_law",
    "reference",
    "obstacle_acceleration",
    "rollout",
    "OPTIONS",
    "path_primitive",
    "gdmp_primitive",
]


def path_reference(path: GeometricPath, phase: PhaseState, task: Task, stiffness, damping) -> Reference:
    """The scaled path at ``phase`` (eq. 9, 12, 14): shared by every path-based primitive.

    ``E = (g - y0) / (g_r - y0_r)`` per axis (:func:`gdmp_jax.scaling.scaling`); the RDMP's ``K_s``
    is the same matrix. One compiled program (``eta`` is checked by :func:`check_path_task`).
    """
    return _path_reference(path, phase, task, stiffness, damping)


@programs.jit
def _path_reference(path: GeometricPath, phase: PhaseState, task: Task, stiffness, damping) -> Reference:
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
    if _validation.is_concrete(path.start, path.goal, task.start, task.goal):
        check_scaling(path, task.start, task.goal)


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


def check_phase_step(path: GeometricPath, advance: float, dt: float, travel=None) -> None:
    """``ValueError`` when one step of ``dt`` advances the phase by more than half the spacing of
    the path's RBF centres: the rollout no longer follows the path (measured on the embedded
    demonstration, its largest distance from the path at a step of 0.3, 0.45, 0.9 and 4.4
    spacings: 0.3 mm, 0.6 mm, 2.3 mm and 0.58 m).

    Parameters
    ----------
    path : GeometricPath (unbatched). advance : the largest phase step of the motion played [m].
    dt : step [s]. travel : for a motion stretched to a duration, ``v dt T`` with ``v`` the
        steepest speed of the unstretched law and ``T`` its duration [m s]: the duration that
        keeps the step within bounds is at least ``travel / limit``.
    """
    centres = np.asarray(path.basis.centres, dtype=float)
    limit = 0.5 * float(np.min(np.diff(centres))) if centres.size > 1 else np.inf
    if advance > limit:
        cure = f"a duration of at least {travel / limit:.3g} s" if travel else "a smaller dt"
        raise ValueError(f"the motion runs {1e3 * advance:.3g} mm along the path in one step of dt={dt:g} s, more than "
                         f"half its RBF spacing ({1e3 * limit:.3g} mm): the rollout would leave the path; use {cure}, "
                         f"or 'gdmp plan' for a timing law of its own")


def path_primitive(gains: Gains | None = None) -> Primitive:
    """The GDMP reference over a bare :class:`~gdmp_jax.path.GeometricPath` (no fit, no clock):
    what :func:`rollout` drives with a given phase. ``gains`` default to
    :func:`~gdmp_jax.scaling.default_gains` of the path's dimension, made where the reference is
    evaluated: building the registry's primitive on import makes no device array (which would
    start the XLA backend before ``jax.distributed.initialize`` could be called)."""

    def reference(path, phase, task):
        own = default_gains(path.weights.shape[-1]) if gains is None else gains
        return path_reference(path, phase, task, own.alpha * own.beta, own.alpha)

    return Primitive(
        name="gdmp",
        fit=None,
        reference=reference,
        clock=None,
        demonstrated=path_task,
        check_task=check_path_task,
        reversible=True,
        params_type=GeometricPath,
    )


#: The options of ``gdmp fit --method gdmp`` (``--delta`` required: :func:`check_options`).
OPTIONS = (
    Option("--delta", "delta", float, default=None, help="spatial period Delta [m] (gdmp; required there)"),
    Option("--n-basis", "n_basis", int, default=22, help="number of RBFs"),
    Option("--append-last", "append_last", None, default=False, help="append the final raw point"),
    Option("--panda", "panda", None, default=False,
           help="add the Panda joint path q*(s) by IK (for 'gdmp plan --panda-joint-limits')"),
    Option("--rotation-scale", "rotation_scale", float, default=0.0,
           help="length scale l [m/rad]: sample in pose space, chord sqrt(|dp|^2 + (l theta)^2), so that a "
                "rotation in place gives samples (a demonstration with qw, qx, qy, qz; 0: positions only)"),
)


def check_options(options: dict) -> dict:
    """``--delta`` given, ``--n-basis >= 2`` and ``--rotation-scale`` finite and >= 0 (``ValueError``
    naming the flag)."""
    if options.get("delta") is None:
        raise ValueError("--delta is required for --method gdmp")
    _validation.positive("--rotation-scale", options.get("rotation_scale", 0.0), allow_zero=True)
    return check_n_basis(options)


def fit(t, y, delta: float = 0.006, n_basis: int = 22, append_last: bool = False, panda: bool = False,
        rotation_scale: float = 0.0) -> GDMPModel:
    """:func:`fit_model`, then with ``panda`` the Panda joint path (:func:`with_joint_path`)."""
    model = fit_model(t, y, delta, n_basis, append_last, rotation_scale)
    return with_joint_path(model) if panda else model


def guide(model: GDMPModel, task: Task, settings):
    """The GDMP's guide: None, the co-manipulation loop's own default (admittance (27) on ``s``)."""
    return None


def gdmp_primitive(gains: Gains | None = None) -> Primitive:
    """The GDMP primitive with transformation gains ``gains`` (default alpha = 40, beta = 10)."""
    on_path = path_primitive(gains)

    def clock(model, task, dt, duration=None, settle: float = 0.0):
        # Host arrays: the grid length is read off the samples, also when called under jit. With
        # a duration, gamma(t) is tabulated at the step that the stretch maps onto dt, so the
        # step count is that of the motion played, not of the demonstration's own clock.
        samples = jax.tree.map(np.asarray, model.samples)
        span = float(samples.t[int(samples.count) - 1] - samples.t[0]) + 4.0 * SMOOTHING
        if duration is not None:
            step_count(float(_validation.positive("duration", duration)) + settle, dt)  # the motion played
        step = dt if duration is None else dt * span / float(duration)
        phase = original_phase(samples, dt=step)
        n = int(phase.s.shape[0])
        if duration is None and settle == 0.0:
            law = tabulated(phase.s, phase.sdot, phase.sddot), n
        else:
            law = stretched_law(np.arange(n) * step, phase.s, (n - 1) * step, dt, duration, settle, dtype=phase.s.dtype)
        if not _validation.is_concrete(phase.s, model.path.basis.centres):
            return law  # under jit the table is traced: the check is the host's
        count = int(samples.count)
        speed = float(np.max(np.diff(samples.s[:count]) / np.diff(samples.t[:count])))  # gamma's steepest chord
        try:
            check_phase_step(model.path, float(np.max(np.diff(phase.s))), dt, duration and speed * span * dt)
        except ValueError:  # a dt beyond the transformation system's own modes says so first
            check_resolved(on_path.reference(model.path, law[0].phase(law[0].init()), task), dt)
            raise
        return law

    return Primitive(
        name="gdmp",
        fit=fit,
        reference=lambda model, phase, task: on_path.reference(model.path, phase, task),
        clock=clock,
        demonstrated=lambda model: path_task(model.path),
        check_task=lambda model, task: check_path_task(model.path, task),
        reversible=True,
        params_type=GDMPModel,
        options=OPTIONS,
        check_options=check_options,
        uses_orientation=True,
        check_params=check_model,
        describe=describe_model,
        guide=guide,
    )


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
    """Repulsive acceleration ``-grad U`` of the FIRAS potential around each sphere (Fig. 3c).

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


def _step(t):
    """The step ``t[1] - t[0]`` of a uniform time grid ``t`` (n,): on the host when concrete (no
    eager JAX operation, each of which compiles a program of its own on its first call)."""
    if _validation.is_concrete(t):
        t = np.asarray(t)
    return t[1] - t[0]


def rollout(path: GeometricPath, phase: Phase, start=None, goal=None, *, gains: Gains | None = None,
            obstacles: SphereObstacles | None = None, external=None, method="rk4", final_only: bool = False,
            unroll: int = 1) -> Trajectory:
    """Integrate the transformation system (15)/(28) along a given phase, as one ``lax.scan``.

    :func:`gdmp_jax.primitives.rollout` with the GDMP primitive of ``path`` and the phase as a
    tabulated timing law. The forcing term is evaluated inside the scan, step by step, so memory
    is O(n_steps * d) for the trajectory (O(d) with ``final_only``), never O(n_steps * n_basis).

    Parameters
    ----------
    path : GeometricPath of one demonstration (``jax.vmap`` for batches).
    phase : Phase with arrays ``(n,)`` on a uniform grid.
    start, goal : (d,) new start ``y(0)`` and goal ``g``; default the demonstrated ones.
    gains : Gains; default :func:`~gdmp_jax.scaling.default_gains`.
    obstacles : optional SphereObstacles coupling term.
    external : optional (n, d) external force per unit mass ``F_h`` of eq. (28).
    method : an :class:`~gdmp_jax.primitives.Integrator` or its name: ``"rk4"`` (the phase and
        ``F_h`` linearly interpolated at the half steps) or ``"euler"`` (semi-implicit).
    final_only : return only the final state (arrays of shape ``(1,)`` and ``(1, d)``).
    unroll : loop unrolling of the scan (a speed knob; results do not change).

    Returns
    -------
    Trajectory with ``t = phase.t``; ``y(0) = start`` and ``ydot(0) = E y*'(s_0) sdot_0``.
    """
    task = Task(start=path.start if start is None else jnp.asarray(start), goal=path.goal if goal is None else jnp.asarray(goal))
    coupling = None if obstacles is None else (lambda y: obstacle_acceleration(obstacles, y))
    traj = primitive_rollout(
        path_primitive(gains), path, tabulated(phase.s, phase.sdot, phase.sddot),
        phase.s.shape[-1], _step(phase.t), task, force=external, coupling=coupling, method=method,
        final_only=final_only, unroll=unroll,
    )
    return traj._replace(t=phase.t[-1:] if final_only else phase.t)
