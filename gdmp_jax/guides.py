"""Guides for the co-manipulation loop (Sect. 7.3-7.4): every method of the comparison as a
:class:`~gdmp_jax.hri.Guide` for :func:`gdmp_jax.hri.simulate`.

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
from gdmp_jax.primitives._guide import Guide
from gdmp_jax.primitives._base import Reference, Task, TimingLaw, phase_state
from gdmp_jax.primitives.timing import admittance, canonical, speed_scaled

__all__ = ["METHODS", "guide"]

#: The methods of the comparison, in the order of the paper's tables.
METHODS = ("gdmp", "rdmp", "ssdmp", "aldmp", "dmp", "gc")


def _still() -> TimingLaw:
    """A phase that never moves (gravity compensation has none)."""
    return TimingLaw(init=lambda: jnp.zeros(()), step=lambda state, inputs, dt: state, phase=lambda state: phase_state(state))


def guide(name: str, params, start, goal, *, force_scale: float = 10.0, nu_max: float = 3.0, gc_damping: float = 10.0):
    """The guide of method ``name`` for ``simulate(..., guide=...)``, or None for the GDMP.

    Parameters
    ----------
    name : one of :data:`METHODS`. params : the method's fitted parameters (``gdmp_jax.primitives``;
        ignored for ``gdmp`` and ``gc``). start, goal : (3,) the task (the hole).
    force_scale : SSDMP's ``F_0`` [N]. nu_max : SSDMP's largest speed factor.
    gc_damping : gravity compensation's damping per unit mass [1/s].

    Returns
    -------
    ``LoopParams -> Guide`` (None for ``gdmp``: the loop's own default).
    """
    if name not in METHODS:
        raise ValueError(f"unknown co-manipulation method {name!r}: choose one of {', '.join(METHODS)}")
    if name == "gdmp":
        return None
    start, goal = jnp.asarray(start), jnp.asarray(goal)
    if name == "gc":
        zero = jnp.zeros_like(start)
        still = Reference(y=start, ydot=zero, yddot=zero, stiffness=zero, damping=zero + gc_damping, tangent=zero)
        return lambda loop: Guide(reference=lambda phase: still, law=_still(), x_end=jnp.ones(()))
    primitive = P.get(name)
    task = Task(start=start, goal=goal)
    reference = lambda phase: primitive.reference(params, phase, task)  # noqa: E731
    if name in ("rdmp", "aldmp"):
        x_end = params.path.s_f
        return lambda loop: Guide(reference=reference, law=admittance(loop.admittance.m, loop.admittance.b, x_end),
                                  x_end=x_end)
    if name == "dmp":
        return lambda loop: Guide(reference=reference, law=canonical(params.tau, params.alpha_x), x_end=jnp.ones(()),
                                  initial=start, force_gain=0.0)

    def pushed(inputs):
        speed = jnp.linalg.norm(inputs.ydot)
        direction = inputs.ydot / jnp.maximum(speed, 1e-9)
        along = jnp.where(speed > 1e-6, inputs.force @ direction, 0.0)
        return jnp.clip(1.0 + along / force_scale, 0.0, nu_max)

    return lambda loop: Guide(reference=reference, law=speed_scaled(params.tau, params.alpha_x, target=pushed),
                              x_end=jnp.ones(()), initial=start, force_gain=0.0)

