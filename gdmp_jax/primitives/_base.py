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

:func:`~gdmp_jax.primitives.rollout` (:mod:`~gdmp_jax.primitives._rollout`) integrates it along
any timing law as one ``lax.scan``.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax._options import Option
from gdmp_jax._validation import MAX_STEPS, step_count  # noqa: F401  (re-exported)
from gdmp_jax.primitives._checks import finite_leaves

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

    def cast(v):  # a Python number on the host: jnp.asarray would compile a conversion outside a trace
        return np.asarray(v, dtype) if dtype is not None and isinstance(v, (int, float)) else jnp.asarray(v, dtype)

    return PhaseState(*(cast(v) for v in (x, xdot, xddot, tau, tau_dot)))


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


def _no_checks(options: dict) -> dict:
    return options


def _no_summary(params) -> dict:
    return {}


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
    params_type : the NamedTuple class of ``params`` (model files rebuild it by its fields,
        :mod:`gdmp_jax.io`).
    options : the :class:`~gdmp_jax._options.Option` values of ``gdmp fit --method NAME``; each
        ``dest`` is a keyword of ``fit``.
    check_options : ``{dest: value} -> {dest: value}``: cross-checks and fills the options (the
        given values, the others at their Option's default); ``ValueError`` naming the flag.
    uses_orientation : ``fit`` takes the demonstration's (N, 7) columns (position, quaternion)
        instead of ``y[:, :3]``.
    check_params : ``params -> None``: validates parameters read from a model file
        (``ValueError``); default every floating leaf finite.
    describe : ``params -> dict``: extra entries of the ``gdmp fit`` summary.
    guide : ``(params, Task, GuideSettings) -> (LoopParams -> Guide | None)``, the method's
        co-manipulation guide (:mod:`gdmp_jax.guides`; a ``None`` guide is the loop's own
        default); None: the method cannot guide a hand.
    """

    name: str
    fit: Callable
    reference: Callable
    clock: Callable
    demonstrated: Callable
    check_task: Callable
    reversible: bool
    params_type: type
    options: tuple[Option, ...] = ()
    check_options: Callable[[dict], dict] = _no_checks
    uses_orientation: bool = False
    check_params: Callable[[Any], None] = finite_leaves
    describe: Callable[[Any], dict] = _no_summary
    guide: Callable | None = None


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
