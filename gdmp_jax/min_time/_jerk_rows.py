"""The formulation of :mod:`~gdmp_jax.min_time.jerk`: a cubic B-spline on uniform time knots and its limit rows.

``N`` intervals of time ``h = T_f / N`` with the jerk constant on each is a C2 cubic spline on
uniform knots, i.e. ``s(t) = sum_m c_m B(t / h - m)``, ``m = -1 .. N + 1``, with ``B`` the
centred cubic B-spline. The ends fix ``s = 0``, ``h sdot = h v0``, ``sddot = 0`` at knot 0 and
``s = s_f``, ``h sdot = h v1``, ``sddot = 0`` at knot N (``v0 = v1 = 0``: rest), i.e.
``c_-1, c_0, c_1 = -h v0, 0, h v0`` and ``c_N-1, c_N, c_N+1 = s_f - h v1, s_f, s_f + h v1``:
linear in ``h``, so the rows near the ends gain chain terms in their ``h``-derivatives. Given end
accelerations ``a0``, ``a1`` (``Problem.accels``; None: 0) add ``a h^2 (1/3, -1/6, 1/3)`` to each
end's three (the spline of ``v t + a t^2 / 2``: ``c_k = s(k h) - h^2 a / 6``), quadratic in
``h``: the chain terms then depend on ``h``, the structure is the same. At knot ``k``

    s = (c_k-1 + 4 c_k + c_k+1) / 6,  h sdot = (c_k+1 - c_k-1) / 2,  h^2 sddot = c_k-1 - 2 c_k + c_k+1,

and on interval ``k`` ``h^3 sdddot = c_k+2 - 3 c_k+1 + 3 c_k - c_k-1``. Every limit of
(24)-(26) is a row ``g = R(s, h sdot, h^2 sddot) / h^p - b <= 0`` at each interior knot
(``b = 1``, ``p`` the row's time order, doubled for the task norms: they are squared, as IPOPT's
peer writes them),
``sdot >= 0`` a row with ``b = 0``, and the jerk ``+-(h^3 sdddot) / (sdddot_max h^3) - 1 <= 0``
a row on each interval. Each row touches at most four consecutive control points and ``h``, so
``J^T D J`` for a diagonal ``D`` is band (bandwidth 3) plus one row and column for ``h``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax.min_time import _banded
from gdmp_jax.path import evaluate

__all__ = ["Problem", "control_points", "curvature", "end_speeds", "end_states", "knot_values", "normal_factor",
           "normal_times", "required_h", "rows", "times", "transpose_times"]

_tree_map = jax.tree_util.tree_map

#: (s, h sdot, h^2 sddot) at knot k from the control points (c_k-1, c_k, c_k+1)
KNOT = np.array([[1 / 6, 4 / 6, 1 / 6], [-0.5, 0.0, 0.5], [1.0, -2.0, 1.0]])
#: h^3 sdddot on interval k from (c_k-1, c_k, c_k+1, c_k+2)
JERK = np.array([-1.0, 3.0, -3.0, 1.0])
#: an end's three control points per unit of ``a h^2`` (``a`` its acceleration)
ACCEL = np.array([1 / 3, -1 / 6, 1 / 3])


class Problem(NamedTuple):
    """One problem: the paths, ``eta`` (d,), :class:`~gdmp_jax.min_time.Limits`, the end
    speeds ``ends = (v0, v1)`` (``sdot`` at both ends; default rest) and the end accelerations
    ``accels = (a0, a1)`` (``sddot`` there; None, the default, is 0 and leaves them out of the graph)."""

    path: object
    eta: jax.Array
    joint_path: object
    lim: object
    ends: tuple = (0.0, 0.0)
    accels: tuple | None = None


def _point_rows(local, problem: Problem, active):
    """The rows at one knot from ``local = (s, h sdot, h^2 sddot)``: ``R``, ``p`` and ``b``, (m,) each."""
    sigma, nu, alpha = local[0], local[1], local[2]
    lim = problem.lim
    parts = [(-nu[None] / jax.lax.stop_gradient(problem.path.s_f), 1.0, 0.0)]  # sdot >= 0
    if "sdot" in active:
        parts.append((nu[None] / lim.sdot, 1.0, 1.0))
    if "sddot" in active:
        parts.append((jnp.stack([alpha, -alpha]) / lim.sddot, 2.0, 1.0))
    if "task_v" in active or "task_a" in active:
        y, p_task = _task_vectors(local, problem, active)
        parts.append((jnp.sum(y * y, -1), p_task, 1.0))
    if "joint_v" in active or "joint_a" in active:
        _, dq, ddq = evaluate(problem.joint_path, sigma, order=2)
        if "joint_v" in active:
            parts.append((jnp.concatenate([dq * nu, -dq * nu]) / jnp.tile(lim.joint_v, 2), 1.0, 1.0))
        if "joint_a" in active:
            e = ddq * nu**2 + dq * alpha
            parts.append((jnp.concatenate([e, -e]) / jnp.tile(lim.joint_a, 2), 2.0, 1.0))
    R = jnp.concatenate([x for x, _, _ in parts])
    p = jnp.concatenate([jnp.full(x.shape, p, R.dtype) for x, p, _ in parts])
    b = jnp.concatenate([jnp.full(x.shape, b, R.dtype) for x, _, b in parts])
    return R, p, b


def _task_vectors(local, problem: Problem, active):
    """The task rows (25) as squares, ``R = |y|^2``: ``y`` (k, d) for the speed and then the
    acceleration row (those in ``active``) and their time orders ``p`` (k,), doubled by the square."""
    sigma, nu, alpha = local[0], local[1], local[2]
    _, dy, ddy = evaluate(problem.path, sigma, order=2)
    r, q = problem.eta * dy, problem.eta * ddy
    ys, ps = [], []
    if "task_v" in active:
        ys.append(r * nu / problem.lim.task_v)
        ps.append(2.0)
    if "task_a" in active:
        ys.append((q * nu**2 + r * alpha) / problem.lim.task_a)
        ps.append(4.0)
    return jnp.stack(ys), jnp.asarray(ps, local.dtype)


def curvature(c, h, lam_knot, problem: Problem, active):
    """(N - 1, 4, 4) the Gauss-Newton part ``sum_i lambda_i 2 J_i^T J_i`` of the task rows'
    curvature (``g = |w|^2 - 1``, ``w = y h^(-p/2)``) in ``(s, h sdot, h^2 sddot, h)`` at the
    interior knots: positive semidefinite, it keeps the Newton matrix positive definite. None
    without task rows."""
    if "task_v" not in active and "task_a" not in active:
        return None
    local, _ = knot_values(c)
    first = 1 + ("sdot" in active) + 2 * ("sddot" in active)  # the task rows' place in _point_rows

    def at_knot(x):
        y_, p_ = _task_vectors(x, problem, active)
        return y_, jax.jacfwd(lambda x_: _task_vectors(x_, problem, active)[0])(x), p_

    y, dy, p = jax.vmap(at_knot)(local[1:-1])  # (N - 1, k, d), (N - 1, k, d, 3), (N - 1, k)
    scale = h ** (-p / 2)
    on_local = dy * scale[..., None, None]
    slope, _ = _end_slopes(c.shape[0] - 3, problem.ends, c.dtype, h, problem.accels)
    on_h = (-p / 2 * scale / h)[..., None] * y + jnp.einsum("nkdi,ni->nkd", on_local, slope[1:-1])
    Jw = jnp.concatenate([on_local, on_h[..., None]], -1)
    lam = lam_knot[:, first: first + p.shape[-1]]
    return 2.0 * jnp.einsum("nk,nkdi,nkdj->nij", lam, Jw, Jw)


def control_points(c_free, s_f, h=0.0, ends=(0.0, 0.0), accels=None):
    """All ``N + 3`` control points from the ``N - 3`` free ones, ``h``, the end speeds
    ``ends = (v0, v1)`` and the end accelerations ``accels = (a0, a1)`` (module docstring; rest
    by default; None: no acceleration)."""
    v0, v1 = (jnp.asarray(v, c_free.dtype) * h for v in ends)
    start, end = jnp.stack([-v0, jnp.zeros_like(v0), v0]), s_f + jnp.stack([-v1, jnp.zeros_like(v1), v1])
    c = jnp.concatenate([start, c_free, end])
    if accels is not None:
        c = c + jnp.asarray(h, c_free.dtype) ** 2 * _accel_points(c_free.shape[0] + 3, accels, c_free.dtype)
    return c


def _end_slopes(N: int, ends, dtype, h=None, accels=None):
    """``d (s, h sdot, h^2 sddot) / dh`` at the N + 1 knots and ``d (h^3 sdddot) / dh`` on the N
    intervals through the end control points (zero away from the ends) at ``h`` (with
    ``accels``; without them they do not depend on ``h``)."""
    dc = control_points(jnp.zeros(N - 3, dtype), 0.0, 1.0, ends)
    if accels is not None:  # d (a h^2) / dh = 2 a h
        dc = dc + 2 * h * _accel_points(N, accels, dtype)
    return knot_values(dc)


def _accel_points(N: int, accels, dtype):
    """The ``N + 3`` control points' part per unit of ``h^2`` from the end accelerations."""
    shape = jnp.asarray(ACCEL, dtype)
    a0, a1 = (jnp.asarray(a, dtype) for a in accels)
    return jnp.concatenate([a0 * shape, jnp.zeros(N - 3, dtype), a1 * shape])


