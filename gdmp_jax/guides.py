"""Guides for the co-manipulation loop (Sect. 7.3-7.4): every method that can guide a hand as a
:class:`~gdmp_jax.primitives.Guide` for the loop's ``simulate(..., guide=...)``.

=========== ============================================ =======================================
name        reference                                    phase
=========== ============================================ =======================================
gdmp        its arc-length path (the loop's default)     admittance (27) on ``s``
rdmp        the RDMP path over normalised time ``x``     admittance (27) on ``x``; its tangent
                                                         ``dy/dx`` vanishes in the pauses
aldmp       the DMP in ``lambda``, integrated along it   admittance (27) on ``lambda``
ssdmp       the classical DMP played in ``theta``        ``theta' = nu``, the speed factor
                                                         driven by the human force
dmp         the classical DMP                            its own clock (canonical system)
gc          none: gravity compensation, the hand a free  none
            mass-damper that follows the human
=========== ============================================ =======================================

Each primitive builds its own guide (:attr:`gdmp_jax.primitives.Primitive.guide`, in the
primitive's file); a method installed or registered with a guide is one more name here.
SSDMP (Nemec et al. 2018) plays its DMP in its own time ``theta' = nu`` with
``nu* = clip(1 + F_h . t_hat / F_0, 0, nu_max)``, ``t_hat`` the DMP's path tangent ``dY/dtheta``
(faded out where the DMP itself rests): pushing along the motion speeds it up, holding back stops
it, releasing resumes it, and it never runs backwards (``F_0 = 10 N``, ``nu_max = 3``, lag 50 ms).
Its reference is tracked by eq. (28) with ``F_h`` entering (compliant along and across the path).
ALDMP is the classical DMP learned in the raw arc length ``lambda``, read at the ``lambda`` of the
admittance (27), started one integration knot in (``lambda = 0`` is an equilibrium of (27):
the DMP starts from rest, ``Y_l(0) = 0``). Gravity compensation is ``y'' = F_h - b_gc y'``
(unit mass, as eq. 28 takes ``F_h``). The classical DMP is played by a stiff position controller: ``F_h`` does not enter its
transformation system (``Guide.force_gain = 0``); the human only pushes against it.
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
