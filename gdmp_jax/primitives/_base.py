"""The two contracts every DMP variant is written against, and the one transformation system.

A **primitive** is what is learned from a demonstration and what it generates from a phase
state: :class:`Primitive` bundles ``fit(t, y, **options) -> params`` and
``reference(params, phase, task) -> Reference``. A **timing law** is how the phase evolves:
:class:`TimingLaw` bundles ``init() -> state``, ``step(state, inputs, dt) -> state`` and
``phase(state) -> PhaseState`` (the pattern of optax's ``GradientTransformation``: a NamedTuple
of pure functions over pytrees). Any primitive runs under any timing law it accepts.

The transformation system is written once, in the error form of eq. (31)::

    y'' = y_ref'' + D (y_ref' - y') + K (y_ref - y) + C(y) + F                       (28), (31)

- GDMP (eq. 15, 28): ``y_ref = g + E (y*(s) - g_r)``, ``K = A B``, ``D = A``;
- RDMP / DMP*_p: ``y_ref = y_s(x)`` of the reversible DMP, ``K = 100``, ``D = 30``;
- classical DMP family (eq. 1-2, TCDMP, SSDMP): ``tau^2 y'' = a b (g - y) - a tau y' + f(x)``
  with a time-varying ``tau`` is the same form with ``y_ref = g``, ``y_ref' = 0``,
  ``y_ref'' = f(x) / tau^2``, ``K = a b / tau^2`` and ``D = a / tau + tau' / tau`` (from
  ``y' = z / tau``, ``y'' = (h - tau' z) / tau^2``).

:func:`rollout` integrates it along any timing law as one ``lax.scan``.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax._validation import MAX_STEPS, step_count  # noqa: F401  (re-exported)

__all__ = [
    "PhaseState",
    "Reference",
    "Task",
    "LawInputs",
    "TimingLaw",
    "Primitive",
    "Trajectory",
    "phase_state",
    "acceleration",
    "rollout",
]


class PhaseState(NamedTuple):
    """The phase at one instant.

    Attributes
    ----------
    x : the phase (arc length ``s`` [m] for the GDMP, ``x in [0, 1]`` for the RDMP, the
        canonical variable for the classical DMP family).
    xdot, xddot : its first two time derivatives.
    tau, tau_dot : the time constant of the classical DMP family and its rate (1 and 0 for
        phase-driven primitives, which ignore them).
    """

    x: jax.Array
    xdot: jax.Array
    xddot: jax.Array
    tau: jax.Array
    tau_dot: jax.Array


def phase_state(x, xdot=0.0, xddot=0.0, tau=1.0, tau_dot=0.0) -> PhaseState:
    """A :class:`PhaseState` with every field an array of ``x``'s dtype."""
    x = jnp.asarray(x)
    dtype = x.dtype if jnp.issubdtype(x.dtype, jnp.floating) else None
    return PhaseState(*(jnp.asarray(v, dtype) for v in (x, xdot, xddot, tau, tau_dot)))


class Reference(NamedTuple):
    """What a primitive generates at one phase state, all of shape ``(d,)``.

    Attributes
    ----------
    y, ydot, yddot : the reference ``y_ref`` and its time derivatives.
    stiffness, damping : ``K`` and ``D`` of the transformation system (31).
    tangent : ``d y_ref / d x``, the direction a human force is projected on (eq. 27); zero
        for primitives driven by their own clock.
    """

    y: jax.Array
    ydot: jax.Array
    yddot: jax.Array
    stiffness: jax.Array
    damping: jax.Array
    tangent: jax.Array


class Task(NamedTuple):
    """Where a reproduction starts and ends: ``start`` ``y(0)`` and ``goal`` ``g``, each ``(d,)``."""

    start: jax.Array
    goal: jax.Array


class LawInputs(NamedTuple):
    """What a timing law may read at each step: time, the transformation system's state, the
    reference at the step's start and the external force (coupled laws: TCDMP, admittance)."""

    t: jax.Array
    y: jax.Array
    ydot: jax.Array
    reference: Reference
    force: jax.Array


class TimingLaw(NamedTuple):
    """How the phase evolves; every field but ``table`` a pure function.

    Attributes
    ----------
    init : ``() -> state`` (any pytree).
    step : ``(state, LawInputs, dt) -> state`` one step ahead.
    phase : ``state -> PhaseState``.
    table : for an open-loop law known in advance, its PhaseState at every time point (arrays
        ``(n,)``): :func:`rollout` then scans over it instead of stepping the state (same values,
        no gather per step). None for laws that read the inputs.
    """

    init: Callable[[], Any]
    step: Callable[[Any, LawInputs, Any], Any]
    phase: Callable[[Any], PhaseState]
    table: PhaseState | None = None