def knot_values(c, nested=False):
    """``(s, h sdot, h^2 sddot)`` at the N + 1 knots (N + 1, 3) and ``h^3 sdddot`` on the N intervals.

    ``nested`` (a bool, or a traced one): the jerk as the third of nested differences, each of
    close numbers and so exact (Sterbenz), where the weighted sum ``c_k+2 - 3 c_k+1 + 3 c_k - c_k-1``
    rounds at ``~eps |c|``: a relative error ``~eps s_f / (sdddot_max h^3)`` of the jerk rows,
    1e-8 at N = 1,024 on the insertion demonstration with ``|sdddot| <= 10`` (the rows' floor)."""
    N = c.shape[0] - 3
    windows = jnp.stack([c[:-2], c[1:-1], c[2:]], -1)
    jerk = sum(w * c[a: a + N] for a, w in enumerate(JERK))
    if nested is not False:
        jerk = jnp.where(nested, jnp.diff(c, 3), jerk)
    return windows @ jnp.asarray(KNOT.T, c.dtype), jerk


def moving(problem: Problem):
    """(traced) whether an end of ``problem`` moves: a nonzero end speed or end acceleration."""
    flag = (problem.ends[0] != 0) | (problem.ends[1] != 0)
    if problem.accels is not None:
        flag = flag | (problem.accels[0] != 0) | (problem.accels[1] != 0)
    return flag


