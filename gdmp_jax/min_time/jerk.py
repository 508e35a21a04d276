"""Jerk-limited minimum time (eq. 23-26 with the jerk rows): an interior point method on IPOPT's formulation.

The formulation is the one of :func:`gdmp_jax.peers.ipopt_min_time` (the authors', facts.md
section 2): ``N`` uniform intervals of time ``h = T_f / N``, the jerk constant on each and
integrated exactly, rest at both ends or ``sdot`` given there with ``sddot = 0``
(:class:`~gdmp_jax.min_time.limits.Boundary`), every limit of (24)-(26) at the grid points and
the jerk on every interval. So ``T_f`` equals IPOPT's on the same ``N`` (to the solvers'
tolerances), and converges to the continuous optimum from above as ``N`` grows (facts.md section 5). The
phase is a cubic B-spline on the time knots (:mod:`~gdmp_jax.min_time._jerk_rows`); a
primal-dual interior point method with Mehrotra's predictor-corrector
(:mod:`~gdmp_jax.min_time._interior`) solves for its ``N - 3`` free control points and ``h``
with O(N) band solves (:mod:`~gdmp_jax.min_time._banded`), in a ``while_loop`` that ``vmap``s.

Start: the exact second-order solution (:mod:`~gdmp_jax.min_time.topp`, on ``2 N`` intervals of
``s``) averaged over a window of ``2 max|sddot| / sdddot_max`` (the time a jerk-limited ramp
takes to reverse the acceleration; centred on a moving end, the phase continued at its speed),
slowed down until it meets every row by a margin. A moving end's control points follow ``h``, so
slowing that average would break the rows next to it (the former start: 76 times too slow and
still infeasible there at N = 1,024); moving ends start instead from :func:`_moving_start`: the
second-order solution with the end speeds raised by the margin and held for half a window at
each moving end, averaged (exactly the end's straight line there) and slowed back, by the margin
in the middle and by the end speeds' own factor at the ends (a C2 time warp), so that every row
holds at the start, those next to the ends included. Their Newton steps take one step of
iterative refinement and their jerk rows nested differences (their rounding floor was the rows'
residual, ~1e-8 at N = 1,024, the stopping bound). Problems at rest keep the rest-only solver's
start and steps; a call whose ends are rest on the host compiles that solver alone, bit for bit.
Finish: the last iterate's shape is slowed to meet every row exactly (``h`` = the largest time
any row needs, as the gradient solver's finish), so the phase meets every limit at every knot
and on every interval; moving ends' control points are held at the last ``h``, so their speeds
are ``v h_last / h``, within ~1e-9 of ``v`` (the rows' residual is then held to ``1e2 tol``, or to
what the jerk rows resolve on fine grids: :data:`~gdmp_jax.min_time._interior.RESOLUTION`). The
rows at the end knots do not depend on ``h``: with ``sddot = 0`` they cap the end speeds
(:func:`check_end_speeds`).
``jax.grad`` of ``T_f`` with respect to the limits, the paths, ``eta`` and the end speeds is the
envelope theorem's ``dT_f / dtheta = N h_0 sum_i lambda_i dg_i / dtheta`` at the solution; the
samples carry no gradient.
"""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation, programs
from gdmp_jax.min_time import _jerk_rows as rows_
from gdmp_jax.min_time._interior import interior_point
from gdmp_jax.min_time.exact import check_boundary_states
from gdmp_jax.min_time.limits import Boundary, Limits, broadcast_problem
from gdmp_jax.min_time.ratios import MinTimePhase, derivative_ratios
from gdmp_jax.min_time.topp import topp

__all__ = ["JerkSolution", "check_end_speeds", "check_intervals", "jerk_topp", "sample_knots", "solve"]

#: The most interior-point iterations (8-25 are taken on the tested problems; see docs/min-time.md).
ITERATIONS = 100


class JerkSolution(NamedTuple):
    """The solution on its time grid.

    Attributes
    ----------
    c : (..., N + 3) B-spline control points ``c_-1 .. c_N+1``. h : (...) knot spacing in time.
    T_f : (...) duration ``N h`` (its gradient: the envelope theorem).
    iterations : (...) interior-point iterations taken. converged : (...) whether the method met
    its tolerances. gap : (...) the last total complementarity (a bound on the relative error
    of ``T_f`` on this grid).
    """

    c: jax.Array
    h: jax.Array
    T_f: jax.Array
    iterations: jax.Array
    converged: jax.Array
    gap: jax.Array


