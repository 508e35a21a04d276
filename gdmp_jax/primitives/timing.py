"""Timing laws: how the phase of a primitive evolves (see :class:`~gdmp_jax.primitives.TimingLaw`).

- :func:`tabulated`: a phase given as arrays on the time grid (the demonstration's ``gamma(t)``,
  a minimum-time plan, any user law; negative ``xdot`` plays a reversible primitive backwards).
- :func:`canonical`: the canonical system ``tau x' = -alpha_x x`` of the classical DMP (eq. 3).
- :func:`speed_scaled`: SSDMP, ``tau x' = -nu alpha_x x`` with a speed factor ``nu`` that
  follows a target ``nu*(inputs)`` (the human force, the tracking error, a constant); its phase
  is the canonical ``x`` or the played time ``theta = int nu dt``.
- :func:`temporal_coupling`: TCDMP (Dahlin & Karayiannidis 2021), a time-varying ``tau`` that
  keeps the speed and acceleration norms within limits.
- :func:`admittance`: eq. (27), ``m s'' + b s' = y_ref'(s)^T F_h`` with inelastic end stops.

Each is a :class:`~gdmp_jax.primitives.TimingLaw` of pure functions, so rollouts built on
them ``jit``, ``vmap`` and ``grad``.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax.primitives._base import LawInputs, PhaseState, TimingLaw, phase_state
from gdmp_jax.primitives._forcing import forcing

__all__ = ["tabulated", "canonical", "speed_scaled", "temporal_coupling", "admittance", "admittance_update"]


def tabulated(x, xdot, xddot) -> TimingLaw:
    """The phase given at every time point: arrays ``(n,)``; the state is the point index."""
    x, xdot, xddot = (jnp.asarray(v) for v in (x, xdot, xddot))
    last = x.shape[-1] - 1

    def phase(k):
        return phase_state(x[k], xdot[k], xddot[k])

    return TimingLaw(init=lambda: jnp.int32(0), step=lambda k, inputs, dt: jnp.minimum(k + 1, last), phase=phase,
                     table=phase_state(x, xdot, xddot))


def _canonical_phase(x, tau, alpha_x, tau_dot=0.0) -> PhaseState:
    """``x' = -alpha_x x / tau_eff`` and its derivative for a time-varying ``tau_eff``."""
    xdot = -alpha_x * x / tau
    xddot = -alpha_x * (xdot * tau - x * tau_dot) / tau**2
    return phase_state(x, xdot, xddot, tau, tau_dot)


def canonical(tau, alpha_x) -> TimingLaw:
    """``tau x' = -alpha_x x`` from ``x(0) = 1`` (eq. 3), stepped exactly: ``x <- x e^{-alpha_x dt / tau}``."""
    tau, alpha_x = jnp.asarray(tau), jnp.asarray(alpha_x)
    return TimingLaw(
        init=lambda: jnp.ones((), tau.dtype),
        step=lambda x, inputs, dt: x * jnp.exp(-alpha_x * dt / tau),
        phase=lambda x: _canonical_phase(x, tau, alpha_x),
    )


class SpeedState(NamedTuple):
    """SSDMP state: the played time ``theta = int nu dt``, speed factor ``nu`` and its last rate ``nu_dot``."""

    theta: jax.Array
    nu: jax.Array
    nu_dot: jax.Array


