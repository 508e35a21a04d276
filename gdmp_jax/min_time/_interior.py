"""The interior point method of :mod:`~gdmp_jax.min_time.jerk`: minimise ``h`` subject to the rows of
:mod:`~gdmp_jax.min_time._jerk_rows`.

A primal-dual method with slacks ``s`` (``g + s = 0``, ``s, lambda > 0``) and Mehrotra's
predictor-corrector: per iteration the Newton matrix ``J^T (lambda / s) J`` is factored once
(:func:`~gdmp_jax.min_time._jerk_rows.normal_factor`) and solved twice, for the affine step and
for the centred, corrected one; the steps stay 0.995 of the way to the boundary of ``s`` and
``lambda`` (separately) and ``h`` shrinks at most by half. The matrix holds, of the rows'
curvature ``sum lambda_i grad^2 g_i``, only the Gauss-Newton part of the task rows (squares
``|w|^2``: ``2 lambda_i J_w^T J_w``, :func:`~gdmp_jax.min_time._jerk_rows.curvature`; without
it the quartic acceleration rows stall the iteration at step lengths ~1e-2): it stays positive
definite, the iteration still converges to a KKT point (the residuals are exact), and where as
many rows bind as there are unknowns (minimum time's bang-bang structure) the step is Newton's.
The objective is ``h / h_ref``, so the total complementarity ``s^T lambda`` bounds the relative
error of ``h``. The centring target has a floor (``MU_FLOOR``), and the method stops, without a
further step, where the complementarity is below ``tol``, every row's residual below ``1e3 tol``
(``1e2 tol`` with moving ends: the finish's relative change of ``h``, and so of the end speeds,
is about that residual; at N = 1024 the residual stalls at ~7e-9, so ``tol`` is out of reach;
on grids where the jerk rows resolve less, the bound follows them: ``RESOLUTION``) and the
relative dual residual below ``DUAL_TOL``. With ``refine`` (moving ends) each Newton solve takes
one step of iterative refinement, ``dz += M^-1 (r - M dz)`` with ``M dz`` from the rows' products
(:func:`~gdmp_jax.min_time._jerk_rows.normal_times`): the factor of ``J^T (lambda / s) J`` loses
digits as ``lambda / s`` spreads; without it the insertion demonstration's moving end at N =
1,024 stops at the iteration limit (measured, with the same start; 18 iterations with it).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from gdmp_jax.min_time import _banded
from gdmp_jax.min_time import _jerk_rows as rows_

__all__ = ["State", "interior_point"]

_tm = jax.tree_util.tree_map

#: The centring target ``sigma mu`` stays above ``MU_FLOOR tol / m`` (m rows): the total
#: complementarity settles at a tenth of ``tol`` instead of falling to ~1e-27, where the normal
#: equations (``lambda / s`` up to ~1e25) lose the multipliers and the iterates drift.
MU_FLOOR = 0.1
#: With moving ends the rows' residual stops at ``RESOLUTION eps s_f / (sdddot_max h^3)`` where
#: that is above ``1e2 tol``: a control point is known to half an ulp of ``s_f``, so the jerk rows
#: (third differences over ``sdddot_max h^3``) to ``~2 eps s_f / (sdddot_max h^3)`` (measured
#: 6.9e-9 at N = 1,024 on the insertion demonstration with ``|sdddot| <= 10``: the rows' residual
#: settles there, above ``1e2 tol``); four times that.
RESOLUTION = 8.0
#: The bound on the relative dual residual: the normal equations' rounding holds it at 1e-5 to
#: 2e-5 near the optimum (measured on the S-curve and the Panda joint problem).
DUAL_TOL = 1e-4


class State(NamedTuple):
    """The iterate: free control points ``c`` (N - 3,), ``h``, slacks and multipliers (shaped like
    the rows), the iteration count, whether it has converged, and its last measures."""

    c: jax.Array
    h: jax.Array
    slack: tuple
    lam: tuple
    it: jax.Array
    done: jax.Array
    gap: jax.Array
    residual: jax.Array


def _total(tree):
    return sum(jnp.sum(x) for x in jax.tree_util.tree_leaves(tree))


def _largest(tree):
    return functools.reduce(jnp.maximum, [jnp.max(jnp.abs(x), initial=0.0) for x in jax.tree_util.tree_leaves(tree)])


def _to_boundary(x, dx, fraction):
    """The largest step in [0, 1] with every ``x + step dx >= (1 - fraction) x``."""
    steps = [jnp.min(jnp.where(d < 0, -fraction * v / jnp.where(d < 0, d, -1.0), 1.0), initial=1.0)
             for v, d in zip(jax.tree_util.tree_leaves(x), jax.tree_util.tree_leaves(dx))]
    return functools.reduce(jnp.minimum, steps)


def _iterate(state: State, problem, active, h_ref, tol: float, regularise: float, refine: bool = False) -> State:
    """The measures at ``state`` and, unless it has converged, one predictor-corrector step (with
    ``refine``, static, the Newton steps of the problems with a moving end are refined once)."""
    c = rows_.control_points(state.c, problem.path.s_f, state.h, problem.ends, problem.accels)
    g, J = rows_.rows(c, state.h, problem, active, refine)
    m = sum(x.size for x in jax.tree_util.tree_leaves(g))
    first = state.it == 0  # the start's slacks and multipliers (:func:`interior_point`), from these rows
    s = _tm(lambda x, g_: jnp.where(first, jnp.maximum(-g_, 1e-8), x), state.slack, g)
    lam = _tm(lambda x, s_: jnp.where(first, 1.0 / (m * s_), x), state.lam, s)
    r_p = _tm(jnp.add, g, s)
    mu = _total(_tm(jnp.multiply, s, lam)) / m
    v, v_h = rows_.transpose_times(J, lam)
    scale_c, scale_h = rows_.transpose_times(_tm(jnp.abs, J), lam)
    dual = jnp.maximum(jnp.max(jnp.abs(v), initial=0.0) / (jnp.max(scale_c, initial=0.0) + 1e-300),
                       jnp.abs(v_h + 1.0 / h_ref) / (scale_h + 1.0 / h_ref))
    residual = _largest(r_p)
    moving = rows_.moving(problem)  # the finish then moves the end speeds (and accelerations)
    if refine:  # and with moving ends no closer than the jerk rows resolve (RESOLUTION)
        jerk = problem.lim.sdddot if "sdddot" in active else jnp.inf
        floor = RESOLUTION * jnp.finfo(c.dtype).eps * problem.path.s_f / (jerk * state.h**3)
        limit = jnp.where(moving, jnp.maximum(1e2 * tol, floor), 1e3 * tol)
    else:
        limit = jnp.where(moving, 1e2, 1e3) * tol
    done = (mu * m <= tol) & (residual <= limit) & (dual <= DUAL_TOL)
    curvature = rows_.curvature(c, state.h, lam[0], problem, active)
    weight = _tm(jnp.divide, lam, s)
    factor = rows_.normal_factor(J, weight, regularise, curvature)

    def direction(omega):
        u, u_h = rows_.transpose_times(J, omega)
        rhs = (-u, -(1.0 / h_ref + u_h))
        dc, dh = _banded.solve(factor, *rhs)
        if refine:  # one step of iterative refinement on the normal equations, for moving ends
            Mc, Mh = rows_.normal_times(J, weight, dc, dh, curvature)
            ec, eh = _banded.solve(factor, rhs[0] - Mc, rhs[1] - Mh)
            dc, dh = jnp.where(moving, dc + ec, dc), jnp.where(moving, dh + eh, dh)
        return dc, dh, _tm(lambda r, jd: -r - jd, r_p, rows_.times(J, dc, dh))

    _, _, ds_a = direction(_tm(lambda l_, r, s_: l_ * r / s_, lam, r_p, s))
    dl_a = _tm(lambda l_, d, s_: -l_ - l_ * d / s_, lam, ds_a, s)
    a_p, a_d = _to_boundary(s, ds_a, 1.0), _to_boundary(lam, dl_a, 1.0)
    mu_aff = _total(_tm(lambda s_, d, l_, e: (s_ + a_p * d) * (l_ + a_d * e), s, ds_a, lam, dl_a)) / m
    sigma = jnp.clip(mu_aff / mu, 0.0, 1.0) ** 3
    target = jnp.maximum(sigma * mu, MU_FLOOR * tol / m)
    cross = _tm(jnp.multiply, ds_a, dl_a)
    dc, dh, ds = direction(_tm(lambda x, l_, r, s_: (target - x + l_ * r) / s_, cross, lam, r_p, s))
    dl = _tm(lambda s_, l_, x, d: (target - s_ * l_ - x - l_ * d) / s_, s, lam, cross, ds)
    a_p = jnp.minimum(_to_boundary(s, ds, 0.995), jnp.where(dh < 0, 0.5 * state.h / jnp.maximum(-dh, 1e-300), 1.0))
    a_p, a_d = jnp.where(done, 0.0, a_p), jnp.where(done, 0.0, _to_boundary(lam, dl, 0.995))
    return State(c=state.c + a_p * dc, h=state.h + a_p * dh, slack=_tm(lambda x, d: x + a_p * d, s, ds),
                 lam=_tm(lambda x, d: x + a_d * d, lam, dl), it=state.it + jnp.where(done, 0, 1), done=done,
                 gap=mu * m, residual=residual)


def interior_point(problem, active, c0, h0, iterations: int, tol: float, regularise: float = 1e-12,
                   refine: bool = False) -> State:
    """The method from ``(c0 (N - 3,), h0)``, which should meet every row: the last :class:`State`.
    With ``refine`` (static) the Newton steps of a problem with a moving end take one step of
    iterative refinement (module docstring); those at rest are unchanged.

    The slacks start at the rows' margins (at least 1e-8) and the multipliers at
    ``1 / (m s)``, ``m`` the number of rows (about the multipliers of the objective ``h / h0``);
    the first iteration sets both from the rows it evaluates, so the program holds the rows once
    (with ``iterations = 0`` they stay zero).
    """
    shapes = jax.eval_shape(lambda c, h: rows_.rows(rows_.control_points(c, problem.path.s_f, h, problem.ends,
                                                                          problem.accels), h, problem, active, refine)[0],
                            c0, h0)
    zeros = _tm(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
    one = jnp.ones((), c0.dtype)
    state = State(c=c0, h=h0, slack=zeros, lam=zeros, it=jnp.zeros((), jnp.int32), done=jnp.zeros((), bool), gap=one,
                  residual=one)
    return jax.lax.while_loop(lambda st: (st.it < iterations) & ~st.done,
                              lambda st: _iterate(st, problem, active, h0, tol, regularise, refine), state)
