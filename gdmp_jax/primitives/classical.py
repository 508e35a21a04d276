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
phase is a decaying canonical variable.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax._options import Option
from gdmp_jax.primitives._base import PhaseState, Primitive, Reference, Task, step_count
from gdmp_jax.primitives._checks import check_fields, check_n_basis
from gdmp_jax.primitives._demo import smoothed_demo
from gdmp_jax.primitives._forcing import DEGENERATE, forcing
from gdmp_jax.primitives._guide import Guide, GuideSettings
from gdmp_jax.primitives.timing import canonical, speed_scaled, temporal_coupling

__all__ = ["DMPParams", "fit_dmp", "forcing", "dmp_reference", "smoothed_demo", "classical_primitives"]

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
    scale = np.where(np.abs(goal - start) <= DEGENERATE, 1.0, goal - start)
    s_t = x[:, None] * scale
    centres = np.exp(-alpha_x * np.linspace(0.0, 1.0, int(n_basis)))
    gaps = np.abs(np.diff(centres))
    widths = 1.0 / np.concatenate([gaps, gaps[-1:]]) ** 2
    psi = np.exp(-widths * (x[:, None] - centres) ** 2)  # (n, N)
    weights = (psi.T @ (s_t * targets)) / np.maximum(psi.T @ (s_t**2), 1e-300)
    return DMPParams(*(jnp.asarray(np.asarray(v, dtype=float)) for v in
                       (weights, centres, widths, start, goal, tau, alpha, beta, alpha_x)))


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


def ssdmp_guide(params: DMPParams, task: Task, settings: GuideSettings):
    """SSDMP's guide: ``nu* = clip(1 + F_h . v_hat / F_0, 0, nu_max)``, ``v_hat`` the direction of
    its own velocity (pushing along the motion speeds it up, holding back stops it)."""

    def pushed(inputs):
        speed = jnp.linalg.norm(inputs.ydot)
        direction = inputs.ydot / jnp.maximum(speed, 1e-9)
        along = jnp.where(speed > 1e-6, inputs.force @ direction, 0.0)
        return jnp.clip(1.0 + along / settings.force_scale, 0.0, settings.nu_max)

    reference = lambda phase: dmp_reference(params, phase, task)  # noqa: E731
    return lambda loop: Guide(reference=reference, law=speed_scaled(params.tau, params.alpha_x, target=pushed),
                              x_end=jnp.ones(()), initial=task.start, force_gain=0.0)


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