def _moving(problem: Problem, nested: bool):
    """``nested`` (static) for :func:`knot_values`: whether an end of ``problem`` moves (traced), or False."""
    return moving(problem) if nested else False


def rows(c, h, problem: Problem, active, nested: bool = False):
    """Every row's value and its gradient in the local variables at ``(c (N + 3,), h)``; with
    ``nested`` (static) a problem with a moving end takes the nested jerk of :func:`knot_values`.

    Returns
    -------
    g : ((N - 1, m), (N, k)) the knot rows (interior knots) and the interval rows (``k`` = 2
    with a jerk limit, else 0). J : ((N - 1, m, 4), (N, k, 2)) their gradients in
    ``(s, h sdot, h^2 sddot, h)`` and ``(h^3 sdddot, h)``.
    """
    local, iota = knot_values(c, _moving(problem, nested))  # moving ends: the jerk rows without a rounding floor

    def values(x):
        R, p, b = _point_rows(x, problem, active)
        return R, (R, p, b)

    dR, (R, p, b) = jax.vmap(jax.jacfwd(values, has_aux=True))(local[1:-1])
    scale = h ** (-p)
    g_knot = R * scale - b
    slope, slope_jerk = _end_slopes(c.shape[0] - 3, problem.ends, c.dtype, h, problem.accels)
    on_h = -p * R * scale / h + jnp.einsum("kri,ki->kr", dR, slope[1:-1]) * scale
    J_knot = jnp.concatenate([dR * scale[..., None], on_h[..., None]], -1)
    if "sdddot" not in active:
        return (g_knot, jnp.zeros((iota.shape[0], 0), c.dtype)), (J_knot, jnp.zeros((iota.shape[0], 0, 2), c.dtype))
    signs = jnp.asarray([1.0, -1.0], c.dtype) / problem.lim.sdddot
    R_int = iota[:, None] * signs
    J_int = jnp.stack([jnp.broadcast_to(signs / h**3, R_int.shape),
                       -3.0 * R_int / h**4 + slope_jerk[:, None] * signs / h**3], -1)
    return (g_knot, R_int / h**3 - 1.0), (J_knot, J_int)


