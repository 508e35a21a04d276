"""The classical DMP (Ijspeert et al. 2013) and the two variants that share its forcing term:
TCDMP (a time-varying ``tau``) and SSDMP (a speed factor ``nu``).

Eq. (1)-(8) of the paper, per axis::

    tau z' = alpha (beta (g - y) - z) + f(x),   tau y' = z,   tau x' = -alpha_x x
    f(x) = sum_i psi_i(x) w_i / sum_i psi_i(x) * x (g - y0),   psi_i = exp(-h_i (x - c_i)^2)

The weights come from locally weighted regression (eq. 7) on the targets
``f_t = tau^2 y_d'' - alpha (beta (g_d - y_d) - tau y_d')`` (eq. 8) with ``s_t = x_t (g_d - y0_d)``:
``w_i = (s^T Gamma_i f_t) / (s^T Gamma_i s)``. The demonstration is resampled on a uniform grid
and low-pass filtered (a Gaussian of ``smoothing`` seconds) before it is differentiated twice:
the raw second difference of a kinesthetic recording is tremor. The centres are
``c_i = exp(-alpha_x linspace(0, 1, N))`` (equally spaced in time), ``h_i = 1 / (c_{i+1} - c_i)^2``.

An axis on which the demonstration ends where it starts (``|g_d - y0_d| <= tol``) would make
``s_t = 0``: there the forcing term is not scaled (``s_t = x_t``), on learning and reproducing.

The three primitives differ only in their clock (:mod:`gdmp_jax.primitives.timing`): the
canonical system, the temporal coupling law, the speed factor. None can run backwards: their
phase is a decaying canonical variable. In the co-manipulation loop SSDMP is the same DMP
played in its own time ``theta`` (:func:`played_table`, :func:`ssdmp_guide`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation, programs
from gdmp_jax._options import Option
from gdmp_jax.primitives._base import PhaseState, Primitive, Reference, Task, phase_state, step_count
from gdmp_jax.primitives._checks import check_fields, check_n_basis
from gdmp_jax.primitives._demo import smoothed_demo
from gdmp_jax.hermite import HermiteTable, interpolate
from gdmp_jax.primitives._forcing import DEGENERATE, forcing, goal_scale, kernels
from gdmp_jax.primitives._guide import Guide, GuideSettings
from gdmp_jax.primitives.timing import canonical, speed_scaled, temporal_coupling
from gdmp_jax.scaling import default_gains

__all__ = ["DMPParams", "fit_dmp", "lwr", "forcing", "dmp_reference", "played_table", "played_reference",
           "smoothed_demo", "classical_primitives"]

#: Scalar parameters that a model file must hold > 0.
POSITIVE_FIELDS = ("tau", "alpha", "beta", "alpha_x")


class DMPParams(NamedTuple):
    """A classical DMP learned from one demonstration.

    Attributes
    ----------
    weights : (N, d) forcing-term weights. centres, widths : (N,) ``c_i`` and ``h_i`` in ``x``.
    start, goal : (d,) demonstrated ``y0_d`` and ``g_d``. tau : demonstrated duration [s].
    alpha, beta, alpha_x : scalar gains (defaults 25, alpha / 4, 4).
    """

    weights: jax.Array
    centres: jax.Array
    widths: jax.Array
    start: jax.Array
    goal: jax.Array
    tau: jax.Array
    alpha: jax.Array
    beta: jax.Array
    alpha_x: jax.Array


def fit_dmp(t, y, n_basis: int = 50, alpha: float = 25.0, beta: float | None = None, alpha_x: float = 4.0,
            smoothing: float = 0.02) -> DMPParams:
    """Learn a classical DMP by LWR (eq. 7-8) from a time-sampled demonstration.

    Parameters
    ----------
    t : (N,) increasing times [s]. y : (N, d) positions [m].
    n_basis : kernels (>= 2). alpha, beta, alpha_x : gains (beta default alpha / 4).
    smoothing : Gaussian filter of the demonstration before differentiation [s] (0: none).
    """
    if int(n_basis) != n_basis or n_basis < 2:
        raise ValueError(f"n_basis must be an integer >= 2, got {n_basis}")
    beta = alpha / 4.0 if beta is None else beta
    for name, value in (("alpha", alpha), ("beta", beta), ("alpha_x", alpha_x)):
        _validation.positive(name, value)
    grid, yd, ydot, yddot = smoothed_demo(t, y, smoothing)
    tau = grid[-1] - grid[0]
    x = np.exp(-alpha_x * (grid - grid[0]) / tau)
    start, goal = yd[0], yd[-1]
    targets = tau**2 * yddot - alpha * (beta * (goal - yd) - tau * ydot)
    weights, centres, widths = lwr(x, targets, start, goal, n_basis, alpha_x)
    return DMPParams(*(jnp.asarray(np.asarray(v, dtype=float)) for v in
                       (weights, centres, widths, start, goal, tau, alpha, beta, alpha_x)))


def lwr(x, targets, start, goal, n_basis: int, alpha_x: float):
    """Locally weighted regression of the forcing term (eq. 7): ``w_i = (s^T Gamma_i f_t) / (s^T Gamma_i s)``.

    Parameters
    ----------
    x : (n,) the canonical phase at the samples. targets : (n, d) ``f_t`` (eq. 8).
    start, goal : (d,) ``y0_d`` and ``g_d`` (``s_t = x_t (g_d - y0_d)``, or ``x_t`` on an axis that
        ends where it starts). n_basis, alpha_x : kernels ``c_i = exp(-alpha_x linspace(0, 1, N))``,
        ``h_i = 1 / (c_{i+1} - c_i)^2``.

    Returns
    -------
    weights (N, d), centres (N,), widths (N,).
    """
    scale = np.where(np.abs(goal - start) <= DEGENERATE, 1.0, goal - start)
    s_t = x[:, None] * scale
    centres = np.exp(-alpha_x * np.linspace(0.0, 1.0, int(n_basis)))
    gaps = np.abs(np.diff(centres))
    widths = 1.0 / np.concatenate([gaps, gaps[-1:]]) ** 2
    psi = np.exp(-widths * (x[:, None] - centres) ** 2)  # (n, N)
    weights = (psi.T @ (s_t * targets)) / np.maximum(psi.T @ (s_t**2), 1e-300)
    return weights, centres, widths


def dmp_reference(params: DMPParams, phase: PhaseState, task: Task) -> Reference:
    """Eq. (1)-(2) in the form (31): ``y_ref = g``, ``y_ref'' = f / tau^2``, ``K = a b / tau^2``,
    ``D = a / tau + tau' / tau`` (the last term from a time-varying ``tau``, TCDMP and SSDMP)."""
    f = forcing(params, phase.x, task)
    zero = jnp.zeros_like(f)
    tau = phase.tau
    return Reference(
        y=jnp.broadcast_to(task.goal, f.shape), ydot=zero, yddot=f / tau**2,
        stiffness=jnp.broadcast_to(params.alpha * params.beta / tau**2, f.shape),
        damping=jnp.broadcast_to(params.alpha / tau + phase.tau_dot / tau, f.shape),
        tangent=zero,
    )


