"""DMP*_p (Sidiropoulos, Papageorgiou & Doulgeri, Autonomous Robots 2023): the RDMP weights
from one quadratic programme per axis, so that the reproduction meets kinematic bounds at a
fixed duration ``T`` (facts.md §4).

With ``x = t / T`` (``x' = 1 / T``), ``y(x) = phi(x)^T w``, ``y' = phi'(x)^T w / T`` and
``y'' = phi''(x)^T w / T^2``. Per axis::

    min_w  sum_i (phi(x_i)^T w - y_d(x_i))^2 + 1e-8 ||w||^2
    s.t.   |phi'(x_i)^T w| <= v T,  |phi''(x_i)^T w| <= a T^2,  [p_lo <= phi(x_i)^T w <= p_hi]
           y(0) = y0,  y(1) = g,  y'(0) = y'(1) = y''(0) = y''(1) = 0

at ``n_points`` (200) points ``x_i``. The QP is solved by ``qpax`` (a primal-dual interior
point method in JAX, so the fit ``jit``s and ``vmap``s over axes); the ``compare`` extra checks
it against OSQP. The task-space norm limits (25) are met through per-axis bounds ``v / sqrt(d)``
and ``a / sqrt(d)`` (the largest box inside the ball) when ``norm_limits=True``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation, programs
from gdmp_jax._options import Option
from gdmp_jax.basis import basis_functions, uniform_basis
from gdmp_jax.path import GeometricPath
from gdmp_jax.primitives._checks import check_n_basis
from gdmp_jax.primitives.rdmp import RDMPParams, rdmp_primitive, time_samples

__all__ = ["QPProblem", "QPSolution", "qp_problem", "solve_qp", "fit_dmp_p", "dmp_p_primitive"]


class QPProblem(NamedTuple):
    """``min 1/2 w^T Q w + q^T w`` s.t. ``A w = b``, ``G w <= h``; leading axis: one per output axis."""

    Q: jax.Array
    q: jax.Array
    A: jax.Array
    b: jax.Array
    G: jax.Array
    h: jax.Array


def qp_problem(basis, x, targets, start, goal, duration, v_max, a_max, position_bounds=None,
               regularisation: float = 1e-8) -> QPProblem:
    """Build the per-axis QPs of DMP*_p (see the module docstring).

    Parameters
    ----------
    basis : RBFBasis over ``[0, 1]``. x : (n,) points. targets : (n, d) demonstrated positions.
    start, goal : (d,). duration : T [s]. v_max, a_max : (d,) per-axis bounds.
    position_bounds : optional ``(lo (d,), hi (d,))``.
    """
    phi, dphi, ddphi = basis_functions(basis, jnp.asarray(x), order=2)
    ends = jnp.asarray([0.0, 1.0], phi.dtype)
    e0, e1, e2 = basis_functions(basis, ends, order=2)
    n_basis = phi.shape[-1]
    Q = 2.0 * (phi.T @ phi + regularisation * jnp.eye(n_basis, dtype=phi.dtype))
    A = jnp.concatenate([e0, e1, e2])  # y(0), y(1), y'(0), y'(1), y''(0), y''(1)

    def per_axis(target, y0, g, v, a, lo, hi):
        rows = [dphi, -dphi, ddphi, -ddphi]
        bounds = [jnp.full(len(x), v * duration), jnp.full(len(x), v * duration),
                  jnp.full(len(x), a * duration**2), jnp.full(len(x), a * duration**2)]
        if position_bounds is not None:
            rows += [phi, -phi]
            bounds += [jnp.full(len(x), hi), jnp.full(len(x), -lo)]
        zero = jnp.zeros((), phi.dtype)
        return QPProblem(Q=Q, q=-2.0 * phi.T @ target, A=A, b=jnp.stack([y0, g, zero, zero, zero, zero]),
                         G=jnp.concatenate(rows), h=jnp.concatenate(bounds))

    d = targets.shape[-1]
    lo, hi = (jnp.zeros(d), jnp.zeros(d)) if position_bounds is None else position_bounds
    return jax.vmap(per_axis, in_axes=(1, 0, 0, 0, 0, 0, 0))(targets, start, goal, v_max, a_max, lo, hi)


class QPSolution(NamedTuple):
    """Per-axis solutions: weights ``w (d, N)``, multipliers ``z (d, p) >= 0`` of ``G w <= h`` and
    ``y (d, 6)`` of ``A w = b`` (so ``Q w + q + A^T y + G^T z = 0``), and ``converged (d,)``."""

    w: jax.Array
    z: jax.Array
    y: jax.Array
    converged: jax.Array


@functools.partial(programs.jit, static_argnames=("tol", "max_iter"))
def solve_qp(problem: QPProblem, tol: float = 1e-9, max_iter: int = 150) -> QPSolution:
    """Solve the per-axis QPs with ``qpax`` (vmapped over axes).

    The rows of ``G`` and ``A`` are normalised and the cost scaled to a unit largest entry before
    the interior point method runs (its residual test is absolute); the multipliers are mapped
    back to the problem as given. ``converged`` is qpax's own test (its slack floor keeps the
    complementarity above ~1e-8, so at ``tol = 1e-9`` it often reads False on a solution that
    meets the KKT conditions to 1e-6; :func:`fit_dmp_p` checks feasibility itself).
    """
    import qpax

    def one(p):
        g_norm = jnp.linalg.norm(p.G, axis=1)
        a_norm = jnp.linalg.norm(p.A, axis=1)
        scale = jnp.max(jnp.abs(p.Q))
        w, _, z, y, converged, _ = qpax.solve_qp(p.Q / scale, p.q / scale, p.A / a_norm[:, None], p.b / a_norm,
                                                 p.G / g_norm[:, None], p.h / g_norm, solver_tol=tol, max_iter=max_iter)
        return QPSolution(w=w, z=scale * z / g_norm, y=scale * y / a_norm, converged=converged == 1)

    return jax.vmap(one)(problem)


def fit_dmp_p(t, y, duration=None, v_max=np.inf, a_max=np.inf, n_points: int = 200, n_basis: int = 30,
              width_scale: float = 1.5, position_bounds=None, norm_limits: bool = True, stiffness: float = 100.0,
              damping: float = 30.0) -> RDMPParams:
    """The RDMP weights of DMP*_p at a fixed duration under speed and acceleration limits.

    Parameters
    ----------
    t : (N,) times. y : (N, d) positions. duration : T [s] (default the demonstration's).
    v_max, a_max : limits [m/s], [m/s^2], scalars or (d,): norms (split as ``/ sqrt(d)``) when
        ``norm_limits``, per-axis bounds otherwise; ``inf`` drops the rows (at least one finite).
    n_points : constraint points. position_bounds : optional ``(lo (d,), hi (d,))`` [m].

    Raises
    ------
    ValueError
        A limit is not positive, or the QP is infeasible (the message names the duration and
        the limits: a longer duration or looser limits make it feasible).
    """
    samples, demo_duration = time_samples(t, y)
    duration = demo_duration if duration is None else float(_validation.positive("duration", duration))
    d = samples.y.shape[-1]
    v = np.broadcast_to(_validation.positive("v_max", v_max), (d,)).astype(float)
    a = np.broadcast_to(_validation.positive("a_max", a_max), (d,)).astype(float)
    if norm_limits:
        v, a = v / np.sqrt(d), a / np.sqrt(d)
    big = 1e6  # an infinite limit: a bound that never binds (keeps the QP's rows fixed)
    v, a = np.where(np.isfinite(v), v, big), np.where(np.isfinite(a), a, big)
    x = np.linspace(0.0, 1.0, int(n_points))
    targets = np.column_stack([np.interp(x, np.asarray(samples.s), col) for col in np.asarray(samples.y).T])
    start, goal = np.asarray(samples.y[0]), np.asarray(samples.y[-1])
    basis = uniform_basis(jnp.asarray(1.0), int(n_basis), width_scale)
    bounds = None if position_bounds is None else tuple(jnp.asarray(b, dtype=float) for b in position_bounds)
    problem = qp_problem(basis, x, jnp.asarray(targets), jnp.asarray(start), jnp.asarray(goal), duration,
                         jnp.asarray(v), jnp.asarray(a), bounds)
    solution = solve_qp(problem)
    weights = solution.w
    violation = np.nan_to_num(np.max(np.asarray(jnp.einsum("dkn,dn->dk", problem.G, weights) - problem.h), axis=-1), nan=np.inf)
    residual = np.max(np.abs(np.asarray(jnp.einsum("dkn,dn->dk", problem.A, weights) - problem.b)), axis=-1)
    scale = np.maximum(np.max(np.abs(np.asarray(problem.h)), axis=-1), 1.0)
    bad = ~np.all(np.isfinite(np.asarray(weights)), axis=-1) | (violation > 1e-6 * scale) | (residual > 1e-6)
    if np.any(bad):
        axis = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"dmp_p: the QP of axis {axis} is infeasible for duration={duration:g} s, v_max={v_max}, a_max={a_max} "
            f"(constraint violation {violation[axis]:.3g}): lengthen the duration or loosen the limits"
        )
    path = GeometricPath(weights=weights.T, basis=basis, s_f=jnp.asarray(1.0), start=jnp.asarray(start),
                         goal=jnp.asarray(goal))
    return RDMPParams(path=path, stiffness=jnp.asarray(float(stiffness)), damping=jnp.asarray(float(damping)),
                      duration=jnp.asarray(duration))


#: The options of ``gdmp fit --method dmp_p`` (its speed and acceleration limits required: :func:`check_options`).
OPTIONS = (
    Option("--n-basis", "n_basis", int, default=30, help="number of RBFs"),
    Option("--duration", "duration", float, default=None, help="dmp_p: the fixed duration T [s] (default the demonstration's)"),
    Option("--task-vmax", "v_max", float, default=np.inf, help="dmp_p: speed limit ||y'|| [m/s]"),
    Option("--task-amax", "a_max", float, default=np.inf, help="dmp_p: acceleration limit ||y''|| [m/s^2]"),
)


def check_options(options: dict) -> dict:
    """Both limits given (the QP is what makes the DMP-P: ``ValueError`` naming the missing flag)
    and ``--n-basis >= 2``."""
    missing = [flag for flag, dest in (("--task-vmax", "v_max"), ("--task-amax", "a_max"))
               if not np.isfinite(options.get(dest, np.inf))]
    if missing:
        raise ValueError(f"--method dmp_p needs its limits: add {' and '.join(missing)} (the speed [m/s] and "
                         f"acceleration [m/s^2] bounds of its QP)")
    return check_n_basis(options)


def dmp_p_primitive():
    """The registry entry ``dmp_p``: the RDMP reference with the QP weights, clock ``x = t / T``
    (no co-manipulation guide)."""
    return rdmp_primitive("dmp_p", fit_dmp_p)._replace(options=OPTIONS, guide=None, check_options=check_options)