def speed_scaled(tau, alpha_x, target: Callable[[LawInputs], jax.Array] | float = 1.0, time_constant=0.05,
                 nu0=1.0, nu_min: float = 0.0, played: bool = False) -> TimingLaw:
    """SSDMP: every right-hand side of the classical DMP multiplied by ``nu`` (facts.md §4).

    ``tau z' = nu (...)``, ``tau y' = nu z``, ``tau x' = -nu alpha_x x`` is the nominal DMP played
    in ``theta = int nu dt`` (``d theta = nu dt``): ``x = exp(-alpha_x theta / tau)``. The factor
    follows ``target(inputs)`` through a first-order lag of ``time_constant`` seconds (so ``nu'``
    is defined), floored at ``max(nu_min, 1e-6)``; ``theta`` steps by the trapezoid of ``nu``, so
    it never decreases (the phase never runs backwards).

    Parameters
    ----------
    tau, alpha_x : the classical DMP's time constant [s] and canonical gain.
    target : a constant or ``LawInputs -> nu*`` (e.g. driven by the human force).
    time_constant : lag of ``nu`` [s], > 0. nu0 : initial ``nu``. nu_min : lower bound (>= 0).
    played : the phase is ``(theta, nu, nu')`` (for a reference tabulated over ``theta``,
        :func:`gdmp_jax.primitives.classical.played_reference`) instead of the canonical
        ``(x, x', x'', tau / nu, tau_eff')`` of the classical form (``tau_eff = tau / nu``).
    """
    tau, alpha_x = jnp.asarray(tau), jnp.asarray(alpha_x)
    goal = target if callable(target) else (lambda inputs: jnp.asarray(target, tau.dtype))
    floor = max(float(nu_min), 1e-6)

    def step(state, inputs, dt):
        gain = -jnp.expm1(-dt / time_constant)
        nu = jnp.maximum(state.nu + gain * (goal(inputs) - state.nu), floor)
        return SpeedState(theta=state.theta + dt * 0.5 * (state.nu + nu), nu=nu, nu_dot=(nu - state.nu) / dt)

    def phase(state):
        if played:
            return phase_state(state.theta, state.nu, state.nu_dot)
        x = jnp.exp(-alpha_x * state.theta / tau)
        return _canonical_phase(x, tau / state.nu, alpha_x, tau_dot=-tau * state.nu_dot / state.nu**2)

    one = jnp.ones((), tau.dtype)
    return TimingLaw(init=lambda: SpeedState(theta=0 * one, nu=one * nu0, nu_dot=0 * one), step=step, phase=phase)


class CouplingState(NamedTuple):
    """TCDMP state: canonical ``x``, time constant ``tau`` and its last rate ``tau_dot``."""

    x: jax.Array
    tau: jax.Array
    tau_dot: jax.Array


def _norm_interval(z, h, tau, a_max):
    """``tau'`` with ``||h - tau' z|| <= a_max tau^2``: the roots of a quadratic in ``tau'``."""
    zz, hz, hh = z @ z, h @ z, h @ h
    rhs = (a_max * tau**2) ** 2
    disc = hz**2 - zz * (hh - rhs)
    safe = zz > 1e-18
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    lo = jnp.where(safe, (hz - root) / jnp.where(safe, zz, 1.0), -jnp.inf)
    hi = jnp.where(safe, (hz + root) / jnp.where(safe, zz, 1.0), jnp.inf)
    feasible = disc >= 0
    # Without a feasible tau', the one closest to feasibility: the minimiser h.z / z.z.
    centre = jnp.where(safe, hz / jnp.where(safe, zz, 1.0), 0.0)
    return jnp.where(feasible, lo, centre), jnp.where(feasible, hi, centre)