def _check_task(params, task):
    if _validation.is_concrete(task):
        _validation.as_finite("start", task.start)
        _validation.as_finite("goal", task.goal)


def dmp_guide(params: DMPParams, task: Task, settings: GuideSettings):
    """The classical DMP's guide: its own canonical clock, played by a stiff position controller
    (``force_gain = 0``: the human only pushes against it)."""
    reference = lambda phase: dmp_reference(params, phase, task)  # noqa: E731
    return lambda loop: Guide(reference=reference, law=canonical(params.tau, params.alpha_x), x_end=jnp.ones(()),
                              initial=task.start, force_gain=0.0)


@functools.partial(programs.jit, static_argnames="n_knots")
def played_table(params: DMPParams, span, n_knots: int = 2048) -> HermiteTable:
    """Eq. (1)-(2) integrated along their own independent variable ``theta`` (time for SSDMP,
    the arc length for ALDMP), by RK4 on ``n_knots`` steps of ``[0, span]``, as two unit responses.

    The transformation system is linear in ``(y0, g)`` once ``f`` is scaled by ``k = g - y0``
    (:func:`~gdmp_jax.primitives._forcing.goal_scale`), so for every task::

        Y(theta) = y0 + (g - y0) V(theta) + k P(theta),    x = exp(-alpha_x theta / tau)
        tau^2 V'' = alpha (beta (1 - V) - tau V'),          V(0) = V'(0) = 0
        tau^2 P'' = alpha (-beta P - tau P') + psi(x) w x,  P(0) = P'(0) = 0

    Returns
    -------
    HermiteTable of ``(V, P, V', P')`` (4 d channels) with slopes ``(V', P', V'', P'')`` on ``[0, span]``.
    """
    tau, alpha, beta = params.tau, params.alpha, params.beta
    h = span / n_knots

    def rhs(theta, u):
        pos, vel = u
        x = jnp.exp(-params.alpha_x * theta / tau)
        f = (kernels(params, x) @ params.weights) * x
        goal, push = jnp.stack([jnp.ones_like(f), 0 * f]), jnp.stack([0 * f, f])
        return vel, (alpha * (beta * (goal - pos) - tau * vel) + push) / tau**2

    def step(u, k):
        theta = k * h
        add = lambda u, du, c: jax.tree.map(lambda a, b: a + c * b, u, du)  # noqa: E731
        k1 = rhs(theta, u)
        k2 = rhs(theta + h / 2, add(u, k1, h / 2))
        k3 = rhs(theta + h / 2, add(u, k2, h / 2))
        k4 = rhs(theta + h, add(u, k3, h))
        new = jax.tree.map(lambda a, b1, b2, b3, b4: a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4), u, k1, k2, k3, k4)
        return new, new

    zero = jnp.zeros((2,) + params.weights.shape[-1:], params.weights.dtype)
    _, (pos, vel) = jax.lax.scan(step, (zero, zero), jnp.arange(n_knots))
    pos, vel = jnp.concatenate([zero[None], pos]), jnp.concatenate([zero[None], vel])
    acc = jax.vmap(rhs)(jnp.arange(n_knots + 1) * h, (pos, vel))[1]
    flat = lambda a: a.reshape(n_knots + 1, -1)  # noqa: E731
    return HermiteTable(values=jnp.concatenate([flat(pos), flat(vel)], -1),
                        slopes=jnp.concatenate([flat(vel), flat(acc)], -1), s_f=jnp.asarray(span))


