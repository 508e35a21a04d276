"""Normalised Gaussian radial basis functions in the arc length ``s`` (eq. 6, 10).

``psi_i(s) = exp(-(s - c_i)^2 / (2 h_i))`` and ``phi_i = psi_i / sum_j psi_j``.
The defaults are the authors' (facts.md §2): ``c = linspace(-1/(N-3), s_f + 1/(N-3), N)``,
``h_i = 0.5 (1.3 (c_{i+1} - c_i))^2`` with the last width equal to the previous one.

Derivatives up to third order are in closed form: with ``u_i = -(s - c_i)/h_i``,
``psi' = u psi``, ``psi'' = (u^2 - 1/h) psi``, ``psi''' = (u^3 - 3u/h) psi``, and the quotient
``phi = psi / S`` follows from Leibniz' rule on ``phi S = psi``. The exponents are shifted by
their maximum before ``exp`` so that the normalised basis never divides 0 by 0, even far
outside ``[0, s_f]``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["RBFBasis", "authors_basis", "uniform_basis", "basis_functions", "gaussian_derivatives", "quotient_derivatives"]


class RBFBasis(NamedTuple):
    """Centres ``c`` and widths ``h`` (variances) of ``n_basis`` Gaussians, shape ``(..., n_basis)``."""

    centres: jax.Array
    widths: jax.Array


def authors_basis(s_f, n_basis: int = 22) -> RBFBasis:
    """The authors' centres and widths for a path of length ``s_f`` (facts.md §2).

    Parameters
    ----------
    s_f : scalar or (...,) path length [m].
    n_basis : number of basis functions N >= 2 (the authors use 22). For N <= 3 the margin
        ``1/(N-3)`` is undefined; the centres then span ``[0, s_f]`` exactly.
    """
    s_f = jnp.asarray(s_f)
    margin = 1.0 / (n_basis - 3) if n_basis > 3 else 0.0
    unit = jnp.linspace(0.0, 1.0, n_basis, dtype=s_f.dtype if jnp.issubdtype(s_f.dtype, jnp.floating) else None)
    centres = -margin + unit * (s_f[..., None] + 2.0 * margin)
    gaps = jnp.diff(centres, axis=-1)
    widths = 0.5 * (1.3 * gaps) ** 2
    widths = jnp.concatenate([widths, widths[..., -1:]], axis=-1)
    return RBFBasis(centres=centres, widths=widths)


def uniform_basis(s_f, n_basis: int = 30, width_scale: float = 1.5) -> RBFBasis:
    """Centres ``linspace(0, s_f, N)`` and variances ``h = 0.5 (width_scale gap)^2``.

    The kernels of the reversible DMP (Sidiropoulos & Doulgeri 2021, facts.md §4: 30 kernels,
    width scale 1.5), written in the variance form of this module as the authors' basis is.
    """
    s_f = jnp.asarray(s_f)
    unit = jnp.linspace(0.0, 1.0, n_basis, dtype=s_f.dtype if jnp.issubdtype(s_f.dtype, jnp.floating) else None)
    centres = unit * s_f[..., None]
    gap = s_f[..., None] / (n_basis - 1)
    return RBFBasis(centres=centres, widths=jnp.broadcast_to(0.5 * (width_scale * gap) ** 2, centres.shape))


def gaussian_derivatives(basis: RBFBasis, s, order: int = 0) -> tuple[jax.Array, ...]:
    """The unnormalised Gaussians ``psi`` and their derivatives in ``s``, all scaled alike.

    Every ``psi_i`` is divided by the same factor ``exp(max_j exponent_j)`` at each ``s``, which
    cancels in any quotient by ``sum_j psi_j`` (:func:`quotient_derivatives`).

    Returns
    -------
    tuple of ``order + 1`` arrays of shape ``(..., n_basis)``: ``psi`` and its first ``order``
    derivatives.
    """
    if not 0 <= order <= 3:
        raise ValueError(f"order must be 0, 1, 2 or 3, got {order}")
    s = jnp.asarray(s)[..., None]
    c, h = basis.centres, basis.widths
    exponent = -((s - c) ** 2) / (2.0 * h)
    psi = jnp.exp(exponent - jnp.max(exponent, axis=-1, keepdims=True))
    u = -(s - c) / h
    inv_h = 1.0 / h
    return tuple([psi, u * psi, (u * u - inv_h) * psi, (u**3 - 3.0 * u * inv_h) * psi][: order + 1])


def quotient_derivatives(numerators, denominators) -> tuple[jax.Array, ...]:
    """Derivatives of ``f = a / b`` from those of ``a`` and ``b`` (Leibniz' rule on ``f b = a``).

    ``f^(k) = (a^(k) - sum_{j<k} binom(k, j) f^(j) b^(k-j)) / b``.

    Parameters
    ----------
    numerators : sequence of arrays, ``a`` and its derivatives.
    denominators : sequence of the same length, ``b`` and its derivatives, broadcastable
        against the numerators.
    """
    b = denominators
    out = []
    for k, a_k in enumerate(numerators):
        rest = sum(math.comb(k, j) * out[j] * b[k - j] for j in range(k))
        out.append((a_k - rest) / b[0])
    return tuple(out)


def basis_functions(basis: RBFBasis, s, order: int = 0) -> tuple[jax.Array, ...]:
    """Normalised basis and its derivatives in ``s``.

    Parameters
    ----------
    basis : RBFBasis with fields of shape ``(n_basis,)`` (vmap for batches).
    s : (...) arc-length values.
    order : highest derivative, 0 to 3.

    Returns
    -------
    tuple of ``order + 1`` arrays of shape ``(..., n_basis)``: ``phi, phi', phi'', phi'''``.
    """
    psis = gaussian_derivatives(basis, s, order)
    return quotient_derivatives(psis, [jnp.sum(p, axis=-1, keepdims=True) for p in psis])
