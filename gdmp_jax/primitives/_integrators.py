"""Integrators of the transformation system (31) over one step of :func:`~gdmp_jax.primitives.rollout`.

An :class:`Integrator` advances ``(y, y')`` by ``dt`` given the reference at the step's start
and the phase at its start and end (the timing law has already stepped). The strings ``"rk4"``
and ``"euler"`` name :data:`RK4` and :data:`SemiImplicitEuler` (:func:`integrator`).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax

__all__ = ["Integrator", "RK4", "SemiImplicitEuler", "INTEGRATORS", "integrator"]


class Integrator(NamedTuple):
    """One step of the transformation system (31).

    Attributes
    ----------
    name : e.g. ``"rk4"``.
    step : ``(reference, accel, y, ydot, ph0, ph1, ref0, f0, f1, dt) -> (y, ydot, ref1)``, with
        ``reference : PhaseState -> Reference``, ``accel(ref, y, ydot, f) -> y''``, ``ph0, ph1``
        the phases at the step's ends, ``ref0`` the reference at ``ph0``, ``f0, f1`` the external
        force at the step's ends; ``ref1`` the reference at ``ph1`` (None when not kept).
    keeps_reference : ``step`` returns ``ref1``, carried to the next step as its ``ref0`` (else
        ``ref0`` is evaluated afresh at each step).
    """

    name: str
    step: Callable
    keeps_reference: bool


def _midpoint(a, b):
    return jax.tree.map(lambda u, v: 0.5 * (u + v), a, b)


def _rk4_step(reference, accel, y, ydot, ph0, ph1, ref0, f0, f1, dt):
    """Classical Runge-Kutta with the phase at the step's start, end and their mean at the half
    step (exact for a phase linear over the step, O(dt^2) otherwise); the force likewise."""
    refm, ref1 = reference(_midpoint(ph0, ph1)), reference(ph1)
    fm = 0.5 * (f0 + f1)
    k1v, k1a = ydot, accel(ref0, y, ydot, f0)
    k2v, k2a = ydot + 0.5 * dt * k1a, accel(refm, y + 0.5 * dt * k1v, ydot + 0.5 * dt * k1a, fm)
    k3v, k3a = ydot + 0.5 * dt * k2a, accel(refm, y + 0.5 * dt * k2v, ydot + 0.5 * dt * k2a, fm)
    k4v, k4a = ydot + dt * k3a, accel(ref1, y + dt * k3v, ydot + dt * k3a, f1)
    new_y = y + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    new_ydot = ydot + dt / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a)
    return new_y, new_ydot, ref1


def _euler_step(reference, accel, y, ydot, ph0, ph1, ref0, f0, f1, dt):
    """Semi-implicit Euler: velocity first, then position, with the phase at the step's start."""
    new_ydot = ydot + dt * accel(ref0, y, ydot, f0)
    return y + dt * new_ydot, new_ydot, None


#: Classical Runge-Kutta (fourth order).
RK4 = Integrator(name="rk4", step=_rk4_step, keeps_reference=True)
#: Semi-implicit (symplectic) Euler (first order).
SemiImplicitEuler = Integrator(name="euler", step=_euler_step, keeps_reference=False)
#: The integrators by name (the ``method`` strings).
INTEGRATORS = {"rk4": RK4, "euler": SemiImplicitEuler}


def integrator(method: Integrator | str) -> Integrator:
    """``method`` itself, or the integrator it names; ``ValueError`` otherwise."""
    if isinstance(method, Integrator):
        return method
    if isinstance(method, str) and method in INTEGRATORS:
        return INTEGRATORS[method]
    raise ValueError(f"method must be 'rk4' or 'euler' (or an Integrator), got {method!r}")
