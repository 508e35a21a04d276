"""Symmetric positive definite band-plus-arrow systems in O(n): the Newton steps of :mod:`~gdmp_jax.min_time.jerk`.

The matrix is ``[[H, a], [a^T, c]]`` with ``H`` (n, n) of bandwidth 3 (``H[i, j] = 0`` for
``|i - j| > 3``), a dense last column ``a`` (n,) and a corner ``c``. ``H`` is cut into 4 x 4
blocks, which makes it block tridiagonal (bandwidth 3 < 4), and factored by a block Cholesky
recursion (a ``lax.scan`` over n / 4 blocks, each block's factor and triangular solves written
out elementwise, so that it fuses and ``vmap``s); the last variable follows from the Schur
complement ``c - a^T H^-1 a``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["ArrowFactor", "factor", "solve"]

BLOCK = 4  # block size: bandwidth 3 makes the blocked matrix block tridiagonal


class ArrowFactor(NamedTuple):
    """The factored band-plus-arrow matrix.

    Attributes
    ----------
    C : (nb, 4, 4) lower Cholesky factors of the blocks' Schur complements.
    B : (nb, 4, 4) the factor's sub-diagonal blocks (``B_0 = 0``).
    arrow : (n,) ``H^-1 a``. schur : () ``c - a^T H^-1 a``.
    """

    C: jax.Array
    B: jax.Array
    arrow: jax.Array
    schur: jax.Array


def _cholesky(S):
    """Lower Cholesky factor of the SPD (..., 4, 4) ``S``, written out (pivots floored at 1e-300)."""
    L = [[jnp.zeros_like(S[..., 0, 0]) for _ in range(BLOCK)] for _ in range(BLOCK)]
    for j in range(BLOCK):
        pivot = S[..., j, j] - sum(L[j][k] ** 2 for k in range(j))
        L[j][j] = jnp.sqrt(jnp.maximum(pivot, 1e-300))
        for i in range(j + 1, BLOCK):
            L[i][j] = (S[..., i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    return jnp.stack([jnp.stack(row, -1) for row in L], -2)


def _forward(L, r):
    """``L^-1 r`` for lower-triangular (..., 4, 4) ``L`` and (..., 4, m) ``r``."""
    y = []
    for i in range(BLOCK):
        y.append((r[..., i, :] - sum(L[..., i, k, None] * y[k] for k in range(i))) / L[..., i, i, None])
    return jnp.stack(y, -2)


def _backward(L, r):
    """``L^-T r`` for lower-triangular (..., 4, 4) ``L`` and (..., 4, m) ``r``."""
    x = [None] * BLOCK
    for i in reversed(range(BLOCK)):
        x[i] = (r[..., i, :] - sum(L[..., k, i, None] * x[k] for k in range(i + 1, BLOCK))) / L[..., i, i, None]
    return jnp.stack(x, -2)


def _blocks(band):
    """(nb, 4, 4) diagonal and sub-diagonal blocks of the band ``band[i, d] = H[i, i - d]`` (n, 4),
    padded with identity rows to a multiple of 4."""
    n = band.shape[0]
    nb = -(-n // BLOCK)
    pad = nb * BLOCK - n
    band = jnp.concatenate([band, jnp.tile(jnp.asarray([1.0, 0, 0, 0], band.dtype), (pad, 1))])
    rows = band.reshape(nb, BLOCK, BLOCK)  # rows[j, a, d] = H[4j + a, 4j + a - d]
    zero = jnp.zeros_like(rows[:, 0, 0])
    diag = [[rows[:, a, a - b] if b <= a else rows[:, b, b - a] for b in range(BLOCK)] for a in range(BLOCK)]
    sub = [[rows[:, a, a + BLOCK - b] if a + BLOCK - b < BLOCK else zero for b in range(BLOCK)] for a in range(BLOCK)]
    stack = lambda m: jnp.stack([jnp.stack(row, -1) for row in m], -2)  # noqa: E731
    lower = stack(sub).at[0].set(0.0)  # H[4j + a, 4(j - 1) + b]; block 0 has none
    return stack(diag), lower, pad


def _solve_band(C, B, rhs, unroll: int):
    """``H^-1 rhs`` from the block factors, ``rhs`` (nb, 4, m): a forward and a backward scan."""

    def forward(y_prev, inputs):
        C_j, B_j, r_j = inputs
        y = _forward(C_j, r_j - B_j @ y_prev)
        return y, y

    _, y = jax.lax.scan(forward, jnp.zeros_like(rhs[0]), (C, B, rhs), unroll=unroll)
    B_next = jnp.concatenate([B[1:], jnp.zeros_like(B[:1])])

    def backward(x_next, inputs):
        C_j, B_n, y_j = inputs
        x = _backward(C_j, y_j - jnp.swapaxes(B_n, -1, -2) @ x_next)
        return x, x

    _, x = jax.lax.scan(backward, jnp.zeros_like(rhs[0]), (C, B_next, y), reverse=True, unroll=unroll)
    return x


def factor(band, arrow, corner, unroll: int = 1) -> ArrowFactor:
    """Factor ``[[H, a], [a^T, c]]``: ``band`` (n, 4) with ``band[i, d] = H[i, i - d]`` (entries
    left of the matrix ignored), ``arrow`` (n,) = ``a``, ``corner`` () = ``c``."""
    D, L, pad = _blocks(band)

    def step(C_prev, inputs):
        D_j, L_j = inputs
        B_j = jnp.swapaxes(_forward(C_prev, jnp.swapaxes(L_j, -1, -2)), -1, -2)  # L_j C_prev^-T
        C_j = _cholesky(D_j - B_j @ jnp.swapaxes(B_j, -1, -2))
        return C_j, (C_j, B_j)

    _, (C, B) = jax.lax.scan(step, jnp.eye(BLOCK, dtype=band.dtype), (D, L), unroll=unroll)
    padded = jnp.concatenate([arrow, jnp.zeros(pad, arrow.dtype)]).reshape(-1, BLOCK, 1)
    x = _solve_band(C, B, padded, unroll).reshape(-1)[: arrow.shape[0]]
    return ArrowFactor(C=C, B=B, arrow=x, schur=corner - arrow @ x)


def solve(fac: ArrowFactor, rhs, rhs_last, unroll: int = 1):
    """``(x, x_last)`` solving ``[[H, a], [a^T, c]] [x; x_last] = [rhs; rhs_last]``, ``rhs`` (n,)."""
    n = rhs.shape[0]
    pad = fac.C.shape[0] * BLOCK - n
    padded = jnp.concatenate([rhs, jnp.zeros(pad, rhs.dtype)]).reshape(-1, BLOCK, 1)
    x = _solve_band(fac.C, fac.B, padded, unroll).reshape(-1)[:n]
    last = (rhs_last - jnp.vdot(fac.arrow, rhs)) / fac.schur
    return x - fac.arrow * last, last