class Primitive(NamedTuple):
    """A DMP variant behind one interface (see the module docstring).

    Attributes
    ----------
    name : registry name.
    fit : ``(t (N,), y (N, d), **options) -> params`` from a time-sampled demonstration.
    reference : ``(params, PhaseState, Task) -> Reference``, a pure function.
    clock : ``(params, task, dt, duration=None, settle=0) -> (TimingLaw, n_points)``: the
        primitive's own timing law (the demonstration's, or its canonical system), time-scaled so
        that the motion takes ``duration`` seconds (default as demonstrated), then ``settle``
        seconds at rest. It reads ``params`` on the host (so ``params`` must be concrete; the
        task may be traced: ``vmap`` over goals works).
    demonstrated : ``params -> Task``, the demonstrated start and goal.
    check_task : ``(params, task) -> None``: host-side checks (``ValueError``).
    reversible : whether a timing law may drive the phase backwards.
    params_type : the NamedTuple class of ``params`` (model files rebuild it by its fields).
    """

    name: str
    fit: Callable
    reference: Callable
    clock: Callable
    demonstrated: Callable
    check_task: Callable
    reversible: bool
    params_type: type


def check_resolved(ref: Reference, dt: float) -> None:
    """``dt`` must resolve the fastest mode of the transformation system (31) at ``ref``.

    The modes of ``y'' = -D y' - K y`` have ``|lambda| <= D / 2 + sqrt(|D^2 / 4 - K|)``; a step
    with ``dt |lambda| > 1`` no longer follows them (explicit RK4 is unstable past 2.79), so it is
    a ``ValueError`` that gives the bound.
    """
    if not _validation.is_concrete(ref.damping, ref.stiffness):
        return
    damping, stiffness = np.asarray(ref.damping, dtype=float), np.asarray(ref.stiffness, dtype=float)
    rate = float(np.max(damping / 2 + np.sqrt(np.abs(damping**2 / 4 - stiffness))))
    if dt * rate > 1:
        raise ValueError(f"dt={dt:g} s is too long for the transformation system's fastest mode "
                         f"({rate:.3g} rad/s): use dt <= {1 / rate:.3g} s")


class Trajectory(NamedTuple):
    """A rollout: ``t (n,)``, ``y, ydot, yddot (n, d)`` and the phase ``x (n,)``."""

    t: jax.Array
    y: jax.Array
    ydot: jax.Array
    yddot: jax.Array
    x: jax.Array | None = None


def acceleration(ref: Reference, y, ydot, force=0.0):
    """The transformation system (31): ``y'' = y_ref'' + D (y_ref' - y') + K (y_ref - y) + F``.

    Parameters
    ----------
    ref : Reference at this instant. y, ydot : (d,) state. force : (d,) external acceleration
        (the human ``F_h`` of eq. 28 per unit mass, plus any coupling term).
    """
    return ref.yddot + ref.damping * (ref.ydot - ydot) + ref.stiffness * (ref.y - y) + force


def _midpoint(a, b):
    return jax.tree.map(lambda u, v: 0.5 * (u + v), a, b)