def _running_integral(solution, t, ends):
    """``int_0^t s(t') dt'`` of a second-order solution (``s`` quadratic in ``t`` on each interval:
    exact), with ``s`` continued at the end speeds ``ends = (v0, v1)`` before the start and after
    the end (``0`` and ``s_f`` at rest)."""
    dt = jnp.diff(solution.t)
    v = jnp.sqrt(jnp.maximum(solution.x, 0.0))
    pieces = solution.s[:-1] * dt + v[:-1] * dt**2 / 2 + solution.u * dt**3 / 6
    at_knots = jnp.concatenate([jnp.zeros(1, dt.dtype), jnp.cumsum(pieces)])
    inside = jnp.clip(t, 0.0, solution.T_f)
    i = jnp.clip(jnp.searchsorted(solution.t, inside, side="right") - 1, 0, dt.shape[0] - 1)
    tau = inside - solution.t[i]
    value = at_knots[i] + solution.s[i] * tau + v[i] * tau**2 / 2 + solution.u[i] * tau**3 / 6
    before, after = jnp.minimum(t, 0.0), jnp.maximum(t - solution.T_f, 0.0)
    return value + solution.s[-1] * after + ends[0] * before**2 / 2 + ends[1] * after**2 / 2


def _averaged(solution, s_f, N: int, width, ends, slow=None):
    """Control points ``c_1 .. c_N-2`` (N - 3,) and ``h``: ``solution`` averaged over ``width``
    (module docstring), with ``s`` continued at the end speeds ``ends``; a window is centred on a
    moving end, and a resting end adds half a window. With ``slow = (a, b, m)`` the average's time
    ``sigma(t)`` runs at ``1 / m`` in the middle and at ``a`` (the start) and ``b`` (the end) at the
    ends, joined over half the duration each by quintic smoothsteps (C2: the jerk stays bounded;
    shorter joins broke the task rows of the test's task norms at N = 2,048), ``h`` following;
    without it, at 1 (to be slowed uniformly)."""
    v0, v1 = ends
    shift = jnp.where(v0 > 0, width / 2, 0.0)  # centre the window on a moving start
    h = (solution.T_f + width - shift - jnp.where(v1 > 0, width / 2, 0.0)) / N
    if slow is None:
        t = jnp.arange(2, N - 1, dtype=h.dtype) * h + shift
    else:
        a, b, m = slow
        duration, tau = N * h, N * h / 2

        def integral(x):  # int_0^x of the smoothstep 10 u^3 - 15 u^4 + 6 u^5
            return x**4 * (2.5 - 3.0 * x + x**2)

        duration_slowed = m * (duration - (a - 1 / m) * tau / 2 - (b - 1 / m) * tau / 2)
        h = duration_slowed / N
        t = jnp.arange(2, N - 1, dtype=h.dtype) * h
        x0, x1 = jnp.clip(t / tau, 0.0, 1.0), jnp.clip((duration_slowed - t) / tau, 0.0, 1.0)
        t = (t / m + (a - 1 / m) * tau * (x0 - integral(x0)) + (b - 1 / m) * tau * (0.5 - x1 + integral(x1))
             + shift)
    c = (_running_integral(solution, t, (v0, v1)) - _running_integral(solution, t - width, (v0, v1))) / width
    return jnp.clip(c, 0.0, s_f), h


