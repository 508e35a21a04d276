"""Unit quaternions ``(w, x, y, z)``: products, the exponential and logarithm maps, rotations.

Every function broadcasts over leading dimensions and is safe to differentiate at the identity
(the small-angle branches use ``where`` on a guarded argument, so no NaN reaches a gradient).
Rotation vectors ``r = theta n`` (axis ``n``, angle ``theta`` [rad]) map to ``exp(r) =
(cos(theta/2), sin(theta/2) n)``; :func:`log` is its inverse, with ``theta`` in ``[0, 2 pi)`` so
that a sign-continuous sequence of quaternions has a continuous logarithm (the double cover).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["multiply", "conjugate", "exp", "log", "to_matrix", "align_signs", "angle_between", "unit"]

_SMALL = 1e-12


def multiply(a, b):
    """The Hamilton product ``a b`` of quaternions ``(..., 4)``."""
    aw, ax, ay, az = jnp.moveaxis(jnp.asarray(a), -1, 0)
    bw, bx, by, bz = jnp.moveaxis(jnp.asarray(b), -1, 0)
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz,
                      aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx,
                      aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def conjugate(q):
    """``q^*`` (the inverse of a unit quaternion), ``(..., 4)``."""
    q = jnp.asarray(q)
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], q.dtype)


def exp(r):
    """The unit quaternion of the rotation vector ``r`` (..., 3)."""
    r = jnp.asarray(r)
    theta2 = jnp.sum(r * r, axis=-1, keepdims=True)
    small = theta2 < _SMALL
    theta = jnp.sqrt(jnp.where(small, 1.0, theta2))
    # sin(theta/2)/theta, and its Taylor series near 0
    factor = jnp.where(small, 0.5 - theta2 / 48.0, jnp.sin(0.5 * theta) / theta)
    w = jnp.where(small, 1.0 - theta2 / 8.0, jnp.cos(0.5 * theta))
    return jnp.concatenate([w, factor * r], axis=-1)


def log(q):
    """The rotation vector ``r`` (..., 3) with ``exp(r) = q`` and ``|r| = 2 atan2(|v|, w)``."""
    q = jnp.asarray(q)
    w, v = q[..., :1], q[..., 1:]
    norm2 = jnp.sum(v * v, axis=-1, keepdims=True)
    near_identity = (norm2 < _SMALL) & (w > 0)
    norm = jnp.sqrt(jnp.maximum(norm2, _SMALL))
    w_safe = jnp.where(near_identity, w, 1.0)
    taylor = 2.0 / w_safe * (1.0 - norm2 / (3.0 * w_safe * w_safe))
    factor = jnp.where(near_identity, taylor, 2.0 * jnp.arctan2(norm, w) / norm)
    return factor * v


def unit(q):
    """``q / |q|``."""
    q = jnp.asarray(q)
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def to_matrix(q):
    """The rotation matrix ``(..., 3, 3)`` of the unit quaternion ``q`` (..., 4)."""
    w, x, y, z = jnp.moveaxis(jnp.asarray(q), -1, 0)
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def align_signs(q) -> np.ndarray:
    """A sequence ``(n, 4)`` with signs flipped so that consecutive quaternions have ``q_k . q_(k-1) >= 0``.

    ``q`` and ``-q`` are the same rotation; after this the sequence, and so its logarithm
    relative to its first element, is continuous (on the host: NumPy in, NumPy out).
    """
    q = np.array(q, dtype=float)
    flips = np.sum(q[1:] * q[:-1], axis=-1) < 0
    q[1:] *= np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)[:, None]
    return q


def angle_between(a, b):
    """The rotation angle [rad] from ``a`` to ``b`` (unit quaternions ``(..., 4)``), in ``[0, pi]``."""
    dot = jnp.abs(jnp.sum(jnp.asarray(a) * jnp.asarray(b), axis=-1))
    return 2.0 * jnp.arccos(jnp.clip(dot, 0.0, 1.0))