def required_h(c, problem: Problem, active, nested: bool = False):
    """The smallest ``h`` at which the shape ``c`` (N + 3,), its end control points included, meets
    every limit at every knot and interval (``nested``: as in :func:`rows`)."""
    local, iota = knot_values(c, _moving(problem, nested))
    R, p, b = jax.vmap(lambda x: _point_rows(x, problem, active))(local[1:-1])
    need = jnp.max(jnp.where(b > 0, jnp.maximum(R, 0.0) ** (1.0 / p), 0.0))
    if "sdddot" in active:
        need = jnp.maximum(need, (jnp.max(jnp.abs(iota)) / problem.lim.sdddot) ** (1.0 / 3.0))
    return need


def end_speeds(problem: Problem, active):
    """(2,) the largest ``v0``, ``v1`` whose rows at knots 0 and N hold with ``sddot = 0`` there
    (``inf`` where none binds): the rows there do not depend on ``h``."""
    dtype = problem.path.weights.dtype
    s = jnp.stack([jnp.zeros((), dtype), jnp.asarray(problem.path.s_f, dtype)])
    local = jnp.stack([s, jnp.ones(2, dtype), jnp.zeros(2, dtype)], -1)
    R, p, b = jax.vmap(lambda x: _point_rows(x, problem, active))(local)
    need = jnp.max(jnp.where(b > 0, jnp.maximum(R, 0.0) ** (1.0 / p), 0.0), axis=-1)
    return jnp.where(need > 0, 1.0 / jnp.where(need > 0, need, 1.0), jnp.inf)


def _interval(A, B, C):
    """``(lo, hi)``: the ``x`` with ``A x^2 + 2 B x + C <= 0`` for ``A >= 0`` (an interval; empty:
    ``lo > hi``), elementwise."""
    disc = B * B - A * C
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    safe_A = jnp.where(A > 0, A, 1.0)
    quad = (jnp.where(disc >= 0, (-B - root) / safe_A, jnp.inf), jnp.where(disc >= 0, (-B + root) / safe_A, -jnp.inf))
    safe_B = jnp.where(B != 0, B, 1.0)
    edge = -C / (2 * safe_B)  # A = 0: 2 B x + C <= 0
    lin = (jnp.where(B > 0, -jnp.inf, jnp.where(B < 0, edge, jnp.where(C <= 0, -jnp.inf, jnp.inf))),
           jnp.where(B > 0, edge, jnp.where(B < 0, jnp.inf, jnp.where(C <= 0, jnp.inf, -jnp.inf))))
    return jnp.where(A > 0, quad[0], lin[0]), jnp.where(A > 0, quad[1], lin[1])