def temporal_coupling(params, task, tau_nominal, v_max=jnp.inf, a_max=jnp.inf, gamma_nominal=1.0, gamma_a=0.5,
                      epsilon=1e-3) -> TimingLaw:
    """TCDMP (Dahlin & Karayiannidis, RA-L 2021) on a classical DMP: ``tau`` varies in time.

    With ``z = tau y'`` and ``h = a (b (g - y) - z) + f(x)``, ``y'' = (h - tau' z) / tau^2``
    (facts.md §4). The nominal law is ``tau' = gamma_nom (tau_nom - tau) + tau sigma`` with
    ``sigma = gamma_a sum a_n^2 / max(1 - a_n^2, gamma_a eps)`` and ``a_n = ||h|| / (tau^2 a_max)``;
    ``tau'`` is then saturated to the interval where ``||y''|| <= a_max`` (a quadratic in
    ``tau'``) and, once ``||y'|| >= v_max``, to ``tau' >= z.h / ||z||^2`` (the speed may not
    grow). This project applies the limits to the norms ``||y'||`` and ``||y''||``, as the
    task-space limits (25) do; the authors state them per axis, which is the same construction
    with one interval per axis.

    Parameters
    ----------
    params : DMPParams (:mod:`gdmp_jax.primitives.classical`). task : Task.
    tau_nominal : the wanted duration scale [s] (``tau`` starts there).
    v_max, a_max : speed [m/s] and acceleration [m/s^2] limits (inf: not limited).
    gamma_nominal, gamma_a, epsilon : the law's gains (the authors' 1, 0.5, 1e-3).
    """
    tau_nominal = jnp.asarray(tau_nominal, task.start.dtype)
    alpha, beta = params.alpha, params.beta
    # An infinite limit is left out of the law (statically: no inf * 0 in its gradient).
    limit_a = not (np.ndim(a_max) == 0 and np.isinf(a_max))
    limit_v = not (np.ndim(v_max) == 0 and np.isinf(v_max))

    def step(state, inputs: LawInputs, dt):
        tau = state.tau
        z = tau * inputs.ydot
        h = alpha * (beta * (task.goal - inputs.y) - z) + forcing(params, state.x, task)
        rate = gamma_nominal * (tau_nominal - tau)
        lo, hi = -jnp.inf, jnp.inf
        if limit_a:
            a_n2 = (h @ h) / (tau**2 * a_max) ** 2
            rate = rate + tau * gamma_a * a_n2 / jnp.maximum(1.0 - a_n2, gamma_a * epsilon)
            lo, hi = _norm_interval(z, h, tau, a_max)
        if limit_v:
            at_speed = jnp.linalg.norm(inputs.ydot) >= v_max
            zz = z @ z
            speed_floor = jnp.where(at_speed & (zz > 1e-18), (z @ h) / jnp.where(zz > 1e-18, zz, 1.0), -jnp.inf)
            lo = jnp.maximum(lo, speed_floor)
        rate = jnp.clip(rate, lo, jnp.maximum(lo, hi))
        new_tau = tau + dt * rate
        x = state.x * jnp.exp(-params.alpha_x * dt * 0.5 * (1.0 / tau + 1.0 / new_tau))
        return CouplingState(x=x, tau=new_tau, tau_dot=rate)

    zero = jnp.zeros((), tau_nominal.dtype)
    return TimingLaw(
        init=lambda: CouplingState(x=zero + 1.0, tau=tau_nominal, tau_dot=zero),
        step=step,
        phase=lambda state: _canonical_phase(state.x, state.tau, params.alpha_x, tau_dot=state.tau_dot),
    )


class AdmittanceState(NamedTuple):
    """Admittance phase (eq. 27): ``s``, ``s'`` and the ``s''`` of the last step."""

    s: jax.Array
    sdot: jax.Array
    sddot: jax.Array


def admittance_update(s, sdot, f_r, m, b, s_f, dt):
    """One semi-implicit Euler step of eq. (27), ``m s'' + b s' = F_r``, with inelastic end stops.

    At ``s = 0`` or ``s = s_f`` an outward ``s''`` is set to 0; after the step ``s`` is clamped
    to ``[0, s_f]`` and the outward part of ``s'`` removed (kinetic energy only leaves).

    Returns
    -------
    (s, sdot) after the step and the ``sddot`` used over it.
    """
    sddot = (f_r - b * sdot) / m
    blocked = ((s >= s_f) & (sddot > 0) & (sdot >= 0)) | ((s <= 0) & (sddot < 0) & (sdot <= 0))
    sddot = jnp.where(blocked, 0.0, sddot)
    new_sdot = sdot + dt * sddot
    new_s = s + dt * new_sdot
    hit_end, hit_start = new_s > s_f, new_s < 0
    new_sdot = jnp.where(hit_end, jnp.minimum(new_sdot, 0.0), jnp.where(hit_start, jnp.maximum(new_sdot, 0.0), new_sdot))
    return jnp.clip(new_s, 0.0, s_f), new_sdot, sddot


def admittance(m, b, s_f, s0=0.0) -> TimingLaw:
    """Eq. (27) as a timing law: ``F_r = reference.tangent^T force`` from the step's inputs.

    Parameters
    ----------
    m : admittance mass [kg] (> 0). b : damping [N s/m] (> 0). s_f : end of the phase.
    s0 : initial phase (at rest).
    """
    s_f = jnp.asarray(s_f)
    zero = jnp.zeros((), s_f.dtype)

    def step(state, inputs: LawInputs, dt):
        f_r = inputs.reference.tangent @ inputs.force
        s, sdot, sddot = admittance_update(state.s, state.sdot, f_r, m, b, s_f, dt)
        return AdmittanceState(s=s, sdot=sdot, sddot=sddot)

    return TimingLaw(
        init=lambda: AdmittanceState(s=zero + s0, sdot=zero, sddot=zero),
        step=step,
        phase=lambda state: phase_state(state.s, state.sdot, state.sddot),
    )
