"""What guides the hand in the co-manipulation loop: a primitive's reference and its phase's law.

Each primitive that can guide a hand builds one (:attr:`gdmp_jax.primitives.Primitive.guide`);
the closed loop (:mod:`gdmp_jax.loop`) only reads it.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax

from gdmp_jax.primitives._base import PhaseState, Reference, TimingLaw

__all__ = ["Guide"]


class Guide(NamedTuple):
    """What guides the hand: a primitive's reference and the timing law of its phase.

    Attributes
    ----------
    reference : ``PhaseState -> Reference``, called with ``xddot = 0``: the loop adds
        ``tangent * xddot`` itself once the law has set this step's ``xddot`` (exact for every
        primitive of :mod:`gdmp_jax.primitives`, whose ``y_ref''`` is affine in ``xddot``).
    law : TimingLaw of the phase (eq. 27 for the GDMP; any law for the others).
    x_end : where the phase ends (``completion`` and ``progress_lag`` read ``x / x_end``).
    initial : (3,) the hand's initial position (None: the reference at the initial phase; the
        classical DMP's reference is its goal, so its guide gives the start).
    force_gain : how much of ``F_h`` enters the transformation system: 1 as in eq. (28) (and
        for gravity compensation), 0 for a DMP that runs on its own clock and a stiff position
        controller (the human then only pushes against it; SSDMP reads the force in its law).
    """

    reference: Callable[[PhaseState], Reference]
    law: TimingLaw
    x_end: jax.Array
    initial: jax.Array | None = None
    force_gain: float = 1.0