def _moving_start(problem: rows_.Problem, active, N: int, n_topp: int, margin: float, solution, width, second,
                  joints):
    """The start ``(c_free, h)`` for moving ends that meets every row, those next to the ends
    included: the second-order solution with the end speeds scaled by ``m`` (``margin``, or less
    where an end does not allow it), held at them for half a window next to each moving end (so
    that the average is exactly the end's straight line there), averaged, and slowed by ``margin``
    in the middle and by ``m`` at the moving ends, which brings the end speeds back to ``v0, v1``
    with the shape's own end control points."""
    dtype = problem.path.weights.dtype
    v0, v1 = (jnp.asarray(v, dtype) for v in problem.ends)
    s_f = problem.path.s_f
    delta = s_f / n_topp
    caps = rows_.end_speeds(problem, active)  # the end rows (sddot = 0 there) cap each end speed

    def room(v, cap, x_near):  # the largest scale an end allows (inf at rest)
        return jnp.where(v > 0, jnp.minimum(cap, jnp.sqrt(jnp.maximum(x_near, 0.0))) / jnp.where(v > 0, v, 1.0),
                         jnp.inf)

    # at the start: controllable (K) over the held stretch; at the end: the solution's speed where
    # the held stretch begins (a faster one is reachable there, and is held to the end)
    held = [margin * v * width / 2 + delta for v in (v0, v1)]
    K_start = jnp.min(jnp.where(solution.s <= held[0], solution.K, jnp.inf))
    x_end = jnp.interp(s_f - held[1], solution.s, solution.x)
    m = jnp.clip(jnp.minimum(room(v0, caps[0], K_start), room(v1, caps[1], x_end)), 1.0, margin)
    V0, V1 = m * v0, m * v1
    reach = [m * v * width / 2 + delta for v in (v0, v1)]  # hold the scaled end speeds over half a window

    def cap(s):
        return jnp.where((V0 > 0) & (s < reach[0]), V0**2, jnp.where((V1 > 0) & (s > s_f - reach[1]), V1**2, jnp.inf))

    scaled = topp(problem.path, problem.lim, problem.eta, joints, n_topp, second, x_cap=cap, sdot_start=V0,
                  sdot_end=V1)
    rate = [jnp.where(v > 0, 1 / m, 1 / margin) for v in (v0, v1)]  # a resting end is slowed as the middle
    return _averaged(scaled, s_f, N, width, (V0, V1), (rate[0], rate[1], margin))


def _start(problem: rows_.Problem, active, N: int, n_topp: int, margin: float = 1.1, moving: bool = False):
    """The start ``(c_free (N - 3,), h)`` (module docstring) and the second-order solution's
    ``(K_0, x_N)`` (for :func:`~gdmp_jax.min_time.exact.check_boundary_states`). At rest every row
    holds at ``h / margin``. With ``moving`` (static) the problems with a moving end start from
    :func:`_moving_start` instead (the rest problems' start is unchanged)."""
    second = tuple(name for name in active if name != "sdddot")
    joints = problem.joint_path if ("joint_v" in active or "joint_a" in active) else None
    v0, v1 = (jnp.asarray(v, problem.path.weights.dtype) for v in problem.ends)
    solution = topp(problem.path, problem.lim, problem.eta, joints, n_topp, second, sdot_start=v0, sdot_end=v1)
    jerk = problem.lim.sdddot if "sdddot" in active else jnp.inf
    width = jnp.where(jnp.isfinite(jerk), 2 * jnp.max(jnp.abs(solution.u)) / jerk, 0.0)
    width = jnp.maximum(width, solution.T_f / N)
    c, h = _averaged(solution, problem.path.s_f, N, width, (v0, v1))
    h0 = margin * rows_.required_h(rows_.control_points(c, problem.path.s_f, h, (v0, v1)), problem, active)
    if moving:
        c_m, h_m = _moving_start(problem, active, N, n_topp, margin, solution, width, second, joints)
        lane = (v0 != 0) | (v1 != 0)
        c, h0 = jnp.where(lane, c_m, c), jnp.where(lane, h_m, h0)
    return c, h0, (solution.K[0], solution.x[-1])