def end_states(problem: Problem, active, accels):
    """(2, 7) the end states' room at knots 0 and N, whose rows do not depend on ``h``: per end
    ``v_cap`` (the largest speed of the speed rows), ``a_lo, a_hi`` (the accelerations whose
    rows hold at the end's speed ``problem.ends``) and ``w_lo, w_hi`` (the squared speeds whose
    rows hold at the end's acceleration ``accels``, ``v_cap^2`` included). Every acceleration
    row is ``|u w + r a|^2 <= L^2`` in ``w = sdot^2`` and ``a = sddot`` (``sddot``: ``u = 0,
    r = 1``; task: ``u = E y*''``, ``r = E y*'``; joints per coordinate: ``q*''``, ``q*'``), a
    quadratic in either: an interval (:func:`_interval`). Last, the jerk's reach: the
    accelerations from which the speed stays in ``[0, sdot_max]`` while the acceleration ramps to
    0 at ``sdddot_max`` (it changes by ``a^2 / (2 sdddot_max)`` at least), ``(lo, hi)``."""
    dtype = problem.path.weights.dtype
    s = jnp.stack([jnp.zeros((), dtype), jnp.asarray(problem.path.s_f, dtype)])
    v_cap = end_speeds(problem, tuple(name for name in active if name in ("sdot", "task_v", "joint_v")))
    w = jnp.stack([jnp.asarray(v, dtype) for v in problem.ends]) ** 2
    a = jnp.stack([jnp.asarray(x, dtype) for x in accels])
    lim = problem.lim
    terms = []  # (u, r, L, kind) of the acceleration rows, (2, k) each
    if "sddot" in active:
        terms.append((jnp.zeros((2, 1), dtype), jnp.ones((2, 1), dtype), jnp.broadcast_to(lim.sddot, (2, 1)), None))
    if "task_a" in active:
        _, dy, ddy = jax.vmap(lambda x: evaluate(problem.path, x, order=2))(s)
        terms.append((problem.eta * ddy, problem.eta * dy, jnp.broadcast_to(lim.task_a, (2, 1)), "sum"))
    if "joint_a" in active:
        _, dq, ddq = jax.vmap(lambda x: evaluate(problem.joint_path, x, order=2))(s)
        terms.append((ddq, dq, jnp.broadcast_to(lim.joint_a, ddq.shape), None))
    lo, hi = jnp.full(2, -jnp.inf, dtype), jnp.full(2, jnp.inf, dtype)
    w_lo, w_hi = jnp.zeros(2, dtype), v_cap**2
    for u, r, L, kind in terms:
        if kind == "sum":  # one row: |u w + r a|^2 over the task's coordinates
            uu, ur, rr, L = jnp.sum(u * u, -1), jnp.sum(u * r, -1), jnp.sum(r * r, -1), L[:, 0]
        else:
            uu, ur, rr = u * u, u * r, r * r
        w_, a_ = (w, a) if kind == "sum" else (w[:, None], a[:, None])
        in_a = _interval(rr, ur * w_, uu * w_**2 - L**2)
        in_w = _interval(uu, ur * a_, rr * a_**2 - L**2)
        reduce = (lambda x, f: x) if kind == "sum" else (lambda x, f: f(x, axis=-1))
        lo, hi = jnp.maximum(lo, reduce(in_a[0], jnp.max)), jnp.minimum(hi, reduce(in_a[1], jnp.min))
        w_lo, w_hi = jnp.maximum(w_lo, reduce(in_w[0], jnp.max)), jnp.minimum(w_hi, reduce(in_w[1], jnp.min))
    jerk = lim.sdddot if "sdddot" in active else jnp.inf
    top = lim.sdot if "sdot" in active else jnp.inf
    v = jnp.sqrt(w)
    room = (v, jnp.maximum(top - v, 0.0))  # the speed's room below and above
    down, up = (jnp.where(jnp.isfinite(jerk) & jnp.isfinite(x), jnp.sqrt(2 * jerk * x), jnp.inf) for x in room)
    # the start: braking by down, speeding up by up; the end (time reversed): the other way round
    reach_lo, reach_hi = jnp.stack([-down[0], -up[1]]), jnp.stack([up[0], down[1]])
    return jnp.stack([v_cap, lo, hi, w_lo, w_hi, reach_lo, reach_hi], -1)


def _place(x, offset: int, N: int):
    """``x`` placed at ``offset`` in a zero vector over the ``N + 3`` control points: knot ``k``'s
    ``a``-th neighbour ``c_k-1+a`` is at ``k + a`` (knots from 1: offset ``1 + a``), interval
    ``k``'s at ``k + a`` (offset ``a``)."""
    return jnp.pad(x, (offset, N + 3 - x.shape[0] - offset))


