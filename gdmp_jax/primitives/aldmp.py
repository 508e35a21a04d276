"""ALDMP, the arc-length DMP (GasPar, Nemec, Morimoto & Ude, RAS 2018), as its paper defines it
and as the GDMP paper discusses it (Sect. 4.4, eq. 22, Remark 1).

The classical DMP (eq. 1-2) with the arc length ``lambda`` of the demonstration in place of time::

    L z_l = alpha (beta (g - y) - z) + f(x),   L y_l = z,   L x_l = -alpha_x x      (._l = d/d lambda)

``L = lambda(T)``, ``f`` the classical forcing term gated by its own canonical phase ``x =
exp(-alpha_x lambda / L)`` (it vanishes as ``x -> 0``, leaving the goal attractor), learned by LWR
(:func:`~gdmp_jax.primitives.classical.lwr`) in ``lambda``. The speed ``lambda'(t)`` is encoded
separately, as the demonstration's ``lambda(t)`` (the primitive's own clock).

The arc length is that of the raw demonstration, pauses and all: ``lambda(t) = int_0^t ||y'|| dt``
of the filtered recording (Gaussian, ``smoothing``), with no segmentation. Eq. (22) relabels each
time sample ``t_k`` by ``lambda_k``; ``y(lambda)`` is resampled on a uniform ``lambda`` grid and
differentiated there (the chain rule ``y_ll = (y'' - y_l lambda'') / lambda'^2`` is 0/0 at every
start from rest). Where the hand is held exactly still, ``lambda' = 0``: ``lambda(t)`` is not
injective, ``sigma^-1`` of eq. (22) does not exist, and the held samples collapse to one
``lambda`` (the first is kept). Where the hand creeps (the drift of a pause, the tremor the
filter leaves), ``lambda(t)`` stays injective but the creep becomes a short stretch of ``y(lambda)``
whose direction is the creep's and whose curvature is large: its forcing targets are many times
those of the motion and the kernels around that ``lambda`` average them into the weights. This is
the failure Sect. 4.4 attributes to ALDMP without segmentation; ``ALDMPParams.pause_targets``
reports it.

Reproduction: the DMP is integrated along ``lambda`` once (:func:`~gdmp_jax.primitives.classical.played_table`,
on ``[0, ALDMP_SPAN L]``, linear in the task), and read at the phase ``lambda`` (its own clock, the
admittance (27) on ``lambda`` in co-manipulation: ``F_r = Y_l(lambda)^T F_h``, the tangent of the
DMP in ``lambda``, whose norm is not held at 1). The hand follows ``Y(lambda)`` by (28) with the
GDMP's gains. Because ``Y`` is a function of ``lambda`` alone, a ``lambda`` that decreases retraces
it: the primitive is reversible in the sense of :func:`gdmp_jax.primitives.reproduce`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax._options import Option
from gdmp_jax.hermite import HermiteTable
from gdmp_jax.primitives._base import Primitive, Task
from gdmp_jax.primitives._checks import check_fields, check_n_basis
from gdmp_jax.primitives._demo import smoothed_demo
from gdmp_jax.primitives._guide import Guide, GuideSettings
from gdmp_jax.primitives.classical import DMPParams, lwr, played_reference, played_table
from gdmp_jax.primitives.gdmp import stretched_law
from gdmp_jax.primitives.timing import admittance
from gdmp_jax.scaling import default_gains

__all__ = ["ALDMPParams", "ALDMP_SPAN", "arc_length_targets", "fit_aldmp", "aldmp_guide", "aldmp_primitive"]

#: The DMP is integrated along ``[0, ALDMP_SPAN L]`` (``x = e^-8`` at the end: converged).
ALDMP_SPAN = 2.0


class ALDMPParams(NamedTuple):
    """An ALDMP.

    Attributes
    ----------
    dmp : DMPParams of the DMP in ``lambda`` (``tau = L``, the demonstrated arc length [m]).
    table : HermiteTable of its unit responses along ``lambda`` (:func:`played_table`).
    t, lam : (n,) the demonstrated arc length over time (the encoded speed).
    pause_targets : () the largest ``|f_t|`` of the creeping samples (``lambda'`` below 2 % of its
        peak) over the largest of the moving ones: how much the pauses weigh in the fit.
    """

    dmp: DMPParams
    table: HermiteTable
    t: jax.Array
    lam: jax.Array
    pause_targets: jax.Array


def arc_length_targets(t, y, alpha, beta, smoothing):
    """The demonstration in ``lambda`` (eq. 22) and the forcing targets of eq. (8) in ``lambda``.

    ``lambda(t)`` of the filtered recording; the samples with a repeated ``lambda`` (the hand held
    exactly still: ``lambda(t)`` not injective) keep only the first; ``y(lambda)`` is resampled on
    as many points, equally spaced in ``lambda``, and differentiated there:
    ``f_t = L^2 y_ll - alpha (beta (g - y) - L y_l)``.

    Returns
    -------
    grid (n,) times, lam (n,) ``lambda(t)``, and on the ``lambda`` grid lam_grid (n,): the speed
    ``lambda'`` where the demonstration passed there (n,), y (n, d) and targets (n, d).
    """
    grid, yd, ydot, _ = smoothed_demo(t, y, smoothing)
    dt = float(grid[1] - grid[0])
    speed = np.linalg.norm(ydot, axis=-1)
    lam = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)])
    distinct, first = np.unique(lam, return_index=True)
    lam_grid = np.linspace(0.0, lam[-1], len(grid))
    y_l0 = np.column_stack([np.interp(lam_grid, distinct, col[first]) for col in yd.T])
    step = lam_grid[1] - lam_grid[0] if lam[-1] > 0 else 1.0
    y_l = np.gradient(y_l0, step, axis=0)
    y_ll = np.gradient(y_l, step, axis=0)
    targets = lam[-1] ** 2 * y_ll - alpha * (beta * (y_l0[-1] - y_l0) - lam[-1] * y_l)
    return grid, lam, np.interp(lam_grid, distinct, speed[first]), lam_grid, y_l0, targets


def fit_aldmp(t, y, n_basis: int = 50, alpha: float = 25.0, beta: float | None = None, alpha_x: float = 4.0,
              smoothing: float = 0.05, n_knots: int = 4096) -> ALDMPParams:
    """Learn the DMP in the raw arc length ``lambda`` (see the module docstring).

    Parameters
    ----------
    t : (N,) times. y : (N, d) positions. n_basis : kernels, equally spaced in ``lambda``.
    alpha, beta, alpha_x : the DMP's gains (25, alpha / 4, 4, as the classical family).
    smoothing : Gaussian filter of the demonstration [s] (50 ms: the 8-12 Hz tremor is then
        below 1 % of itself). n_knots : steps of the integration along ``lambda``.

    Raises
    ------
    ValueError
        The demonstration never moves: its arc length is 0.
    """
    beta = alpha / 4.0 if beta is None else beta
    grid, lam, speed, lam_grid, yl, targets = arc_length_targets(t, y, alpha, beta, smoothing)
    length = float(lam[-1])
    if length <= 0:
        raise ValueError("aldmp: the demonstration never moves (arc length 0): there is no lambda to learn in")
    x = np.exp(-alpha_x * lam_grid / length)
    weights, centres, widths = lwr(x, targets, yl[0], yl[-1], n_basis, alpha_x)
    # How much the pauses weigh: the largest |f_t| where the demonstration creeps (lambda' below
    # 2 % of its peak) over the largest where it moves, on the lambda grid.
    creeping = speed < 0.02 * speed.max()
    size = np.max(np.abs(targets), axis=-1)
    ratio = float(size[creeping].max() / size[~creeping].max()) if creeping.any() else 0.0
    dmp = DMPParams(*(jnp.asarray(np.asarray(v, dtype=float)) for v in
                      (weights, centres, widths, yl[0], yl[-1], length, alpha, beta, alpha_x)))
    return ALDMPParams(dmp=dmp, table=played_table(dmp, ALDMP_SPAN * length, int(n_knots)),
                       t=jnp.asarray(grid - grid[0]), lam=jnp.asarray(lam), pause_targets=jnp.asarray(ratio))


def _reference(p: ALDMPParams, phase, task):
    gains = default_gains(1)
    return played_reference(p.table, p.dmp, phase, task, gains.alpha[0] * gains.beta[0], gains.alpha[0])


def aldmp_guide(params: ALDMPParams, task: Task, settings: GuideSettings):
    """ALDMP's guide: ``lambda`` by the admittance (27) of the loop's ``m, b``, ``F_r = Y_l^T F_h``,
    with its end stops at 0 and at the integrated span; the phase ends at ``L``.

    The DMP in ``lambda`` starts from rest, so ``Y_l(0) = z(0) / L = 0``: ``lambda = 0`` is an
    exact equilibrium of (27) (``F_r = 0`` whatever the force), and a phase started there never
    moves. The phase starts one integration knot in (``lambda_0 = span / n_knots``, 0.3 mm
    on the embedded demonstration), where ``Y_l`` is small but not zero and the human's push
    grows it (``docs/experiments.md``, Fig. 18-19).
    """
    at = lambda phase: _reference(params, phase, task)  # noqa: E731
    start = params.table.s_f / (params.table.values.shape[0] - 1)
    return lambda loop: Guide(reference=at, law=admittance(loop.admittance.m, loop.admittance.b, params.table.s_f,
                                                           s0=start), x_end=params.dmp.tau)


def _check_params(p: ALDMPParams) -> None:
    check_fields(p.dmp, ("tau", "alpha", "beta", "alpha_x"))
    if float(p.table.s_f) <= 0 or np.shape(p.table.values) != np.shape(p.table.slopes):
        raise ValueError("params/table: s_f must be > 0 and values and slopes of one shape")


def aldmp_primitive() -> Primitive:
    """The registry entry ``aldmp``; its clock replays the demonstrated ``lambda(t)``, its guide
    is the admittance (27) on ``lambda`` over the integrated span."""

    def clock(p, task, dt, duration=None, settle: float = 0.0):
        return stretched_law(np.asarray(p.t), np.asarray(p.lam), float(np.asarray(p.t)[-1]), dt, duration, settle,
                             dtype=p.table.values.dtype)

    return Primitive(
        name="aldmp",
        fit=fit_aldmp,
        reference=_reference,
        clock=clock,
        demonstrated=lambda p: Task(start=p.dmp.start, goal=p.dmp.goal),
        check_task=lambda p, task: None,
        reversible=True,
        params_type=ALDMPParams,
        options=(Option("--n-basis", "n_basis", int, default=50, help="number of kernels"),),
        check_options=check_n_basis,
        check_params=_check_params,
        describe=lambda p: {"arc_length_m": float(p.dmp.tau), "pause_targets": float(p.pause_targets)},
        guide=aldmp_guide,
    )