def played_reference(table: HermiteTable, params: DMPParams, phase: PhaseState, task: Task, stiffness,
                     damping) -> Reference:
    """The played DMP ``Y(theta)`` of :func:`played_table` at ``phase = (theta, theta', theta'')``
    (``theta`` clamped to the table): ``y_ref = Y``, ``y_ref' = Y' theta'``, ``y_ref'' = Y'' theta'^2
    + Y' theta''``, tangent ``Y'``, tracked by (31) with ``K = stiffness`` and ``D = damping``."""
    theta = jnp.clip(phase.x, 0.0, table.s_f)
    values, slopes = jax.jvp(lambda s: interpolate(table, s), (theta,), (jnp.ones_like(theta),))
    v, p, v1, p1 = jnp.split(values, 4, axis=-1)
    v2, p2 = jnp.split(slopes, 4, axis=-1)[2:]
    span, k = task.goal - task.start, goal_scale(task.start, task.goal, params.start, params.goal)
    tangent = span * v1 + k * p1
    return Reference(
        y=task.start + span * v + k * p, ydot=tangent * phase.xdot,
        yddot=(span * v2 + k * p2) * phase.xdot**2 + tangent * phase.xddot,
        stiffness=jnp.broadcast_to(stiffness, tangent.shape), damping=jnp.broadcast_to(damping, tangent.shape),
        tangent=tangent,
    )


