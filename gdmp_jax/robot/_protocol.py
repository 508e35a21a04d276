"""The interface every robot of the co-manipulation loop implements.

A robot is any object with the three pure functions and three attributes of :class:`Robot`;
it need not inherit from it (structural typing, ``isinstance`` checks the names only). ``params``
is the loop's ``LoopParams`` (:mod:`gdmp_jax.loop`): every robot parameter is an array, so
robots vmap over a batch of loops. The loop puts every robot behind a
:class:`~gdmp_jax.robot.tracking.CommandPath` (delay and low-pass), so ``y, y'`` reach
``step`` already delayed and filtered.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import jax

__all__ = ["Robot"]


@runtime_checkable
class Robot(Protocol):
    """A hand that follows the command ``(y, y')`` of the loop under the human force ``F_h``.

    Attributes
    ----------
    name : the registry name (:data:`gdmp_jax.robot.NAMES`).
    differentiable : ``jax.grad`` through ``init``, ``output`` and ``step`` is supported
        (reverse mode; e.g. for :mod:`gdmp_jax.tuning`).
    reads : the ``LoopParams`` entries the robot itself reads, as ``"group"`` (a whole group)
        or ``"group.field"`` (e.g. ``"robot.t0"``); ``()`` when it reads none. The loop needs
        to fill only these (and those of the command path in front).
    """

    name: str
    differentiable: bool
    reads: tuple[str, ...]

    def init(self, y0: jax.Array, params) -> Any:
        """The state at rest with the hand at ``y0 (3,)``; ``params``: LoopParams of one loop."""

    def output(self, state, params) -> tuple[jax.Array, jax.Array]:
        """The hand's position and velocity ``(y_m (3,), y_m' (3,))`` in ``state``."""

    def step(self, state, params, y: jax.Array, ydot: jax.Array, force: jax.Array) -> Any:
        """The state one step later, commanded ``y, y' (3,)`` under the human force ``F_h (3,)`` [N]."""
