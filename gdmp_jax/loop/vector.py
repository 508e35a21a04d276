"""The 3-vectors of the loop's step, in either engine's form.

:func:`gdmp_jax.loop.step.step` is written once over 3-vectors that support ``+ - * /`` (with
scalars and with each other, elementwise) and ``@`` (the dot product), plus the helpers below.
The scan passes ``(3,)`` arrays, on which the helpers are the ``jax.numpy`` functions
themselves (so its program is unchanged); the fused kernel passes :class:`Vec3`, three arrays
``(block,)`` of one value per loop (Triton tiles must have power-of-2 shapes, so a loop's
vector cannot be a ``(block, 3)`` tile), on which every operation is spelled per axis.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

__all__ = ["Vec3", "apply", "where", "norm", "scaled_dot", "all_finite"]


@jax.tree_util.register_pytree_node_class
class Vec3:
    """A 3-vector of per-lane arrays ``(x, y, z)``; elementwise arithmetic, ``@`` the dot product
    ``x_0 y_0 + x_1 y_1 + x_2 y_2``. A scalar or array operand applies to every axis."""

    __slots__ = ("axes",)
    __array_ufunc__ = None  # numpy defers to the reflected operators below

    def __init__(self, x, y, z):
        self.axes = (x, y, z)

    def tree_flatten(self):
        return self.axes, None

    @classmethod
    def tree_unflatten(cls, _, axes):
        return cls(*axes)

    def __iter__(self):
        return iter(self.axes)

    def __getitem__(self, a: int):
        return self.axes[a]

    def _zip(self, other, op):
        others = other.axes if isinstance(other, Vec3) else (other,) * 3
        return Vec3(*(op(u, v) for u, v in zip(self.axes, others)))

    def __add__(self, other):
        return self._zip(other, lambda u, v: u + v)

    def __radd__(self, other):
        return self._zip(other, lambda u, v: v + u)

    def __sub__(self, other):
        return self._zip(other, lambda u, v: u - v)

    def __rsub__(self, other):
        return self._zip(other, lambda u, v: v - u)

    def __mul__(self, other):
        return self._zip(other, lambda u, v: u * v)

    def __rmul__(self, other):
        return self._zip(other, lambda u, v: v * u)

    def __truediv__(self, other):
        return self._zip(other, lambda u, v: u / v)

    def __matmul__(self, other):
        (x0, x1, x2), (y0, y1, y2) = self.axes, other.axes
        return x0 * y0 + x1 * y1 + x2 * y2


def apply(fn: Callable, v):
    """``fn`` elementwise: per axis of a :class:`Vec3`, else on the array itself."""
    return Vec3(*(fn(a) for a in v)) if isinstance(v, Vec3) else fn(v)


def where(condition, a, b):
    """``jnp.where(condition, a, b)`` with a per-loop ``condition`` and 3-vectors (or scalars) ``a, b``."""
    if isinstance(a, Vec3) or isinstance(b, Vec3):
        a_axes = a.axes if isinstance(a, Vec3) else (a,) * 3
        b_axes = b.axes if isinstance(b, Vec3) else (b,) * 3
        return Vec3(*(jnp.where(condition, u, v) for u, v in zip(a_axes, b_axes)))
    return jnp.where(condition, a, b)


def norm(v):
    """The Euclidean norm ``sqrt(v^T v)`` (``jnp.linalg.norm`` of an array)."""
    return jnp.sqrt(v @ v) if isinstance(v, Vec3) else jnp.linalg.norm(v)


def scaled_dot(c, u, v):
    """``c u^T v`` in each form's own order: ``(c u) @ v`` for arrays (the scan's program, XLA's
    dot), ``c (u @ v)`` for a Vec3 (one multiply per lane); the two agree to rounding."""
    return c * (u @ v) if isinstance(u, Vec3) else (c * u) @ v


def all_finite(v):
    """Whether every entry of ``v`` is finite."""
    if isinstance(v, Vec3):
        x, y, z = (jnp.isfinite(a) for a in v)
        return x & y & z
    return jnp.all(jnp.isfinite(v))
