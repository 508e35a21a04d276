"""The human of the co-manipulation loop (Sect. 7.2-7.4): intention, tremor, wander, force.

The human pushes ``F_h = K_h (x_h - y_m) + B_h (x_h' - y_m') + tremor`` toward an intention
``x_h``: a fixed point (Fig. 11c, "stop at a point") or a point moving along the scaled path at
a chosen speed, which may stop at ``s_stop`` or turn back at ``s_turn`` (Fig. 11a, b; the
reversal test of Sect. 7.3), plus a slow seeded drift off the task (``wander``, as in welding,
Sect. 7.4). The tremor is three sinusoids of 8-12 Hz per axis. Their phases are drawn once per
loop from its ``seed``, in float32 whatever the loop's dtype, so that a float32 and a float64
loop meet the same human.

Everything is elementwise, over the scan's ``(3,)`` vectors or the fused kernel's
:class:`~gdmp_jax.loop.vector.Vec3` of lanes.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax.loop import vector
from gdmp_jax.loop.params import Human, TaskParams

__all__ = ["TREMOR_HZ", "WANDER_HZ", "tremor_phases", "wander_phases", "tremor_wave", "wander_wave",
           "intention_phase", "HumanModel", "human_model", "human_force"]

#: Frequencies [Hz] of the tremor's three sinusoids and of the wander's two, per axis.
TREMOR_HZ = (8.0, 10.0, 12.0)
WANDER_HZ = (0.3, 0.7)


def _seeded_phases(key, n_frequencies: int, dtype):
    """Phases ``(n_frequencies, 3 axes)`` in [0, 2 pi), drawn in float32 whatever ``dtype``."""
    return jax.random.uniform(key, (n_frequencies, 3), maxval=2 * jnp.pi, dtype=jnp.float32).astype(dtype)


def tremor_phases(human: Human, dtype):
    """Seeded phases ``(3 frequencies, 3 axes)`` of the tremor of one loop."""
    return _seeded_phases(jax.random.key(human.seed), len(TREMOR_HZ), dtype)


def wander_phases(human: Human, dtype):
    """Seeded phases ``(2 frequencies, 3 axes)`` of the wander (the seed's second stream)."""
    return _seeded_phases(jax.random.fold_in(jax.random.key(human.seed), 1), len(WANDER_HZ), dtype)


def wander_wave(phases, t):
    """The wander's shape and its rate at ``t``: per axis, the mean of two sinusoids of
    :data:`WANDER_HZ` with seeded ``phases`` (one row per frequency, (2, ...)); scale by the
    peak ``wander`` [m]. Elementwise over the rows (arrays or :class:`~gdmp_jax.loop.vector.Vec3`)."""
    omega = [2 * np.pi * f for f in WANDER_HZ]
    wave = sum(vector.apply(jnp.sin, w * t + p) for w, p in zip(omega, phases)) / 2.0
    rate = sum(w * vector.apply(jnp.cos, w * t + p) for w, p in zip(omega, phases)) / 2.0
    return wave, rate


def tremor_wave(phases, t):
    """The tremor's shape at ``t``: per axis, the mean of three sinusoids of :data:`TREMOR_HZ`
    with seeded ``phases`` (one row per frequency, (3, ...)); scale by the peak ``tremor`` [N]."""
    return sum(vector.apply(jnp.sin, 2 * np.pi * f * t + p) for f, p in zip(TREMOR_HZ, phases)) / 3.0


def intention_phase(task: TaskParams, s_f, t):
    """Where a moving intention is along the path at ``t``, ``s_h``, and its rate ``s_h'``
    (elementwise over the task's fields): from ``s_start`` at ``speed`` to ``s_stop`` (clipped to
    ``[0, s_f]``), or back to 0 from ``s_turn``."""
    s_end = jnp.clip(task.s_stop, 0.0, s_f)
    speed = jnp.where(task.speed > 0, task.speed, 1.0)
    turns = task.s_turn < s_end
    turn = jnp.minimum(task.s_turn, s_end)
    t_turn = jnp.maximum(turn - task.s_start, 0.0) / speed
    back = turns & (t >= t_turn)
    s_h = jnp.where(back, jnp.maximum(turn - speed * (t - t_turn), 0.0), jnp.minimum(task.s_start + speed * t, s_end))
    rate = jnp.where(back, jnp.where(s_h > 0, -speed, 0.0), jnp.where(s_h < s_end, speed, 0.0))
    return s_h, rate


class HumanModel(NamedTuple):
    """The human of one loop (or of a block of lanes), built once before the loop runs.

    Attributes
    ----------
    human : Human. task : TaskParams (``target`` a 3-vector). s_f : the end of the path [m].
    moving : ``task.speed > 0`` (a moving intention).
    tremor_phases, wander_phases : rows of 3-vectors, one per frequency (see :func:`tremor_wave`,
        :func:`wander_wave`); None: no loop of the batch has tremor (wander), so its term is
        left out statically (it would add exactly 0).
    """

    human: Human
    task: TaskParams
    s_f: jax.Array
    moving: jax.Array
    tremor_phases: object
    wander_phases: object


def human_model(human: Human, task: TaskParams, s_f, dtype) -> HumanModel:
    """The :class:`HumanModel` of ONE loop (scalar fields, ``target (3,)``), its phases seeded."""
    return HumanModel(human=human, task=task, s_f=s_f, moving=task.speed > 0,
                      tremor_phases=tremor_phases(human, dtype), wander_phases=wander_phases(human, dtype))


def human_force(model: HumanModel, lookup: Callable, t, y_m, ydot_m):
    """The human force ``F_h`` at ``t`` on a hand at ``y_m`` moving at ``ydot_m``.

    Parameters
    ----------
    model : HumanModel. lookup : ``(s, order) -> (y*(s), dy*/ds, ...)`` the scaled path and
        ``order`` derivatives (3-vectors). t : time [s]. y_m, ydot_m : the hand (3-vectors).

    Returns
    -------
    F_h : 3-vector [N] (per unit mass in eq. 28).
    """
    human, task = model.human, model.task
    s_h, rate = intention_phase(task, model.s_f, t)
    point, slope = lookup(s_h, 1)
    x_h = vector.where(model.moving, point, task.target)
    xdot_h = vector.where(model.moving, slope * rate, 0.0)
    if model.wander_phases is not None:
        drift, drift_rate = wander_wave(model.wander_phases, t)
        x_h, xdot_h = x_h + human.wander * drift, xdot_h + human.wander * drift_rate
    force = human.k_h * (x_h - y_m) + human.b_h * (xdot_h - ydot_m)
    if model.tremor_phases is not None:
        force = force + human.tremor * tremor_wave(model.tremor_phases, t)
    return force