#: SSDMP's played table spans ``SSDMP_SPAN tau`` of nominal time (``x = e^-12`` at its end:
#: the DMP has converged; past it the reference rests at the table's last point).
SSDMP_SPAN = 3.0
#: Below this fraction of its peak speed the played DMP rests: SSDMP's ``t_hat`` fades out.
REST_SPEED = 0.02


def ssdmp_guide(params: DMPParams, task: Task, settings: GuideSettings):
    """SSDMP's guide (Nemec et al. 2018): the DMP played at the speed factor ``nu``, the human's
    force along the motion setting ``nu``, the hand compliant along and across the path.

    ``theta' = nu`` with ``nu* = clip(1 + F_h . t_hat / F_0, 0, nu_max)`` (lag 50 ms), ``t_hat =
    Y'(theta) / max(||Y'(theta)||, v_rest)`` the DMP's path tangent in its own time (defined when
    ``nu = 0``, unlike the direction of ``y'``), ``v_rest`` :data:`REST_SPEED` of its peak speed:
    where the DMP itself rests (its demonstrated pauses) the direction of motion is undefined,
    ``t_hat`` fades to 0 and ``nu* -> 1`` (it resumes on its own). The reference ``Y(theta)`` (:func:`played_reference`) is tracked by eq. (28) with the
    GDMP's gains ``K = alpha beta``, ``D = alpha`` and ``F_h`` entering (``force_gain = 1``): a
    human who holds the hand still sets ``nu -> 0`` and stops the reference where it is, against
    a finite stiffness; released, ``nu`` returns to 1. ``nu >= 0``: it never runs backwards.
    """
    gains = default_gains(1)
    table = played_table(params, SSDMP_SPAN * params.tau)
    speeds = jnp.linalg.norm(played_reference(table, params, phase_state(jnp.linspace(0.0, table.s_f, 512), 1.0), task,
                                              0.0, 0.0).tangent, axis=-1)
    floor = REST_SPEED * jnp.max(speeds)

    def pushed(inputs):
        tangent = inputs.reference.tangent
        along = inputs.force @ tangent / jnp.maximum(jnp.linalg.norm(tangent), floor)
        return jnp.clip(1.0 + along / settings.force_scale, 0.0, settings.nu_max)

    law = speed_scaled(params.tau, params.alpha_x, target=pushed, played=True)
    reference = lambda phase: played_reference(table, params, phase, task, gains.alpha[0] * gains.beta[0],  # noqa: E731
                                               gains.alpha[0])
    return lambda loop: Guide(reference=reference, law=law, x_end=params.tau, force_gain=1.0)


def classical_primitives() -> tuple[Primitive, ...]:
    """The registry entries ``dmp``, ``tcdmp`` and ``ssdmp``.

    Their clocks, over ``duration`` (default the demonstrated one) plus ``settle`` seconds:
    ``dmp`` the canonical system with ``tau = duration``; ``tcdmp`` the temporal coupling law
    with ``tau_nom = duration`` and no limits (so it equals ``dmp``; pass limits through
    :func:`~gdmp_jax.primitives.timing.temporal_coupling`); ``ssdmp`` the speed factor at
    ``nu = 1``.
    """

    def make(name, law, guide=None):
        def clock(params, task, dt, duration=None, settle: float = 0.0):
            duration = float(params.tau) if duration is None else float(_validation.positive("duration", duration))
            return law(params, task, duration), step_count(duration + settle, dt)

        return Primitive(
            name=name,
            fit=fit_dmp,
            reference=dmp_reference,
            clock=clock,
            demonstrated=lambda params: Task(start=params.start, goal=params.goal),
            check_task=_check_task,
            reversible=False,
            params_type=DMPParams,
            options=(Option("--n-basis", "n_basis", int, default=50, help="number of RBFs"),),
            check_options=check_n_basis,
            check_params=lambda params: check_fields(params, POSITIVE_FIELDS),
            guide=guide,
        )

    return (
        make("dmp", lambda p, task, T: canonical(T, p.alpha_x), dmp_guide),
        make("tcdmp", lambda p, task, T: temporal_coupling(p, task, T)),
        make("ssdmp", lambda p, task, T: speed_scaled(T, p.alpha_x), ssdmp_guide),
    )
