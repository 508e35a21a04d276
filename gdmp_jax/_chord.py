"""The chord of spatial sampling (Alg. 1, eq. 19) on one raw segment: in position or in pose space.

A :class:`Chord` tells :func:`gdmp_jax.sampling.spatial_sampling` how far a raw point is from the
current spatial sample and where on a raw segment the chord reaches ``delta``. :data:`POSITION` is
the paper's (circle-segment intersection, closed form); :func:`pose_chord` measures
``sqrt(||Delta p||^2 + (l theta)^2)`` with ``theta`` the rotation angle and ``l`` a length scale
[m/rad], so that a rotation in place gives samples.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from gdmp_jax import programs, quaternion as quat

__all__ = ["POSE_NEWTON_STEPS", "POSITION", "Chord", "angle2", "circle_segment_fraction", "pose_chord", "slerp"]


def circle_segment_fraction(a, b, centre, delta):
    """Largest ``lam`` in [0, 1] with ``||a + lam (b - a) - centre|| = delta``.

    ``||a - centre|| <= delta < ||b - centre||`` holds when this is called, so exactly one
    root of the quadratic lies in (0, 1]. The root is taken in the cancellation-free form.
    """
    d = b - a
    w = a - centre
    # Elementwise sums, not jnp.dot: under vmap a dot becomes a slow batched matmul on the CPU.
    qa = jnp.sum(d * d, axis=-1)
    qb = 2.0 * jnp.sum(d * w, axis=-1)
    qc = jnp.sum(w * w, axis=-1) - delta**2  # <= 0
    square = qb * qb - 4.0 * qa * qc
    positive = square > 0  # sqrt(0) has an infinite derivative: 0 * inf would make a gradient NaN
    disc = jnp.where(positive, jnp.sqrt(jnp.where(positive, square, 1.0)), 0.0)
    safe_qa = jnp.where(qa > 0, qa, 1.0)
    plus = (-qb + disc) / (2.0 * safe_qa)
    denom = -qb - disc
    stable = jnp.where(denom != 0, 2.0 * qc / jnp.where(denom != 0, denom, 1.0), plus)
    lam = jnp.where(qb > 0, stable, plus)
    return jnp.clip(jnp.where(qa > 0, lam, 1.0), 0.0, 1.0)


#: Safeguarded Newton steps that polish the pose-space fraction (:func:`pose_chord`): from the
#: first guess, 3 reach round-off on the tests' random segments of up to 1 rad; 2 more are margin.
POSE_NEWTON_STEPS = 5


class Chord(NamedTuple):
    """How Alg. 1 measures a chord: ``distance2(points (..., c), current (c,))`` the squared chord to
    each point; ``fraction(a, b, current, delta, lo)`` the ``lam`` in ``[lo, 1]`` at which the raw
    segment ``[a, b]`` is at chord ``delta`` from ``current``; ``point(a, b, lam)`` that point."""

    distance2: Callable
    fraction: Callable
    point: Callable


#: The paper's chord (19): the Euclidean distance of the positions.
POSITION = Chord(distance2=lambda x, c: jnp.sum((x - c) ** 2, axis=-1),
                 fraction=lambda a, b, c, delta, lo: circle_segment_fraction(a, b, c, delta),
                 point=lambda a, b, lam: a + lam * (b - a))


@programs.jit
def angle2(q_from, q_to):
    """The squared rotation angle [rad^2] from unit quaternions ``q_from`` to ``q_to`` (..., 4), the
    shorter arc: ``|log(q_from^* q_to)|^2``, exact to round-off near 0 and smooth there (one
    program: the host-side checks call it on whole demonstrations)."""
    r = quat.multiply(quat.conjugate(q_from), q_to)
    v = quat.log(jnp.where(r[..., :1] < 0, -r, r))
    return jnp.sum(v * v, axis=-1)


def pose_chord(p: int, scale) -> Chord:
    """The chord in pose space, ``sqrt(||Delta p||^2 + (scale theta)^2)``, on rows of ``p`` positions
    and a unit quaternion; a raw segment is linear in the position and a slerp in the orientation.

    On the segment ``q(u) = q_a exp(u omega)``, so the rotation from the current sample is
    ``exp(v) exp(u omega)`` with ``v = log(q_c^* q_a)``. The first guess adds the rotation vectors,
    ``v + u omega``, which makes the squared chord a quadratic in ``u``
    (:func:`circle_segment_fraction` in ``p + 3`` dimensions; exact when the current sample lies
    on the same segment, ``v`` parallel to ``omega``). :data:`POSE_NEWTON_STEPS` Newton steps on the
    exact ``D(u)^2 - delta^2``, kept in the bracket ``[lo, 1]`` (bisection otherwise), polish it.
    """

    def distance2(x, c):
        return jnp.sum((x[..., :p] - c[:p]) ** 2, axis=-1) + scale**2 * angle2(c[p:], x[..., p:])

    def point(a, b, lam):
        return jnp.concatenate([a[:p] + lam * (b[:p] - a[:p]), slerp(a[p:], b[p:], lam)])

    def fraction(a, b, c, delta, lo):
        turn = quat.multiply(quat.conjugate(a[p:]), b[p:])
        omega = quat.log(jnp.where(turn[:1] < 0, -turn, turn))
        rel = quat.multiply(quat.conjugate(c[p:]), a[p:])
        rel = jnp.where(rel[:1] < 0, -rel, rel)
        v = quat.log(rel)
        first = jnp.concatenate([a[:p] - c[:p], scale * v])
        last = jnp.concatenate([b[:p] - c[:p], scale * (v + omega)])
        guess = jnp.clip(circle_segment_fraction(first, last, jnp.zeros_like(first), delta), lo, 1.0)

        def excess(u):  # D(u)^2 - delta^2
            r = quat.multiply(rel, quat.exp(u * omega))
            w = quat.log(jnp.where(r[:1] < 0, -r, r))
            return jnp.sum((a[:p] + u * (b[:p] - a[:p]) - c[:p]) ** 2) + scale**2 * jnp.sum(w * w) - delta**2

        def polish(_, state):
            u, low, high = state
            f, slope = jax.jvp(excess, (u,), (jnp.ones_like(u),))
            low, high = jnp.where(f <= 0, u, low), jnp.where(f > 0, u, high)
            newton = u - f / jnp.where(slope > 0, slope, 1.0)
            keep = (slope > 0) & (newton >= low) & (newton <= high)
            return jnp.where(keep, newton, 0.5 * (low + high)), low, high

        return jax.lax.fori_loop(0, POSE_NEWTON_STEPS, polish, (guess, lo, jnp.ones_like(lo)))[0]

    return Chord(distance2=distance2, fraction=fraction, point=point)


def slerp(q0, q1, lam):
    """Spherical interpolation of unit quaternions ``(..., 4)`` along the shorter arc."""
    dot = jnp.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = jnp.where(dot < 0, -q1, q1)
    dot = jnp.abs(dot)
    theta = jnp.arccos(jnp.clip(dot, -1.0, 1.0))
    small = theta < 1e-8
    sin_theta = jnp.where(small, 1.0, jnp.sin(theta))
    w0 = jnp.where(small, 1.0 - lam, jnp.sin((1.0 - lam) * theta) / sin_theta)
    w1 = jnp.where(small, lam, jnp.sin(lam * theta) / sin_theta)
    q = w0 * q0 + w1 * q1
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)