def transpose_times(J, w):
    """``J^T w`` for row weights ``w`` shaped like ``g``: ``(v (N - 3,), v_h)`` over the free
    control points and ``h``."""
    J_knot, J_int = J
    w_knot, w_int = w
    N = J_int.shape[0]
    local = jnp.einsum("kri,kr->ki", J_knot, w_knot)
    on_c = local[:, :3] @ jnp.asarray(KNOT, local.dtype)  # on (c_k-1, c_k, c_k+1) of knots k = 1 .. N - 1
    jerk = jnp.einsum("kr,kr->k", J_int[..., 0], w_int)
    full = sum(_place(on_c[:, a], 1 + a, N) for a in range(3)) + sum(_place(JERK[a] * jerk, a, N) for a in range(4))
    return full[3:N], jnp.sum(local[:, 3]) + jnp.einsum("kr,kr->", J_int[..., 1], w_int)


def times(J, dc, dh):
    """``J dz`` for a step ``dz = (dc (N - 3,), dh)``: each row's linear change, shaped like ``g``."""
    J_knot, J_int = J
    local, iota = knot_values(control_points(dc, 0.0))
    return (jnp.einsum("kri,ki->kr", J_knot[..., :3], local[1:-1]) + J_knot[..., 3] * dh,
            J_int[..., 0] * iota[:, None] + J_int[..., 1] * dh)


def normal_times(J, d, dc, dh, curvature=None):
    """``(J^T diag(d) J + curvature) dz`` for ``dz = (dc (N - 3,), dh)``, the matrix of
    :func:`normal_factor` (without its regularisation) times a step, from the rows' products (for
    iterative refinement): ``(v (N - 3,), v_h)``."""
    v, v_h = transpose_times(J, _tree_map(jnp.multiply, d, times(J, dc, dh)))
    if curvature is None:
        return v, v_h
    N = J[1].shape[0]
    local, _ = knot_values(control_points(dc, 0.0))
    z = jnp.concatenate([local[1:-1], jnp.broadcast_to(dh, (N - 1, 1))], -1)
    y = jnp.einsum("kij,kj->ki", curvature, z)  # on (s, h sdot, h^2 sddot, h) at the interior knots
    on_c = y[:, :3] @ jnp.asarray(KNOT, y.dtype)
    full = sum(_place(on_c[:, a], 1 + a, N) for a in range(3))
    return v + full[3:N], v_h + jnp.sum(y[:, 3])


def normal_factor(J, d, regularise: float, curvature=None) -> _banded.ArrowFactor:
    """The factor of ``J^T diag(d) J`` (plus ``curvature`` (N - 1, 4, 4) in the knots' local
    variables, if given) over the free control points and ``h`` (band plus arrow), its diagonal
    raised by ``regularise`` relative."""
    J_knot, J_int = J
    d_knot, d_int = d
    N = J_int.shape[0]
    G = jnp.einsum("kri,kr,krj->kij", J_knot, d_knot, J_knot)
    if curvature is not None:
        G = G + curvature
    K = jnp.asarray(KNOT, G.dtype)
    block = jnp.einsum("ai,kij,jb->kab", K.T, G[:, :3, :3], K)  # on (c_k-1, c_k, c_k+1)
    cross = G[:, :3, 3] @ K
    G_int = jnp.einsum("kri,kr,krj->kij", J_int, d_int, J_int)
    arrow = sum(_place(cross[:, a], 1 + a, N) for a in range(3)) + sum(_place(JERK[a] * G_int[:, 0, 1], a, N)
                                                                         for a in range(4))
    columns = []
    for d_ in range(4):  # band[i, d_] = H[i, i - d_]
        column = sum(_place(block[:, a, a - d_], 1 + a, N) for a in range(d_, 3))
        columns.append(column + sum(_place(JERK[a] * JERK[a - d_] * G_int[:, 0, 0], a, N) for a in range(d_, 4)))
    band = jnp.stack(columns, -1)[3:N]
    band = band.at[:, 0].multiply(1.0 + regularise)
    corner = (jnp.sum(G[:, 3, 3]) + jnp.sum(G_int[:, 1, 1])) * (1.0 + regularise)
    return _banded.factor(band, arrow[3:N], corner)
