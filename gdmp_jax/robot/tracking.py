"""Robot models that track the GDMP output ``y(t)``, one interface for all.

A robot has ``init(y0, params) -> state``, ``output(state, params) -> (y_m, y_m')`` and
``step(state, params, y, y', F_h) -> state``; ``params`` is the loop's
:class:`~gdmp_jax.hri.LoopParams` (its ``robot`` group: ``t0`` and ``tau``), so every robot parameter
is an array and vmaps.

:class:`TrackingRobot` is ideal tracking (``t0 = tau = 0``), a pure delay ``t0`` (a ring buffer
in the scan carry, whole steps), a first-order low-pass ``tau`` (exact discretisation), or
the delay followed by the low-pass. The MuJoCo Panda in MJX is :class:`gdmp_jax.robot.panda.PandaRobot`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["TrackingState", "TrackingRobot"]


class TrackingState(NamedTuple):
    """Delay-line buffers ``y, v (capacity, 3)``, the write ``index`` and the hand ``y_m, v_m (3,)``."""

    y: jax.Array
    v: jax.Array
    index: jax.Array
    y_m: jax.Array
    v_m: jax.Array


class TrackingRobot:
    """Delay line of capacity ``max_delay`` followed by a first-order low-pass (ignores ``F_h``).

    Parameters
    ----------
    max_delay : largest delay any loop of the batch uses [s] (static: sets the buffer size).
    dt : step [s].
    """

    def __init__(self, max_delay: float, dt: float):
        self.dt = dt
        self.capacity = int(round(max_delay / dt)) + 1

    def init(self, y0, params):
        buf = jnp.broadcast_to(y0, (self.capacity, 3))
        zeros = jnp.zeros_like(buf)
        return TrackingState(y=buf, v=zeros, index=jnp.int32(0), y_m=y0, v_m=jnp.zeros_like(y0))

    def output(self, state, params):
        return state.y_m, state.v_m

    def step(self, state, params, y, ydot, force):
        index = (state.index + 1) % self.capacity
        buf_y = state.y.at[index].set(y)
        buf_v = state.v.at[index].set(ydot)
        lag = jnp.round(params.robot.t0 / self.dt).astype(jnp.int32)
        delayed_y, delayed_v = buf_y[(index - lag) % self.capacity], buf_v[(index - lag) % self.capacity]
        has_filter = params.robot.tau > 0
        gain = jnp.where(has_filter, -jnp.expm1(-self.dt / jnp.where(has_filter, params.robot.tau, 1.0)), 1.0)
        y_m = state.y_m + gain * (delayed_y - state.y_m)
        v_m = jnp.where(has_filter, (y_m - state.y_m) / self.dt, delayed_v)
        return TrackingState(y=buf_y, v=buf_v, index=index, y_m=y_m, v_m=v_m)
