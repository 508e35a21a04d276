"""What guides the hand in the co-manipulation loop: a primitive's reference and its phase's law.

Each primitive that can guide a hand builds one (:attr:`gdmp_jax.primitives.Primitive.guide`);
the closed loop (:mod:`gdmp_jax.loop`) only reads it.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax

from gdmp_jax.primitives._base import PhaseState, Reference, Task, TimingLaw
from gdmp_jax.primitives.timing import admittance

__all__ = ["Guide", "GuideSettings", "admittance_guide"]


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


class GuideSettings(NamedTuple):
    """Settings of the guides of :mod:`gdmp_jax.guides`.

    Attributes
    ----------
    force_scale : SSDMP's ``F_0`` [N]. nu_max : SSDMP's largest speed factor.
    gc_damping : gravity compensation's damping per unit mass [1/s].
    """

    force_scale: float = 10.0
    nu_max: float = 3.0
    gc_damping: float = 10.0


def admittance_guide(reference: Callable) -> Callable:
    """The :attr:`~gdmp_jax.primitives.Primitive.guide` of a primitive over ``params.path``: its
    phase by the admittance (27) of the loop's ``m`` and ``b``, from 0 to ``params.path.s_f``.

    Parameters
    ----------
    reference : the primitive's ``(params, PhaseState, Task) -> Reference``.
    """

    def guide(params, task: Task, settings: GuideSettings):
        x_end = params.path.s_f
        at = lambda phase: reference(params, phase, task)  # noqa: E731
        return lambda loop: Guide(reference=at, law=admittance(loop.admittance.m, loop.admittance.b, x_end), x_end=x_end)

    return guide
