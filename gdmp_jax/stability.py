"""Practical stability of the co-manipulation loop (Sect. 7.2, eq. 41; facts.md §1, §6).

The human is a spring-damper, ``G_h(s) = (B_h s + K_h) / s`` (force from velocity), the
admittance phase is ``1 / (m s + b)`` and the robot a pure delay, so the loop gain is::

    L(s) = (B_h s + K_h) e^{-t0 s} / (s (m s + b))                                  (41)

Crossover. ``|L(jw)| = 1`` means ``m^2 x^2 + (b^2 - B_h^2) x - K_h^2 = 0`` with ``x = w^2``.
The product of its roots is ``-K_h^2 / m^2 <= 0``, so there is at most one positive root:
that is every crossing there is, found in closed form (no frequency grid to miss one). With
``K_h = 0`` a crossing exists only when ``B_h > b``; without one the margins are infinite.

Margins. ``angle L0(jw) = atan2(B_h w, K_h) - 90 deg - atan2(m w, b)`` lies in (-180, 0) deg,
so without delay the phase margin ``PM0 = 180 + angle L0(w_c)`` is positive for all
``m, b > 0`` (Fig. 16a). The delay only lags: ``PM = PM0 - w_c t0`` (in degrees), and the delay
margin is ``PM0 [rad] / w_c``. All functions broadcast over arrays of parameters.

Eq. (41) takes ``y = y*(s)``. In the loop the human's force also enters the transformation
system (eq. 28, per unit mass: ``y'' = y*'' + D (y*' - y') + K (y* - y) + F_h``), so along the
path ``Y = S + F / (s^2 + D s + K)`` and the loop gain has a second, parallel path::

    L_c(s) = (B_h s + K_h) e^{-t0 s} [1 / (s (m s + b)) + 1 / (s^2 + D s + K)]

(:func:`compliant_loop_gain`; :func:`compliant_rightmost_pole` decides its stability from the
closed loop's poles). It classifies the time-domain loops where eq. (41) does not
(``docs/experiments.md``, Fig. 16).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation, programs

__all__ = ["Margins", "loop_gain", "crossover_frequency", "margins", "nyquist", "compliant_loop_gain",
           "compliant_rightmost_pole"]


class Margins(NamedTuple):
    """Stability margins of eq. (41), each broadcast to the parameters' shape.

    phase_margin : PM with the delay [deg] (inf without crossing). Not wrapped: it is
        ``PM0 - w_c t0``, which falls below -180 deg once the delay lags more than a half turn
        (the sign alone says stable or not; ``t0 <= 1 s`` and parameters <= 1e9 keep it finite).
    phase_margin_no_delay : PM0 [deg]. crossover : w_c [rad/s] (nan without crossing).
    delay_margin : largest tolerable delay [s] (inf without crossing).
    """

    phase_margin: jax.Array
    phase_margin_no_delay: jax.Array
    crossover: jax.Array
    delay_margin: jax.Array


def _check(m, b, t0, k_h, b_h):
    if _validation.is_concrete(m, b, t0, k_h, b_h):
        _validation.loop_parameters(m, b, t0, k_h, b_h)


def loop_gain(omega, m, b, t0, k_h, b_h):
    """``L(j omega)`` of eq. (41), complex, broadcast over all arguments."""
    _check(m, b, t0, k_h, b_h)
    s = 1j * jnp.asarray(omega)
    return (b_h * s + k_h) * jnp.exp(-t0 * s) / (s * (m * s + b))


def crossover_frequency(m, b, k_h, b_h):
    """The unique gain crossover ``w_c`` of eq. (41) [rad/s]; nan where ``|L| < 1`` everywhere."""
    m, b, k_h, b_h = jnp.broadcast_arrays(*(jnp.asarray(v, dtype=float) for v in (m, b, k_h, b_h)))
    p = b**2 - b_h**2
    # Positive root of m^2 x^2 + p x - K_h^2 = 0, in the cancellation-free form.
    disc = jnp.sqrt(p**2 + 4.0 * m**2 * k_h**2)
    x = jnp.where(p > 0, 2.0 * k_h**2 / jnp.where(p + disc > 0, p + disc, 1.0), (disc - p) / (2.0 * m**2))
    return jnp.where(x > 0, jnp.sqrt(jnp.maximum(x, 0.0)), jnp.nan)


def margins(m, b, t0, k_h, b_h) -> Margins:
    """Phase margin, delay margin and crossover of eq. (41) for arrays of parameters.

    Parameters
    ----------
    m : admittance mass [kg] > 0. b : admittance damping [N s/m] > 0. t0 : delay [s] >= 0.
    k_h : human stiffness [N/m] >= 0. b_h : human damping [N s/m] >= 0.
    All broadcast together.
    """
    _check(m, b, t0, k_h, b_h)
    return _margins(m, b, t0, k_h, b_h)


@programs.jit
def _margins(m, b, t0, k_h, b_h) -> Margins:
    w = crossover_frequency(m, b, k_h, b_h)
    crossed = jnp.isfinite(w)
    w_safe = jnp.where(crossed, w, 1.0)
    angle = jnp.arctan2(b_h * w_safe, k_h) - jnp.pi / 2 - jnp.arctan2(m * w_safe, b)
    pm0 = jnp.pi + angle
    pm = pm0 - w_safe * t0
    inf = jnp.inf
    return Margins(
        phase_margin=jnp.where(crossed, jnp.degrees(pm), inf),
        phase_margin_no_delay=jnp.where(crossed, jnp.degrees(pm0), inf),
        crossover=w,
        delay_margin=jnp.where(crossed, pm0 / w_safe, inf),
    )


def nyquist(m, b, t0, k_h, b_h, omega=None):
    """Nyquist curve ``L(j omega)`` of eq. (41) (Fig. 15).

    Returns
    -------
    omega : (n,) frequencies [rad/s] (default 2,000 log-spaced in [0.1, 1000]) and
    L : (..., n) complex values for the broadcast parameter shape.
    """
    omega = jnp.logspace(-1, 3, 2000) if omega is None else jnp.asarray(omega)
    params = [jnp.asarray(v, dtype=float)[..., None] for v in (m, b, t0, k_h, b_h)]
    return omega, loop_gain(omega, *params)


def compliant_loop_gain(omega, m, b, t0, k_h, b_h, stiffness=400.0, damping=40.0):
    """``L_c(j omega)``: eq. (41) with the human's force entering eq. (28) (module docstring).

    Parameters
    ----------
    omega : frequencies [rad/s]. m, b, t0, k_h, b_h : as :func:`margins`.
    stiffness, damping : K and D of the transformation system (the GDMP's defaults,
        ``alpha beta = 400`` and ``alpha = 40``). All broadcast together.
    """
    _check(m, b, t0, k_h, b_h)
    s = 1j * jnp.asarray(omega)
    return (b_h * s + k_h) * jnp.exp(-t0 * s) * (1.0 / (s * (m * s + b)) + 1.0 / (s**2 + damping * s + stiffness))


def _pade(t0: float, order: int):
    """Numerator and denominator of the ``[order/order]`` Pade approximant of ``e^{-t0 s}``
    (coefficients, highest power first)."""
    from math import factorial

    n = order
    c = np.array([factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k))
                  for k in range(n + 1)])
    k = np.arange(n + 1)
    return (c * (-t0) ** k)[::-1], (c * t0**k)[::-1]


def compliant_rightmost_pole(m, b, t0, k_h, b_h, stiffness=400.0, damping=40.0, order: int = 8) -> np.ndarray:
    """The real part [1/s] of the rightmost closed-loop pole of :func:`compliant_loop_gain`'s
    loop; positive means unstable.

    The delay is the ``[order/order]`` Pade approximant (order 8: the phase of ``e^{-j w t0}``
    within 1e-6 rad for ``w t0 <= 4``, i.e. up to 400 rad/s at 10 ms), and the poles are the
    roots of ``s (m s + b)(s^2 + D s + K) den + (B_h s + K_h) num [(s^2 + D s + K) + s (m s + b)]``.
    A host-side analysis (NumPy roots, not traced by ``jit``); broadcast over the parameters.
    """
    _validation.loop_parameters(m, b, t0, k_h, b_h)
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (m, b, t0, k_h, b_h)))
    out = np.empty(arrays[0].shape)
    for index in np.ndindex(out.shape):
        m_, b_, t0_, kh_, bh_ = (float(a[index]) for a in arrays)
        num, den = _pade(t0_, order)
        transformation, admittance = np.array([1.0, damping, stiffness]), np.array([m_, b_, 0.0])
        open_loop = np.polymul(np.polymul(admittance, transformation), den)
        feedback = np.polymul(np.polymul([bh_, kh_], num), np.polyadd(transformation, admittance))
        out[index] = np.roots(np.polyadd(open_loop, feedback)).real.max()
    return out