def jerk_topp(path, lim: Limits, eta=None, joint_path=None, n_intervals: int = 512,
              active: tuple[str, ...] = ("sdot", "sddot", "sdddot", "task_v", "task_a", "joint_v", "joint_a"),
              iterations: int = ITERATIONS, tol: float = 1e-10, n_topp: int | None = None,
              ends=(0.0, 0.0), moving: bool = True) -> tuple[JerkSolution, tuple]:
    """The minimum-time phase under every limit of (24)-(26), the jerk included (module docstring).

    Parameters
    ----------
    path : GeometricPath ``y*(s)`` of one problem (``vmap`` for batches).
    lim : :class:`~gdmp_jax.min_time.Limits` of one problem (``joint_torque`` is not used).
    eta : (d,) scaling ``E`` of (25); default ones. joint_path : ``q*(s)`` for (26), or None.
    n_intervals : time intervals N (>= 4). active : the constraint groups (static; groups whose
        limits are infinite may be left out).
    iterations : the most interior-point iterations. tol : the bound on the total
        complementarity (the relative error of ``T_f`` on the grid); the rows' residuals stop at
        ``1e3 tol`` (``1e2 tol`` with moving ends), the dual residual at
        :data:`~gdmp_jax.min_time._interior.DUAL_TOL`.
    n_topp : intervals of the second-order start (default 2 N).
    ends : ``(v0, v1)``, ``sdot`` at both ends (``sddot`` is 0 there); default rest.
    moving : (static) whether ``ends`` may be other than rest: the problems with a moving end
        then take their own start, nested jerk rows and refined Newton steps (the rest problems
        take those of ``moving=False``, equal to rounding: XLA fuses the larger graph
        differently, ~1e-14 measured); False only where ``ends`` are rest (the rest-only solver).

    Returns
    -------
    JerkSolution, and the start's ``(K_0, x_N)`` for
    :func:`~gdmp_jax.min_time.exact.check_boundary_states`. With moving ends the finish holds
    the end control points at the last iterate's ``h``, so the end speeds are ``v h_last / h``
    (within the rows' residual of ``v``).
    """
    dtype = path.weights.dtype
    eta = jnp.ones(path.weights.shape[-1], dtype) if eta is None else jnp.asarray(eta, dtype)
    N = int(n_intervals)
    ends = tuple(jnp.asarray(v, dtype) for v in ends)
    problem = rows_.Problem(path=path, eta=eta, joint_path=joint_path, lim=lim, ends=ends)
    held = jax.lax.stop_gradient(problem)
    c0, h0, reach = _start(held, active, N, 2 * N if n_topp is None else int(n_topp), moving=moving)
    state = interior_point(held, active, c0, h0, iterations, tol, refine=moving)
    c_held = rows_.control_points(state.c, held.path.s_f, state.h, held.ends)
    h = rows_.required_h(c_held, held, active, moving)
    # the envelope theorem: dT_f / dtheta = N h0 sum_i lambda_i dg_i / dtheta (objective h / h0)
    g, _ = rows_.rows(rows_.control_points(state.c, path.s_f, state.h, ends), state.h, problem, active, moving)
    change = sum(jnp.sum(l_ * (x - jax.lax.stop_gradient(x))) for l_, x in zip(state.lam, g))
    return JerkSolution(c=c_held, h=h, T_f=N * (h + h0 * change), iterations=state.it, converged=state.done,
                        gap=state.gap), reach


def sample_knots(solution: JerkSolution, nested=False):
    """``t, s, sdot, sddot, sdddot`` at the N + 1 knots; ``sdddot`` at knot ``k`` is that of
    interval ``k`` (of interval N - 1 at the last knot); ``nested``: as in
    :func:`~gdmp_jax.min_time._jerk_rows.knot_values`."""
    local, iota = rows_.knot_values(solution.c, nested)
    h = solution.h
    t = jnp.arange(local.shape[0], dtype=h.dtype) * h
    return t, local[:, 0], local[:, 1] / h, local[:, 2] / h**2, jnp.concatenate([iota, iota[-1:]]) / h**3


def check_intervals(n_intervals) -> None:
    """``ValueError`` unless the grid of ``n_intervals`` time intervals is an integer in [4, MAX_STEPS]."""
    if int(n_intervals) != n_intervals or not 4 <= n_intervals <= _validation.MAX_STEPS:
        raise ValueError(f"the jerk method's grid n_cells * oversample = {n_intervals} time intervals must be an "
                         f"integer in [4, {_validation.MAX_STEPS:,}]")