def rollout(
    primitive: Primitive,
    params,
    law: TimingLaw,
    n_points: int,
    dt,
    task: Task | None = None,
    *,
    force=None,
    coupling: Callable | None = None,
    method: str = "rk4",
    final_only: bool = False,
    unroll: int = 1,
    initial=None,
) -> Trajectory:
    """Integrate the transformation system (31) of ``primitive`` along ``law``, one ``lax.scan``.

    The timing law advances first over each step (it reads the state at the step's start);
    with ``"rk4"`` the transformation system is then integrated by classical Runge-Kutta with
    the phase at the step's start and end and their mean at the half step (exact for a phase
    linear over the step, O(dt^2) otherwise). ``"euler"`` is semi-implicit Euler (velocity
    first, then position) with the phase at the step's start.

    Parameters
    ----------
    primitive, params : the primitive and its fitted parameters.
    law : TimingLaw. n_points : number of time points (``n_points - 1`` steps). dt : step [s].
    task : Task; default the demonstrated one.
    force : optional (n_points, d) external force per unit mass at the time points.
    coupling : optional ``y (d,) -> (d,)`` acceleration (e.g. obstacles, Fig. 3c).
    final_only : return only the final point (arrays ``(1,)`` and ``(1, d)``).
    unroll : loop unrolling of the scan (speed only).
    initial : (d,) ``y(0)``; default ``task.start``.

    Returns
    -------
    Trajectory starting at ``y(0) = initial``, ``y'(0) = y_ref'(0)``.
    """
    if method not in ("rk4", "euler"):
        raise ValueError(f"method must be 'rk4' or 'euler', got {method!r}")
    n_points = int(n_points)
    if n_points < 2:
        raise ValueError(f"n_points must be >= 2, got {n_points}")
    task = primitive.demonstrated(params) if task is None else Task(jnp.asarray(task.start), jnp.asarray(task.goal))
    primitive.check_task(params, task)
    reference = lambda ph: primitive.reference(params, ph, task)  # noqa: E731
    d = task.start.shape[-1]
    dtype = task.start.dtype
    dt = jnp.asarray(dt, dtype)
    couple = (lambda y: 0.0) if coupling is None else coupling  # noqa: E731
    steps = jnp.arange(n_points - 1)
    if force is None:
        forces = (jnp.zeros((n_points - 1, 0), dtype),) * 2  # no force: a term of zero width, added as 0
        at = lambda f: 0.0 if f.shape[-1] == 0 else f  # noqa: E731
    else:
        force = jnp.asarray(force, dtype)
        forces, at = (force[:-1], force[1:]), (lambda f: f)  # noqa: E731
    zero_force = jnp.zeros(d, dtype)

    def accel(ref, y, ydot, f):
        return acceleration(ref, y, ydot, at(f) + couple(y))

    state0 = law.init()
    phase0 = law.phase(state0)
    ref0 = reference(phase0)
    y0, ydot0 = (task.start if initial is None else jnp.asarray(initial, dtype)), ref0.ydot

    if law.table is not None:  # open loop: the phases are scanned over, not stepped
        def column(v):
            v = jnp.asarray(v, dtype)
            return jnp.broadcast_to(v if v.ndim == 0 else v[:n_points], (n_points,))

        tab = jax.tree.map(column, law.table)
        xs = (jax.tree.map(lambda v: v[:-1], tab), jax.tree.map(lambda v: v[1:], tab), *forces)

        def advance(state, k, y, ydot, ref, x):
            return state, x[1]
    else:
        xs = (steps, steps, *forces)

        def advance(state, k, y, ydot, ref, x):
            f = zero_force + at(x[2])
            new_state = law.step(state, LawInputs(t=k * dt, y=y, ydot=ydot, reference=ref, force=f), dt)
            return new_state, law.phase(new_state)

    if method == "euler":

        def step(carry, x):
            y, ydot, state, ph0, k = carry
            ref = reference(ph0)
            new_ydot = ydot + dt * accel(ref, y, ydot, x[2])
            new_y = y + dt * new_ydot
            new_state, ph1 = advance(state, k, y, ydot, ref, x)
            out = None if final_only else (new_y, new_ydot, ph1)
            return (new_y, new_ydot, new_state, ph1, k + 1), out
    else:

        def step(carry, x):
            y, ydot, state, ph0, k, ref0_ = carry
            new_state, ph1 = advance(state, k, y, ydot, ref0_, x)
            refm, ref1 = reference(_midpoint(ph0, ph1)), reference(ph1)
            f0, f1 = x[2], x[3]
            fm = 0.5 * (f0 + f1)
            k1v, k1a = ydot, accel(ref0_, y, ydot, f0)
            k2v, k2a = ydot + 0.5 * dt * k1a, accel(refm, y + 0.5 * dt * k1v, ydot + 0.5 * dt * k1a, fm)
            k3v, k3a = ydot + 0.5 * dt * k2a, accel(refm, y + 0.5 * dt * k2v, ydot + 0.5 * dt * k2a, fm)
            k4v, k4a = ydot + dt * k3a, accel(ref1, y + dt * k3v, ydot + dt * k3a, f1)
            new_y = y + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
            new_ydot = ydot + dt / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a)
            out = None if final_only else (new_y, new_ydot, ph1)
            return (new_y, new_ydot, new_state, ph1, k + 1, ref1), out

    carry0 = (y0, ydot0, state0, phase0, jnp.int32(0)) + ((ref0,) if method == "rk4" else ())
    final, history = jax.lax.scan(step, carry0, xs, unroll=unroll)
    last_force = jnp.zeros((1, 0), dtype) if force is None else force[-1:]
    if final_only:
        phases = jax.tree.map(lambda v: v[None], final[3])
        y, ydot, t = final[0][None], final[1][None], (n_points - 1) * dt * jnp.ones(1, dtype)
        all_forces = last_force
    else:
        phases = jax.tree.map(lambda a, h: jnp.concatenate([a[None], h]), phase0, history[2])
        y = jnp.concatenate([y0[None], history[0]])
        ydot = jnp.concatenate([ydot0[None], history[1]])
        t = dt * jnp.arange(n_points, dtype=dtype)
        all_forces = jnp.zeros((n_points, 0), dtype) if force is None else force
    refs = jax.vmap(reference)(phases)
    yddot = jax.vmap(accel)(refs, y, ydot, all_forces)
    return Trajectory(t=t, y=y, ydot=ydot, yddot=yddot, x=phases.x)
