"""Jerk-limited minimum time (eq. 23-26 with the jerk rows): an interior point method on IPOPT's formulation.

The formulation is the one of :func:`gdmp_jax.peers.ipopt_min_time` (the authors', facts.md
section 2): ``N`` uniform intervals of time ``h = T_f / N``, the jerk constant on each and
integrated exactly, rest at both ends or ``sdot`` and ``sddot`` (default 0) given there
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
(:func:`check_end_speeds`), with given end accelerations they bound each end's ``(sdot, sddot)``
(:func:`check_end_states`). An end acceleration ``a`` makes the end control points quadratic in
``h`` (:func:`~gdmp_jax.min_time._jerk_rows.control_points`); the start then adds to the moving
start's shape a bump of jerk at most half the limit that gives the end its acceleration
(:func:`_bump`), over a held stretch lengthened by the bump's time. Zero end accelerations (or
none given) compile the solver of before them, bit for bit.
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

__all__ = ["JerkSolution", "check_end_speeds", "check_end_states", "check_intervals", "jerk_topp", "sample_knots", "solve"]

#: The most interior-point iterations (8-25 are taken on the tested problems; see docs/min-time.md).
ITERATIONS = 100
#: Unrolling of the start's second-order scans (:func:`~gdmp_jax.min_time.topp.topp`'s default 8):
#: not unrolled, ``gdmp demo``'s solver has 15 % fewer HLO instructions (7,608), compiles and
#: loads faster, runs no slower, and gives the same ``T_f`` bit for bit.
START_UNROLL = 1
#: An end acceleration ``a`` enters the start as the bump ``a t^2 / 2 (1 - t / tau)^3`` over
#: ``tau = BUMP |a| / sdddot_max`` (at least four intervals): its jerk is at most ``9 |a| / tau``,
#: half the limit (:func:`_bump`).
BUMP = 18.0
#: ... and at most this share of the start's duration
BUMP_SHARE = 0.5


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


def _bump(t, a, tau, h):
    """The control points (at times ``t`` from the end) of ``e(t) = a t^2 / 2 (1 - t / tau)^3`` on
    ``[0, tau]`` (0 after; ``tau = 0``: none), ``e - h^2 e_2 / 6`` (``e_k`` its k-th derivative;
    exact for cubics): ``e``, ``e_1`` vanish at 0 and ``e_2(0) = a``, so added to a shape whose
    end is straight it gives that end the acceleration ``a`` and the end control points of
    :func:`~gdmp_jax.min_time._jerk_rows.control_points`; ``e, e_1, e_2`` vanish at ``tau``, and
    ``|e_3| <= 9 |a| / tau``, ``|e_1| <= 0.064 |a| tau``, ``e_2 / a`` in ``[-0.38, 1]``."""
    safe = jnp.where(tau > 0, tau, 1.0)
    u = jnp.clip(t / safe, 0.0, 1.0)
    value = a * t**2 / 2 * (1 - u) ** 3 - h**2 * a * (1 - 9 * u + 18 * u**2 - 10 * u**3) / 6
    return jnp.where((tau > 0) & (t < tau), value, 0.0)


def _moving_start(problem: rows_.Problem, active, N: int, n_topp: int, margin: float, solution, width, second,
                  joints):
    """The start ``(c_free, h)`` for moving ends that meets every row, those next to the ends
    included: the second-order solution with the end speeds scaled by ``m`` (``margin``, or less
    where an end does not allow it), held at them for half a window next to each moving end (so
    that the average is exactly the end's straight line there), averaged, and slowed by ``margin``
    in the middle and by ``m`` at the moving ends, which brings the end speeds back to ``v0, v1``
    with the shape's own end control points. With end accelerations (``problem.accels``) each
    moving end is held longer, by the time ``tau`` of its :func:`_bump`, which is added to the
    shape there (at a resting end's speed the bump is added to the shape's own ramp)."""
    dtype = problem.path.weights.dtype
    v0, v1 = (jnp.asarray(v, dtype) for v in problem.ends)
    s_f = problem.path.s_f
    delta = s_f / n_topp
    caps = rows_.end_speeds(problem, active)  # the end rows (sddot = 0 there) cap each end speed
    taus = (0.0, 0.0)
    if problem.accels is not None:
        jerk = problem.lim.sdddot if "sdddot" in active else jnp.inf
        h_est = margin * (solution.T_f + width) / N
        taus = tuple(jnp.where(a != 0, jnp.minimum(jnp.maximum(BUMP * jnp.abs(a) / jerk, 4 * h_est),
                                                   BUMP_SHARE * N * h_est), 0.0)
                     for a in (jnp.asarray(x, dtype) for x in problem.accels))

    def room(v, cap, x_near):  # the largest scale an end allows (inf at rest)
        return jnp.where(v > 0, jnp.minimum(cap, jnp.sqrt(jnp.maximum(x_near, 0.0))) / jnp.where(v > 0, v, 1.0),
                         jnp.inf)

    # at the start: controllable (K) over the held stretch; at the end: the solution's speed where
    # the held stretch begins (a faster one is reachable there, and is held to the end)
    held = [margin * v * (width / 2 + tau) + delta for v, tau in zip((v0, v1), taus)]
    K_start = jnp.min(jnp.where(solution.s <= held[0], solution.K, jnp.inf))
    x_end = jnp.interp(s_f - held[1], solution.s, solution.x)
    m = jnp.clip(jnp.minimum(room(v0, caps[0], K_start), room(v1, caps[1], x_end)), 1.0, margin)
    V0, V1 = m * v0, m * v1
    # hold the scaled end speeds over half a window (and a bump's time)
    reach = [m * v * width / 2 + margin * v * tau + delta for v, tau in zip((v0, v1), taus)]

    def cap(s):
        return jnp.where((V0 > 0) & (s < reach[0]), V0**2, jnp.where((V1 > 0) & (s > s_f - reach[1]), V1**2, jnp.inf))

    scaled = topp(problem.path, problem.lim, problem.eta, joints, n_topp, second, x_cap=cap, sdot_start=V0,
                  sdot_end=V1, unroll=START_UNROLL)
    rate = [jnp.where(v > 0, 1 / m, 1 / margin) for v in (v0, v1)]  # a resting end is slowed as the middle
    c, h = _averaged(scaled, s_f, N, width, (V0, V1), (rate[0], rate[1], margin))
    if problem.accels is not None:
        t = jnp.arange(2, N - 1, dtype=h.dtype) * h
        a0, a1 = (jnp.asarray(x, dtype) for x in problem.accels)
        c = c + _bump(t, a0, taus[0], h) + _bump(N * h - t, a1, taus[1], h)
    return c, h


def _start(problem: rows_.Problem, active, N: int, n_topp: int, margin: float = 1.1, moving: bool = False):
    """The start ``(c_free (N - 3,), h)`` (module docstring) and the second-order solution's
    ``(K_0, x_N)`` (for :func:`~gdmp_jax.min_time.exact.check_boundary_states`). At rest every row
    holds at ``h / margin``. With ``moving`` (static) the problems with a moving end start from
    :func:`_moving_start` instead (the rest problems' start is unchanged)."""
    second = tuple(name for name in active if name != "sdddot")
    joints = problem.joint_path if ("joint_v" in active or "joint_a" in active) else None
    v0, v1 = (jnp.asarray(v, problem.path.weights.dtype) for v in problem.ends)
    solution = topp(problem.path, problem.lim, problem.eta, joints, n_topp, second, sdot_start=v0, sdot_end=v1,
                    unroll=START_UNROLL)
    jerk = problem.lim.sdddot if "sdddot" in active else jnp.inf
    width = jnp.where(jnp.isfinite(jerk), 2 * jnp.max(jnp.abs(solution.u)) / jerk, 0.0)
    width = jnp.maximum(width, solution.T_f / N)
    c, h = _averaged(solution, problem.path.s_f, N, width, (v0, v1))
    h0 = margin * rows_.required_h(rows_.control_points(c, problem.path.s_f, h, (v0, v1)), problem, active)
    if moving:
        c_m, h_m = _moving_start(problem, active, N, n_topp, margin, solution, width, second, joints)
        lane = rows_.moving(problem)
        c, h0 = jnp.where(lane, c_m, c), jnp.where(lane, h_m, h0)
    return c, h0, (solution.K[0], solution.x[-1])


def jerk_topp(path, lim: Limits, eta=None, joint_path=None, n_intervals: int = 512,
              active: tuple[str, ...] = ("sdot", "sddot", "sdddot", "task_v", "task_a", "joint_v", "joint_a"),
              iterations: int = ITERATIONS, tol: float = 1e-10, n_topp: int | None = None,
              ends=(0.0, 0.0), moving: bool = True, accels=None) -> tuple[JerkSolution, tuple]:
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
    ends : ``(v0, v1)``, ``sdot`` at both ends; default rest.
    accels : ``(a0, a1)``, ``sddot`` at both ends, or None (0 there, and out of the graph: the
        solver of before end accelerations, bit for bit); needs ``moving``.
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
    accels = None if accels is None else tuple(jnp.asarray(a, dtype) for a in accels)
    problem = rows_.Problem(path=path, eta=eta, joint_path=joint_path, lim=lim, ends=ends, accels=accels)
    held = jax.lax.stop_gradient(problem)
    c0, h0, reach = _start(held, active, N, 2 * N if n_topp is None else int(n_topp), moving=moving)
    state = interior_point(held, active, c0, h0, iterations, tol, refine=moving)
    c_held = rows_.control_points(state.c, held.path.s_f, state.h, held.ends, held.accels)
    h = rows_.required_h(c_held, held, active, moving)
    change = _envelope(problem, state.c, state.h, state.lam, active, moving)
    return JerkSolution(c=c_held, h=h, T_f=N * (h + h0 * change), iterations=state.it, converged=state.done,
                        gap=state.gap), reach


@functools.partial(jax.custom_jvp, nondiff_argnums=(4, 5))
def _envelope(problem: rows_.Problem, c, h, lam, active: tuple, nested: bool):
    """Zero, whose derivative in ``problem`` is the envelope theorem's ``sum_i lambda_i dg_i``
    (the rows ``g`` at the last iterate ``(c, h)``, multipliers ``lam``; so ``dT_f / dtheta = N h0
    sum_i lambda_i dg_i / dtheta``, the objective being ``h / h0``). A call that is not
    differentiated evaluates no row."""
    return jnp.zeros((), h.dtype)


@_envelope.defjvp
def _envelope_jvp(active, nested, primals, tangents):
    problem, c, h, lam = primals

    def g(p):
        return rows_.rows(rows_.control_points(c, p.path.s_f, h, p.ends, p.accels), h, p, active, nested)[0]

    _, dg = jax.jvp(g, (problem,), (tangents[0],))
    return _envelope(problem, c, h, lam, active, nested), sum(jnp.sum(l_ * x) for l_, x in zip(lam, dg))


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
def _solve(path, eta, joint_path, lim, ends, batch_shape, shared, active, n_intervals, moving=True, accels=None):
    """:func:`jerk_topp` over the broadcast batch (one ``vmap``), sampled at the knots, with its
    ``converged`` flags and, for the boundary checks, ``(K_0, x_N)`` and the end rows' largest
    speeds (with ``accels``: :func:`~gdmp_jax.min_time._jerk_rows.end_states` instead)."""
    lim, eta = broadcast_problem(path, lim, eta, joint_path, batch_shape)
    ends = tuple(jnp.broadcast_to(x, batch_shape) for x in ends)
    accels = None if accels is None else tuple(jnp.broadcast_to(x, batch_shape) for x in accels)

    def single(path_, eta_, joint_path_, lim_, ends_, accels_):
        solution, reach = jerk_topp(path_, lim_, eta_, joint_path_, n_intervals, active, ends=ends_, moving=moving,
                                    accels=accels_)
        problem = rows_.Problem(path=path_, eta=eta_, joint_path=joint_path_, lim=lim_, ends=ends_, accels=accels_)
        t, s, sdot, sddot, sdddot = sample_knots(solution, rows_.moving(problem) if moving else False)
        ratios = derivative_ratios(s, sdot, sddot, sdddot, path_, lim_, eta_, joint_path_)
        if accels_ is None:
            caps = rows_.end_speeds(problem, active)
        else:
            caps = rows_.end_states(problem, active, accels_)
        return MinTimePhase(t=t, s=s, sdot=sdot, sddot=sddot, sdddot=sdddot, T_f=solution.T_f, ratios=ratios,
                            max_ratio=jnp.max(ratios)), solution.converged, reach, caps

    fn = single
    for _ in range(len(batch_shape)):
        fn = jax.vmap(fn, in_axes=tuple(None if sh else 0 for sh in shared) + (0, 0))
    return fn(path, eta, joint_path, lim, ends, accels)


def check_end_speeds(boundary: Boundary, caps) -> None:
    """``ValueError`` naming the largest feasible value where a boundary speed breaks a limit at
    its end with ``sddot = 0`` there; ``caps`` (..., 2) of :func:`~gdmp_jax.min_time._jerk_rows.end_speeds`."""
    caps = np.asarray(caps, float)
    for index, name in enumerate(Boundary._fields[:2]):
        value = np.broadcast_to(np.asarray(boundary[index], float), caps.shape[:-1])
        bad = value > caps[..., index] * (1 + 1e-9)
        if np.any(bad):
            k = np.unravel_index(np.argmax(bad), bad.shape)
            lane = f" (problem {k})" if bad.ndim else ""
            raise ValueError(f"boundary {name}={value[k]:.6g} is infeasible{lane}: with sddot = 0 at the end it breaks "
                             f"a limit there; the largest feasible {name} is {caps[k + (index,)]:.6g}")


def check_end_states(boundary: Boundary, states) -> None:
    """``ValueError`` where a boundary state ``(sdot, sddot)`` at an end breaks a limit there (the
    rows at knots 0 and N do not depend on ``h``), naming the offending quantity and its largest
    (or smallest) feasible value at the other one; ``states`` (..., 2, 7) of
    :func:`~gdmp_jax.min_time._jerk_rows.end_states`. A zero end speed takes no acceleration
    that would move the phase backwards (``sddot_start < 0``, ``sddot_end > 0``: ``sdot >= 0``),
    and with a jerk limit the speed must stay in ``[0, sdot_max]`` while the acceleration ramps
    to 0 (``sdot_start + sddot_start^2 / (2 sdddot_max) <= sdot_max`` for ``sddot_start > 0``,
    ``>= 0`` for a negative one; at the end the same backwards in time)."""
    states = np.asarray(states, float)
    for index in range(2):
        _check_end(index, boundary, states[..., index, :])


def _check_end(index: int, boundary: Boundary, state) -> None:
    """:func:`check_end_states` at the start (``index`` 0) or the end (1); ``state`` (..., 7)."""
    where = ("start", "end")[index]
    shape = state.shape[:-1]
    v = np.broadcast_to(np.asarray(boundary[index], float), shape)
    a_in = boundary[2 + index]
    a = np.broadcast_to(np.asarray(0.0 if a_in is None else a_in, float), shape)
    v_cap, a_lo, a_hi, w_lo, w_hi, r_lo, r_hi = np.moveaxis(state, -1, 0)
    sp, ac = f"sdot_{where}", f"sddot_{where}"
    tol = 1e-9
    backwards = (v == 0) & ((a < 0) if index == 0 else (a > 0))
    fast = v > v_cap * (1 + tol)
    empty = a_lo > a_hi
    slack = tol * np.maximum(np.maximum(np.abs(a_lo), np.abs(a_hi)), 1.0)
    high, low = ~empty & (a > a_hi + slack), ~empty & (a < a_lo - slack)
    r_slack = tol * np.maximum(np.maximum(np.abs(np.where(np.isfinite(r_lo), r_lo, 0.0)),
                                          np.abs(np.where(np.isfinite(r_hi), r_hi, 0.0))), 1.0)
    ramp_high, ramp_low = a > r_hi + r_slack, a < r_lo - r_slack
    ramp = ("it would take the speed above sdot_max while the acceleration ramps to 0 at sdddot_max",
            "it would take the speed below 0 while the acceleration ramps to 0 at sdddot_max")
    checks = (
        (backwards, lambda k: f"boundary {ac}={a[k]:.6g} is infeasible{_lane(k)}: with {sp} = 0 it would move the "
                              f"phase backwards (sdot >= 0); the {'smallest' if index == 0 else 'largest'} feasible "
                              f"{ac} is 0"),
        (fast, lambda k: f"boundary {sp}={v[k]:.6g} is infeasible{_lane(k)}: it breaks a speed limit at the {where}; "
                         f"the largest feasible {sp} is {v_cap[k]:.6g}"),
        (empty, lambda k: f"boundary {sp}={v[k]:.6g} is infeasible{_lane(k)}: no acceleration meets the limits at the "
                          f"{where} at that speed; " + (
                              f"with {ac}={a[k]:.6g} the largest feasible {sp} is {np.sqrt(max(w_hi[k], 0.0)):.6g}"
                              if w_lo[k] <= w_hi[k] else f"{ac}={a[k]:.6g} breaks a limit there at any speed")),
        (high, lambda k: f"boundary {ac}={a[k]:.6g} is infeasible{_lane(k)}: with {sp}={v[k]:.6g} it breaks a limit "
                         f"at the {where}; the largest feasible {ac} is {a_hi[k]:.6g}"),
        (low, lambda k: f"boundary {ac}={a[k]:.6g} is infeasible{_lane(k)}: with {sp}={v[k]:.6g} it breaks a limit "
                        f"at the {where}; the smallest feasible {ac} is {a_lo[k]:.6g}"),
        (ramp_high, lambda k: f"boundary {ac}={a[k]:.6g} is infeasible{_lane(k)}: with {sp}={v[k]:.6g} "
                              f"{ramp[index]}; the largest feasible {ac} is {r_hi[k]:.6g}"),
        (ramp_low, lambda k: f"boundary {ac}={a[k]:.6g} is infeasible{_lane(k)}: with {sp}={v[k]:.6g} "
                             f"{ramp[1 - index]}; the smallest feasible {ac} is {r_lo[k]:.6g}"))
    for bad, message in checks:
        if np.any(bad):
            k = np.unravel_index(np.argmax(bad), bad.shape)
            raise ValueError(message(k))


def _lane(k) -> str:
    """`` (problem k)`` for a batch index ``k``, or nothing for one problem."""
    return f" (problem {k})" if len(k) else ""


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
        Infeasible boundary speeds or accelerations (:func:`check_end_states`).
    """
    boundary = Boundary(*boundary)
    dtype = path.weights.dtype
    ends = tuple(jnp.asarray(x, dtype) for x in boundary[:2])  # arrays: one compilation for any values
    given = [x for x in boundary[2:] if x is not None]
    on_host = _validation.is_concrete(boundary)
    # end accelerations enter the graph only where some are given and (on the host) nonzero: zero
    # ones compile the solver of before them, bit for bit
    accels = None
    if given and (not on_host or any(bool(np.any(np.asarray(x) != 0)) for x in given)):
        accels = tuple(jnp.asarray(0.0 if x is None else x, dtype) for x in boundary[2:])
    # rest at both ends (known on the host) compiles the rest-only solver, without the moving ends' parts
    moving = (not on_host or accels is not None or any(bool(np.any(np.asarray(x) != 0)) for x in boundary[:2]))
    out, converged, reach, caps = _solve(path, eta, joint_path, lim, ends, batch_shape=batch_shape, shared=shared,
                                         active=active, n_intervals=n_intervals, moving=moving, accels=accels)
    if concrete:
        converged, reach, caps = jax.device_get((converged, reach, caps))
        if accels is None:
            check_boundary_states(boundary[:2], *reach)
            check_end_speeds(boundary[:2], caps)
        else:
            check_end_states(boundary, caps)  # first: the reachability below assumes feasible end states
            check_boundary_states(boundary[:2], *reach)
        converged = np.asarray(converged)
        if not np.all(converged):
            warnings.warn(f"the jerk-limited solver stopped at {ITERATIONS} iterations before converging on "
                          f"{int(np.sum(~converged))} of {converged.size} problem(s): their phases meet every limit "
                          f"but may be slower than the optimum", RuntimeWarning, stacklevel=3)
    return out
