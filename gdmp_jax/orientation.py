"""Orientation along the path: a unit-quaternion GDMP in arc length (eq. 15-16 on S^3).

The demonstrated tool orientations ``q_k`` at the spatial samples (slerp at ``t_Delta,k``,
Alg. 1) are made sign-continuous (the double cover), and written as rotation vectors relative
to the first one, ``v_k = log(q_0^* q_k)``. These are fitted with the same RBFs and
endpoint-constrained least squares as the position (eq. 10-11, as in Koutras & Doulgeri 2020,
ref. [50] of the paper), so

    R*(s) = q_0 exp(v*(s))

is a unit quaternion by construction (normalised once more to round-off), continuous, and
``R*(0) = q_0``, ``R*(s_f) = q_g`` exactly.

Angular velocity. With ``R*'(s) = dR*/ds`` the spatial angular velocity along the path is
``omega*(s) = 2 vec(R*'(s) R*(s)^*)`` [rad/m]; under a phase ``s(t)`` the reference is
``omega_ref = omega*(s) sdot`` and ``alpha_ref = omega*'(s) sdot^2 + omega*(s) sddot`` (the
counterpart of eq. 14-16). Both come from forward-mode derivatives of ``R*(s)``.

New start and goal (the counterpart of eq. 9). The demonstrated rotation ``v_g = v*(s_f)``
becomes ``v_g' = log(q_0'^* q_g')`` through the matrix ``K = (|v_g'| / |v_g|) Q`` with ``Q`` the
rotation that turns ``v_g`` onto ``v_g'``: ``R_ref(s) = q_0' exp(K v*(s))`` starts at ``q_0'`` and
ends at ``q_g'``, and a new start alone keeps the demonstrated relative rotation.

Transformation system. With the error ``e = log(R_ref q^*)`` (world frame, shorter arc),

    omega' = alpha_ref + D (omega_ref - omega) + K e + F,

integrated by semi-implicit Euler on the group: ``omega += dt omega'``, ``q = exp(omega dt) q``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation, programs
from gdmp_jax import quaternion as quat
from gdmp_jax.path import GeometricPath, evaluate, fit_path
from gdmp_jax.sampling import SpatialSamples

__all__ = ["OrientationPath", "OrientationTrajectory", "fit_orientation", "evaluate_orientation", "adapt",
           "orientation_rollout", "check_quaternion"]


class OrientationPath(NamedTuple):
    """``R*(s) = q0 exp(v*(s))``: ``rotation`` the GeometricPath ``v*(s)`` (d = 3, ``v*(0) = 0``),
    ``q0`` (4,) the demonstrated start orientation ``(w, x, y, z)``."""

    rotation: GeometricPath
    q0: jax.Array


class OrientationTrajectory(NamedTuple):
    """A rollout of the orientation: ``q (n, 4)`` unit quaternions, ``omega, alpha (n, 3)``
    angular velocity [rad/s] and acceleration [rad/s^2], world frame."""

    q: jax.Array
    omega: jax.Array
    alpha: jax.Array


def check_quaternion(name: str, value, tol: float = 1e-3) -> np.ndarray:
    """``value`` as a unit quaternion (4,); ``ValueError`` naming ``name`` for a zero norm or one
    further than ``tol`` from 1 (within it the quaternion is normalised)."""
    q = _validation.as_finite(name, value, ndim=1)
    if q.shape != (4,):
        raise ValueError(f"{name} must be a quaternion w, x, y, z (4 values), got {q.shape[0]}")
    norm = float(np.linalg.norm(q))
    if norm == 0 or abs(norm - 1) > tol:
        raise ValueError(f"{name} must be a unit quaternion, got norm {norm:.6g} (tolerance {tol:g})")
    return q / norm


def fit_orientation(samples: SpatialSamples, n_basis: int = 22, columns: slice = slice(3, 7)) -> OrientationPath:
    """Fit ``R*(s)`` to the quaternion columns of one demonstration's spatial samples.

    Parameters
    ----------
    samples : SpatialSamples with ``y (capacity, 7)``: position, then ``qw, qx, qy, qz``.
    n_basis : RBFs (the position's 22 by default). columns : the quaternion columns of ``y``.

    Raises
    ------
    ValueError
        Fewer than 4 quaternion columns, or non-unit quaternions.
    """
    count = int(samples.count)
    q = np.asarray(samples.y)[:count, columns]
    if q.shape[-1] != 4:
        raise ValueError(f"samples.y must hold 4 quaternion columns at {columns}, got {q.shape[-1]}")
    norms = np.linalg.norm(q, axis=-1)
    if np.any(np.abs(norms - 1) > 1e-6):
        raise ValueError(f"the samples' quaternions must be unit, found norm {norms[np.argmax(np.abs(norms - 1))]:.6g}")
    q = quat.align_signs(q / norms[:, None])
    dtype = np.asarray(samples.y).dtype
    v = np.array(quat.log(quat.multiply(quat.conjugate(q[:1]), q)), dtype=dtype)
    v[0] = 0.0
    padded = np.concatenate([v, np.broadcast_to(v[-1], (samples.s.shape[-1] - count, 3))], axis=0)
    return OrientationPath(rotation=fit_path(samples._replace(y=jnp.asarray(padded)), n_basis), q0=jnp.asarray(q[0]))


def _quaternion_at(op: OrientationPath, s):
    v = evaluate(op.rotation, jnp.reshape(s, (1,)), order=0)[0][0]
    return quat.unit(quat.multiply(op.q0, quat.exp(v)))


def evaluate_orientation(op: OrientationPath, s):
    """``R*(s)`` and the spatial angular velocity ``omega*(s)`` and its derivative ``omega*'(s)``.

    Parameters
    ----------
    op : OrientationPath. s : (n,) arc lengths [m].

    Returns
    -------
    q : (n, 4). omega : (n, 3) [rad/m]. domega : (n, 3) [rad/m^2].
    """
    return _evaluate_orientation(op, jnp.asarray(s, op.rotation.weights.dtype))


@programs.jit
def _evaluate_orientation(op: OrientationPath, s):
    # One program: called eagerly, the nested jvp under vmap would compile op by op (3x slower).
    def single(si):
        f = lambda x: _quaternion_at(op, x)  # noqa: E731
        one = jnp.ones_like(si)
        q, dq = jax.jvp(f, (si,), (one,))
        _, ddq = jax.jvp(lambda x: jax.jvp(f, (x,), (one,))[1], (si,), (one,))
        omega = 2.0 * quat.multiply(dq, quat.conjugate(q))[1:]
        domega = 2.0 * (quat.multiply(ddq, quat.conjugate(q)) + quat.multiply(dq, quat.conjugate(dq)))[1:]
        return q, omega, domega

    return jax.vmap(single)(s)


def _turning(a, b):
    """The rotation matrix (3, 3) that turns the direction of ``a`` onto that of ``b`` (3,)."""
    a = a / jnp.linalg.norm(a)
    b = b / jnp.linalg.norm(b)
    k = jnp.cross(a, b)
    c = jnp.dot(a, b)
    cross = jnp.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]], a.dtype)
    general = jnp.eye(3, dtype=a.dtype) + cross + cross @ cross / jnp.where(c > -1.0 + 1e-12, 1.0 + c, 1.0)
    # a and b opposite: a half turn about an axis u orthogonal to a
    u = jnp.cross(a, jnp.eye(3, dtype=a.dtype)[jnp.argmin(jnp.abs(a))])
    u = u / jnp.linalg.norm(u)
    half_turn = 2.0 * jnp.outer(u, u) - jnp.eye(3, dtype=a.dtype)
    return jnp.where(c > -1.0 + 1e-12, general, half_turn)


def adapt(op: OrientationPath, start=None, goal=None, tol: float = 1e-6) -> OrientationPath:
    """The reference path for a new start and goal orientation (see the module docstring).

    Parameters
    ----------
    op : the demonstrated OrientationPath. start, goal : (4,) unit quaternions (default the
    demonstrated ones). tol : smallest demonstrated rotation [rad] that a new goal may rescale.

    Raises
    ------
    ValueError
        A new goal while the demonstrated orientation does not change (``|v_g| < tol``): there is
        no rotation to rescale.
    """
    q_start = op.q0 if start is None else quat.unit(jnp.asarray(start, op.q0.dtype))
    if goal is None:
        return op._replace(q0=q_start)
    v_g = op.rotation.goal
    if _validation.is_concrete(v_g) and float(np.linalg.norm(np.asarray(v_g))) < tol:
        raise ValueError("the demonstrated orientation does not change along the path: a new goal orientation "
                         "cannot be reached by rescaling it (give only a new start)")
    relative = quat.multiply(quat.conjugate(q_start), quat.unit(jnp.asarray(goal, op.q0.dtype)))
    v_new = quat.log(jnp.where(relative[0] < 0, -relative, relative))
    # the same rotation the other way round, (theta - 2 pi) n: taken when it is nearer the
    # demonstrated turn (a demonstration that turns past a half turn keeps its direction)
    theta = jnp.maximum(jnp.linalg.norm(v_new), 1e-12)
    other = v_new * (1.0 - 2.0 * jnp.pi / theta)
    v_new = jnp.where(jnp.linalg.norm(other - v_g) < jnp.linalg.norm(v_new - v_g), other, v_new)
    scale = jnp.linalg.norm(v_new) / jnp.linalg.norm(v_g)
    k = scale * _turning(v_g, jnp.where(jnp.linalg.norm(v_new) > 0, v_new, v_g))
    r = op.rotation
    return OrientationPath(rotation=r._replace(weights=r.weights @ k.T, start=r.start @ k.T, goal=r.goal @ k.T), q0=q_start)


def orientation_rollout(op: OrientationPath, phase, dt: float, start=None, goal=None, stiffness=400.0,
                        damping=40.0, torque=None) -> OrientationTrajectory:
    """Roll the orientation transformation system out under a phase ``s(t)`` (module docstring).

    Parameters
    ----------
    op : OrientationPath. phase : PhaseState with arrays ``x, xdot, xddot (n,)``: ``s, sdot,
        sddot`` at the steps (any timing law's table: the position rollout's clock).
    dt : step [s]. start, goal : (4,) new start and goal orientation (see :func:`adapt`).
    stiffness, damping : K and D of the system (default the position's ``alpha beta = 400``,
        ``alpha = 40``). torque : optional (n, 3) external angular acceleration ``F``.

    Returns
    -------
    OrientationTrajectory of ``n`` steps; it starts on the reference.
    """
    ref = adapt(op, start, goal)
    s, sdot, sddot = (jnp.asarray(a, op.rotation.weights.dtype) for a in (phase.x, phase.xdot, phase.xddot))
    q_ref, w_s, dw_s = evaluate_orientation(ref, s)
    omega_ref = w_s * sdot[:, None]
    alpha_ref = dw_s * (sdot**2)[:, None] + w_s * sddot[:, None]
    torque = jnp.zeros_like(omega_ref) if torque is None else jnp.asarray(torque, omega_ref.dtype)

    def step(state, inputs):
        q, omega = state
        qr, wr, ar, f = inputs
        error = quat.multiply(qr, quat.conjugate(q))
        e = quat.log(jnp.where(error[0] < 0, -error, error))
        alpha = ar + damping * (wr - omega) + stiffness * e + f
        omega_next = omega + dt * alpha
        q_next = quat.unit(quat.multiply(quat.exp(omega_next * dt), q))
        return (q_next, omega_next), (q, omega, alpha)

    _, (q, omega, alpha) = jax.lax.scan(step, (q_ref[0], omega_ref[0]), (q_ref, omega_ref, alpha_ref, torque))
    return OrientationTrajectory(q=q, omega=omega, alpha=alpha)
