"""The command path in front of every robot, and the ideal robot.

Every robot implements :class:`~gdmp_jax.robot.Robot`: ``init(y0, params) -> state``,
``output(state, params) -> (y_m, y_m')`` and ``step(state, params, y, y', F_h) -> state``;
``params`` is the loop's ``LoopParams``, so every robot parameter is an array and vmaps.

The delay ``t0`` and the low-pass ``tau`` of Sect. 7.2 are not part of any robot: they sit on
its command path. :class:`CommandPath` composes a delay line (a ring buffer in the scan carry,
whole steps) followed by a first-order low-pass (exact discretisation) in front of any robot,
reading ``params.robot``; the closed loop wraps every robot in it. The robots
behind it are :class:`IdealRobot` (the hand is exactly the command) and the MuJoCo Pandas in MJX,
:class:`gdmp_jax.robot.panda_torque.PandaTorqueRobot` (torque controlled) and
:class:`gdmp_jax.robot.panda.PandaRobot` (position actuators).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["IdealRobot", "CommandState", "CommandPath", "delay_steps", "low_pass"]


class IdealRobot:
    """Perfect tracking: the hand is the command it last received, ``(y, y')`` (ignores ``F_h``).

    Differentiable; reads no ``LoopParams``.
    """

    name = "ideal"
    differentiable = True
    reads: tuple[str, ...] = ()

    def init(self, y0, params):
        return y0, jnp.zeros_like(y0)

    def output(self, state, params):
        return state

    def step(self, state, params, y, ydot, force):
        return y, ydot


def delay_steps(t0, dt: float):
    """The delay ``t0`` [s] in whole steps of ``dt`` (int32)."""
    return jnp.round(t0 / dt).astype(jnp.int32)


def low_pass(y_c, delayed_y, delayed_v, tau, dt: float):
    """One step of the first-order command filter of time constant ``tau`` (exact
    discretisation; ``tau = 0``: none), elementwise: the new filtered command ``y_c`` and its
    velocity (the filter's finite difference, or the delayed velocity without a filter)."""
    has_filter = tau > 0
    gain = jnp.where(has_filter, -jnp.expm1(-dt / jnp.where(has_filter, tau, 1.0)), 1.0)
    new_y_c = y_c + gain * (delayed_y - y_c)
    return new_y_c, jnp.where(has_filter, (new_y_c - y_c) / dt, delayed_v)


class CommandState(NamedTuple):
    """Delay-line buffers ``y, v (capacity, 3)``, the write ``index``, the filtered command
    ``y_c, v_c (3,)`` and the state of the robot behind."""

    y: jax.Array
    v: jax.Array
    index: jax.Array
    y_c: jax.Array
    v_c: jax.Array
    inner: object


class CommandPath:
    """A delay line of capacity ``max_delay`` and a first-order low-pass in front of ``robot``.

    The command ``(y, y')`` is delayed by ``round(t0 / dt)`` steps, then filtered with time
    constant ``tau`` (``tau = 0``: no filter; the filtered velocity is then the delayed one, else
    the filter's finite difference), then sent to ``robot``. A :class:`~gdmp_jax.robot.Robot`
    itself: ``name`` and ``differentiable`` are the inner robot's, ``reads`` adds
    ``robot.t0, robot.tau`` to the inner robot's.

    Parameters
    ----------
    robot : the robot behind (default :class:`IdealRobot`).
    max_delay : largest delay any loop of the batch uses [s] (static: sets the buffer size).
    dt : step [s].
    """

    def __init__(self, robot=None, max_delay: float = 0.05, dt: float = 1e-3):
        self.robot = IdealRobot() if robot is None else robot
        self.dt = dt
        self.capacity = int(round(max_delay / dt)) + 1

    @property
    def name(self) -> str:
        return self.robot.name

    @property
    def differentiable(self) -> bool:
        return self.robot.differentiable

    @property
    def reads(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(("robot.t0", "robot.tau") + tuple(self.robot.reads)))

    def init(self, y0, params):
        buf = jnp.broadcast_to(y0, (self.capacity, 3))
        zero = jnp.zeros_like(y0)
        return CommandState(y=buf, v=jnp.zeros_like(buf), index=jnp.int32(0), y_c=y0, v_c=zero,
                            inner=self.robot.init(y0, params))

    def output(self, state, params):
        return self.robot.output(state.inner, params)

    def step(self, state, params, y, ydot, force):
        index = (state.index + 1) % self.capacity
        buf_y = state.y.at[index].set(y)
        buf_v = state.v.at[index].set(ydot)
        lag = delay_steps(params.robot.t0, self.dt)
        delayed_y, delayed_v = buf_y[(index - lag) % self.capacity], buf_v[(index - lag) % self.capacity]
        y_c, v_c = low_pass(state.y_c, delayed_y, delayed_v, params.robot.tau, self.dt)
        inner = self.robot.step(state.inner, params, y_c, v_c, force)
        return CommandState(y=buf_y, v=buf_v, index=index, y_c=y_c, v_c=v_c, inner=inner)