@functools.partial(programs.jit, static_argnames=("batch_shape", "shared", "active", "n_intervals", "moving"))
def _solve(path, eta, joint_path, lim, ends, batch_shape, shared, active, n_intervals, moving=True):
    """:func:`jerk_topp` over the broadcast batch (one ``vmap``), sampled at the knots, with its
    ``converged`` flags and, for the boundary checks, ``(K_0, x_N)`` and the end rows' largest speeds."""
    lim, eta = broadcast_problem(path, lim, eta, joint_path, batch_shape)
    ends = tuple(jnp.broadcast_to(x, batch_shape) for x in ends)

    def single(path_, eta_, joint_path_, lim_, ends_):
        solution, reach = jerk_topp(path_, lim_, eta_, joint_path_, n_intervals, active, ends=ends_, moving=moving)
        t, s, sdot, sddot, sdddot = sample_knots(solution, (ends_[0] != 0) | (ends_[1] != 0) if moving else False)
        ratios = derivative_ratios(s, sdot, sddot, sdddot, path_, lim_, eta_, joint_path_)
        caps = rows_.end_speeds(rows_.Problem(path=path_, eta=eta_, joint_path=joint_path_, lim=lim_), active)
        return MinTimePhase(t=t, s=s, sdot=sdot, sddot=sddot, sdddot=sdddot, T_f=solution.T_f, ratios=ratios,
                            max_ratio=jnp.max(ratios)), solution.converged, reach, caps

    fn = single
    for _ in range(len(batch_shape)):
        fn = jax.vmap(fn, in_axes=tuple(None if sh else 0 for sh in shared) + (0,))
    return fn(path, eta, joint_path, lim, ends)


def check_end_speeds(boundary: Boundary, caps) -> None:
    """``ValueError`` naming the largest feasible value where a boundary speed breaks a limit at
    its end with ``sddot = 0`` there; ``caps`` (..., 2) of :func:`~gdmp_jax.min_time._jerk_rows.end_speeds`."""
    caps = np.asarray(caps, float)
    for index, name in enumerate(Boundary._fields):
        value = np.broadcast_to(np.asarray(boundary[index], float), caps.shape[:-1])
        bad = value > caps[..., index] * (1 + 1e-9)
        if np.any(bad):
            k = np.unravel_index(np.argmax(bad), bad.shape)
            lane = f" (problem {k})" if bad.ndim else ""
            raise ValueError(f"boundary {name}={value[k]:.6g} is infeasible{lane}: with sddot = 0 at the end it breaks "
                             f"a limit there; the largest feasible {name} is {caps[k + (index,)]:.6g}")


def solve(path, eta, joint_path, lim: Limits, batch_shape: tuple, shared: tuple, active: tuple, n_intervals: int,
          concrete: bool, boundary: Boundary = Boundary()) -> MinTimePhase:
    """The jerk method of :func:`~gdmp_jax.min_time.min_time_phase` on checked inputs (``eta``
    None for ones), one compiled call; with concrete inputs the boundary speeds are checked
    (:func:`~gdmp_jax.min_time.exact.check_boundary_states` on the second-order start, and
    :func:`check_end_speeds`), and a ``RuntimeWarning`` names the problems where the interior
    point method stopped at its iteration limit (their phases meet every limit, but may be
    slower than the optimum).

    Raises
    ------
    ValueError
        Infeasible boundary speeds.
    """
    ends = tuple(jnp.asarray(x, path.weights.dtype) for x in boundary)  # arrays: one compilation for any values
    # rest at both ends (known on the host) compiles the rest-only solver, without the moving ends' parts
    moving = not _validation.is_concrete(boundary) or any(bool(np.any(np.asarray(x) != 0)) for x in boundary)
    out, converged, reach, caps = _solve(path, eta, joint_path, lim, ends, batch_shape=batch_shape, shared=shared,
                                         active=active, n_intervals=n_intervals, moving=moving)
    if concrete:
        converged, reach, caps = jax.device_get((converged, reach, caps))
        check_boundary_states(boundary, *reach)
        check_end_speeds(boundary, caps)
        converged = np.asarray(converged)
        if not np.all(converged):
            warnings.warn(f"the jerk-limited solver stopped at {ITERATIONS} iterations before converging on "
                          f"{int(np.sum(~converged))} of {converged.size} problem(s): their phases meet every limit "
                          f"but may be slower than the optimum", RuntimeWarning, stacklevel=3)
    return out
