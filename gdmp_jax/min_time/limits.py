"""The limits of eq. (24)-(26) and joint torques: their type, builder, the boundary states and the host-side checks.

Every limit of eq. (24)-(26) has the form ``|g(s, alpha)| / T_f^p <= limit`` with
``alpha_k = d^k s / d tau^k`` in normalised time and ``p`` = :data:`ORDERS` (1 velocities,
2 accelerations, 3 jerk). The joint torques ``a sddot + b sdot^2 + c`` (:mod:`~gdmp_jax.min_time.torque`)
have no one order (gravity ``c`` does not scale with ``T_f``): the exact method only.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax._constraints import CONSTRAINTS

__all__ = ["CONSTRAINTS", "ORDERS", "Boundary", "Limits", "active_groups", "broadcast_problem", "check_boundary",
           "check_problem", "limits", "shared_inputs"]

#: The time order ``p`` of each constraint group of eq. (24)-(26): its bound scales as ``T_f^-p``.
ORDERS = {"sdot": 1, "sddot": 2, "sdddot": 3, "task_v": 1, "task_a": 2, "joint_v": 1, "joint_a": 2}


class Limits(NamedTuple):
    """Limits of eq. (24)-(26); ``inf`` switches one off. Leading batch dimensions allowed.

    Attributes
    ----------
    sdot, sddot, sdddot : (...) phase velocity [m/s], acceleration, jerk (24).
    task_v, task_a : (...) norm of the task-space velocity and acceleration (25).
    joint_v, joint_a : (..., n) per-coordinate velocity and acceleration of the joint path (26).
    joint_torque : (..., n) joint torques [N m] along the joint path (needs its dynamics).
    """

    sdot: jax.Array
    sddot: jax.Array
    sdddot: jax.Array
    task_v: jax.Array
    task_a: jax.Array
    joint_v: jax.Array
    joint_a: jax.Array
    joint_torque: jax.Array = np.inf


class Boundary(NamedTuple):
    """The phase velocity at the ends, ``sdot(0)`` and ``sdot(T_f)`` (default rest), so that the
    phases of consecutive path segments join without stopping; scalars or arrays that broadcast
    to the batch. The exact method, and the jerk method (the gradient solver's phase starts and
    ends at rest). With a jerk limit the phase's acceleration is continuous, so the jerk method
    also takes ``sddot(0)`` and ``sddot(T_f)``: ``sddot_start``, ``sddot_end`` (None, the
    default, is 0; any sign); the exact and the gradient methods refuse nonzero ones.
    """

    sdot_start: float = 0.0
    sdot_end: float = 0.0
    sddot_start: float | None = None
    sddot_end: float | None = None


def _as_limit(name: str, value) -> np.ndarray:
    """``value`` as a float array; ``ValueError`` naming the limit for a string, None, a complex
    number or anything else that is not a real number."""
    if _validation.not_a_number(value):
        raise ValueError(f"limit {name} must be a real number (inf switches it off), got {value!r}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"limit {name} must be a real number (inf switches it off), got {value!r}") from exc


def limits(sdot=np.inf, sddot=np.inf, sdddot=np.inf, task_v=np.inf, task_a=np.inf, joint_v=np.inf, joint_a=np.inf,
           n_joints: int = 7, joint_torque=np.inf) -> Limits:
    """Build :class:`Limits`, checking that each is > 0 (``inf`` = off) and at least one is set.

    Raises
    ------
    ValueError
        A limit is NaN or <= 0, or no limit bounds the motion (the minimum time would be 0).
    """
    values = {}
    for name, value in zip(CONSTRAINTS, (sdot, sddot, sdddot, task_v, task_a, joint_v, joint_a, joint_torque)):
        arr = _as_limit(name, value)
        if np.any(np.isnan(arr)) or np.any(arr <= 0):
            raise ValueError(f"limit {name} must be > 0 (inf switches it off), got {arr.ravel()[np.argmax(~(arr > 0))]:g}")
        if name.startswith("joint") and arr.ndim == 0:
            arr = np.full(n_joints, float(arr))
        values[name] = arr
    if all(np.all(np.isinf(v)) for v in values.values()):
        raise ValueError("no finite limit given: the minimum time is 0 (set at least one of the limits)")
    return Limits(**{name: jax.device_put(v) for name, v in values.items()})  # jnp.asarray would compile a program


def check_problem(path, lim: Limits, joint_path, degree: int | None, concrete: bool) -> int:
    """Check a problem of :func:`~gdmp_jax.min_time.min_time_phase` on the host; return its degree.

    ``degree`` defaults to 2 when a jerk limit is finite, else 1; where the limits are traced
    (``concrete`` false) nothing can be read and it must be given; ``s_f`` is checked where the
    path is concrete.

    Raises
    ------
    ValueError
        Joint limits without a joint path, a non-positive ``s_f``, a jerk limit with
        ``degree = 1``, or no ``degree`` when traced.
    """
    if not concrete:
        if degree is None:
            raise ValueError("degree must be given when min_time_phase's limits are traced (1 without a jerk limit, "
                             "2 with one)")
        return degree
    joint_limited = any(np.any(np.isfinite(np.asarray(x))) for x in (lim.joint_v, lim.joint_a, lim.joint_torque))
    if joint_path is None and joint_limited:
        raise ValueError("joint limits (joint_v, joint_a, joint_torque) are set but no joint_path q*(s) is given")
    if _validation.is_concrete(path.s_f) and np.any(np.asarray(path.s_f) <= 0):
        raise ValueError(f"path.s_f must be > 0, got {np.min(np.asarray(path.s_f)):g}")
    jerk_limited = bool(np.any(np.isfinite(np.asarray(lim.sdddot))))
    degree = (2 if jerk_limited else 1) if degree is None else degree
    if jerk_limited and degree == 1:
        raise ValueError("a jerk limit (sdddot) needs degree=2: with degree=1 sddot jumps")
    return degree


def check_boundary(boundary: Boundary) -> Boundary:
    """``boundary`` as float64 arrays; ``ValueError`` naming a speed that is not finite or is
    negative, or an acceleration (``sddot_start``, ``sddot_end``: None stays None) that is not finite."""
    values = {}
    for name, value in zip(Boundary._fields, boundary):
        if not name.startswith("sddot"):
            values[name] = _validation.positive(f"boundary {name}", value, allow_zero=True)
        else:
            values[name] = None if value is None else _validation.as_finite(f"boundary {name}", value)
    return Boundary(**values)


def active_groups(lim: Limits, has_joint_path: bool, concrete: bool) -> tuple[str, ...]:
    """The constraint groups to evaluate: those with a finite limit somewhere in the batch.

    When traced every group is kept (an ``inf`` limit then gives a ratio of 0); the joint groups
    need a joint path.
    """
    groups = CONSTRAINTS if has_joint_path else CONSTRAINTS[:5]
    if not concrete:
        return groups
    return tuple(name for name in groups if np.any(np.isfinite(np.asarray(getattr(lim, name)))))


def shared_inputs(path, joint_path) -> tuple[bool, bool, bool, bool]:
    """Which of ``(path, eta, joint_path, lim)`` every lane of a batch shares: a path without
    batch dimensions is shared by all lanes, not broadcast (one table per batch)."""
    return (path.weights.ndim == 2, False, joint_path is None or joint_path.weights.ndim == 2, False)


def broadcast_problem(path, lim: Limits, eta, joint_path, batch_shape: tuple):
    """``(lim, eta)``: the limits and ``eta`` (default ones) in the path's dtype, broadcast to
    ``batch_shape``; traceable (the exact method runs it inside its compiled call).

    Without a joint path the joint limits become placeholders (ones; no group reads them).
    """
    if joint_path is None:
        lim = lim._replace(joint_v=jnp.ones(1), joint_a=jnp.ones(1), joint_torque=jnp.ones(1))
    dtype = path.weights.dtype
    eta = jnp.ones(path.weights.shape[-1], dtype) if eta is None else jnp.asarray(eta, dtype)
    to_batch = lambda x, core: jnp.broadcast_to(x, batch_shape + jnp.shape(x)[jnp.ndim(x) - core:])  # noqa: E731
    lim = Limits(*(to_batch(jnp.asarray(x, dtype), core) for x, core in zip(lim, (0,) * 5 + (1, 1, 1))))
    return lim, to_batch(eta, 1)
