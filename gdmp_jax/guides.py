"""Guides for the co-manipulation loop (Sect. 7.3-7.4): every method that can guide a hand as a
:class:`~gdmp_jax.primitives.Guide` for the loop's ``simulate(..., guide=...)``.

=========== ============================================ =======================================
name        reference                                    phase
=========== ============================================ =======================================
gdmp        its arc-length path (the loop's default)     admittance (27) on ``s``
rdmp        the RDMP path over normalised time ``x``     admittance (27) on ``x``; its tangent
                                                         ``dy/dx`` vanishes in the pauses
aldmp       the ALDMP path over ``lambda``               admittance (27) on ``lambda``
ssdmp       the classical DMP                            its own clock, speed factor ``nu``
                                                         driven by the human force
dmp         the classical DMP                            its own clock (canonical system)
gc          none: gravity compensation, the hand a free  none
            mass-damper that follows the human
=========== ============================================ =======================================

Each primitive builds its own guide (:attr:`gdmp_jax.primitives.Primitive.guide`, in the
primitive's file); a method installed or registered with a guide is one more name here.
SSDMP's speed factor follows ``nu* = clip(1 + F_h . v_hat / F_0, 0, nu_max)`` with ``v_hat``
the direction of the DMP's own velocity: pushing along the motion speeds it up, holding back
slows it to a stop; it never runs backwards (``F_0 = 10 N``, ``nu_max = 3``, lag 50 ms).
Gravity compensation is ``y'' = F_h - b_gc y'`` (unit mass, as eq. 28 takes ``F_h``). The
classical DMP and SSDMP are played by a stiff position controller: ``F_h`` does not enter their
transformation system (``Guide.force_gain = 0``); the human only pushes against them, and SSDMP
reads that push in its speed factor.
"""

from __future__ import annotations

import jax.numpy as jnp

from gdmp_jax import primitives as P
from gdmp_jax.primitives import Guide, GuideSettings, Reference, Task, TimingLaw, phase_state

__all__ = ["METHODS", "guide", "guiding"]

#: The methods of the comparison, in the order of the paper's tables.
METHODS = ("gdmp", "rdmp", "ssdmp", "aldmp", "dmp", "gc")


def guiding() -> tuple[str, ...]:
    """Every method :func:`guide` takes: :data:`METHODS`, then the installed and registered
    primitives that have a guide."""
    return METHODS + tuple(name for name in P.names() if name not in METHODS and P.get(name).guide is not None)


def _still() -> TimingLaw:
    """A phase that never moves (gravity compensation has none)."""
    return TimingLaw(init=lambda: jnp.zeros(()), step=lambda state, inputs, dt: state, phase=lambda state: phase_state(state))


def _gravity_compensation(start, damping):
    zero = jnp.zeros_like(start)
    still = Reference(y=start, ydot=zero, yddot=zero, stiffness=zero, damping=zero + damping, tangent=zero)
    return lambda loop: Guide(reference=lambda phase: still, law=_still(), x_end=jnp.ones(()))


def guide(name: str, params, start, goal, *, force_scale: float = 10.0, nu_max: float = 3.0, gc_damping: float = 10.0):
    """The guide of method ``name`` for ``simulate(..., guide=...)``, or None for the GDMP.

    Parameters
    ----------
    name : one of :func:`guiding` (:data:`METHODS` and the installed or registered methods with
        a guide). params : the method's fitted parameters (``gdmp_jax.primitives``; ignored for
        ``gdmp`` and ``gc``). start, goal : (3,) the task (the hole).
    force_scale : SSDMP's ``F_0`` [N]. nu_max : SSDMP's largest speed factor.
    gc_damping : gravity compensation's damping per unit mass [1/s].

    Returns
    -------
    ``LoopParams -> Guide`` (None for ``gdmp``: the loop's own default).
    """
    methods = guiding()
    if name not in methods:
        raise ValueError(f"unknown co-manipulation method {name!r}: choose one of {', '.join(methods)}")
    start, goal = jnp.asarray(start), jnp.asarray(goal)
    if name == "gc":
        return _gravity_compensation(start, gc_damping)
    settings = GuideSettings(force_scale=force_scale, nu_max=nu_max, gc_damping=gc_damping)
    return P.get(name).guide(params, Task(start=start, goal=goal), settings)
