"""The geometric path ``y*(s) = sum_i w_i phi_i(s)`` (eq. 10-12).

The weights minimise the squared deviation from the spatial samples (eq. 11) subject to the
two equalities ``y*(0) = y_Delta,0`` and ``y*(s_f) = y_Delta,M`` (solved through the KKT
system). Padding entries of :class:`~gdmp_jax.sampling.SpatialSamples` carry zero weight, so
the fit jits and vmaps over a batch of demonstrations with equal capacity. Float64 is the
intended precision for fits; float32 inputs are accepted and fitted in float32.
"""

from __future__ import annotations

import functools

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation, programs
from gdmp_jax._batch import over_leading
from gdmp_jax.basis import RBFBasis, authors_basis, basis_functions, gaussian_derivatives, quotient_derivatives
from gdmp_jax.sampling import SpatialSamples, valid_mask

__all__ = ["GeometricPath", "FitQuality", "fit_path", "evaluate", "curve", "fit_quality"]


class GeometricPath(NamedTuple):
    """A fitted arc-length path.

    Attributes
    ----------
    weights : (..., n_basis, d) RBF weights ``w`` of eq. (10).
    basis : RBFBasis with fields ``(..., n_basis)``.
    s_f : (...,) path length ``s_f = M delta``.
    start : (..., d) ``y*(0) = y_r(0)``, the demonstrated start.
    goal : (..., d) ``y*(s_f) = g_r``, the demonstrated goal.
    """

    weights: jax.Array
    basis: RBFBasis
    s_f: jax.Array
    start: jax.Array
    goal: jax.Array


class FitQuality(NamedTuple):
    """Deviation of the fitted path from its spatial samples.

    Attributes
    ----------
    rms : (..., d) per-axis RMS deviation [m].
    max : (...,) largest Euclidean deviation [m].
    speed_min, speed_max : (...,) range of ``||y*'(s)||`` over the samples (1 for an exact
        arc-length parameterisation, eq. 21).
    """

    rms: jax.Array
    max: jax.Array
    speed_min: jax.Array
    speed_max: jax.Array


def _fit_single(s, y, mask, count, n_basis, make_basis):
    last = count - 1
    s_f = s[last]
    basis = make_basis(s_f, n_basis)
    (phi,) = basis_functions(basis, s)
    # [[2 phi^T W phi, 2 phi^T W y]] in one product over the samples, each row contiguous ((n + d, K)
    # rows: 2.6x faster batched on the CPU than phi.T @ (w * phi) and phi.T @ (w * y))
    rows = jnp.concatenate([phi, y], axis=-1).T
    products = 2.0 * jax.lax.dot_general(rows * mask.astype(y.dtype), rows, (((1,), (1,)), ((), ())))
    gram, rhs = products[:n_basis, :n_basis], products[:n_basis, n_basis:]
    (phi_ends,) = basis_functions(basis, jnp.stack([s[0], s_f]))
    ends = jnp.stack([y[0], y[last]])
    n = n_basis
    kkt = jnp.zeros((n + 2, n + 2), dtype=y.dtype)
    kkt = kkt.at[:n, :n].set(gram).at[:n, n:].set(phi_ends.T).at[n:, :n].set(phi_ends)
    solution = jnp.linalg.solve(kkt, jnp.concatenate([rhs, ends], axis=0))
    return GeometricPath(weights=solution[:n], basis=basis, s_f=s_f, start=y[0], goal=y[last])


def fit_path(samples: SpatialSamples, n_basis: int = 22, make_basis=authors_basis) -> GeometricPath:
    """Fit ``y*(s)`` to spatial samples by endpoint-constrained least squares (eq. 10-11).

    Parameters
    ----------
    samples : SpatialSamples with fields ``(..., capacity[, d])`` (any increasing ``s``: the
        RDMP fits the same way over normalised time).
    n_basis : number of normalised Gaussian RBFs, N >= 2 (the authors use 22).
    make_basis : ``(s_f, n_basis) -> RBFBasis``; default the authors' centres and widths.

    Returns
    -------
    GeometricPath with leading batch dimensions as ``samples``.
    """
    _validation.of_type("samples", samples, SpatialSamples)
    if isinstance(n_basis, (str, bytes)) or not isinstance(n_basis, (int, np.integer, float)) \
            or int(n_basis) != n_basis or n_basis < 2:
        raise ValueError(f"n_basis must be an integer >= 2, got {n_basis!r}")
    if _validation.is_concrete(samples):
        for field in ("s", "y"):  # the padding too: the masked sums take 0 * NaN = NaN
            if not np.all(np.isfinite(np.asarray(getattr(samples, field), dtype=float))):
                raise ValueError(f"samples.{field} must be finite (a NaN in the demonstration or the padding?)")
        counts = np.asarray(samples.count)
        if np.any(counts < 2):
            raise ValueError(f"samples must hold at least 2 valid entries, got count {counts.min()}")
        if n_basis > counts.min():
            raise ValueError(f"n_basis ({n_basis}) must not exceed the number of samples ({counts.min()}): "
                             f"with more weights than samples the least squares (eq. 11) is underdetermined")
    return _fit(samples, int(n_basis), make_basis, jnp.ndim(samples.count))


@functools.partial(programs.jit, static_argnames=("n_basis", "make_basis", "n_batch"))
def _fit(samples: SpatialSamples, n_basis: int, make_basis, n_batch: int) -> GeometricPath:
    """:func:`fit_path` after its checks, as one compiled program."""
    fit = over_leading(lambda s, y, m, c: _fit_single(s, y, m, c, n_basis, make_basis), n_batch)
    return fit(samples.s, samples.y, valid_mask(samples), samples.count)


@functools.partial(programs.jit, static_argnames="order")
def _closed_form(path: GeometricPath, s, order: int):
    """``y* = (psi @ w) / (psi @ 1)`` and its derivatives by the quotient rule on ``d + 1`` sums.

    The same values as :func:`~gdmp_jax.basis.basis_functions` combined with the weights, but
    the quotient rule runs on the (..., d) sums instead of the (..., n_basis) basis.
    """
    psis = gaussian_derivatives(path.basis, s, order)
    weights = jnp.concatenate([path.weights, jnp.ones_like(path.weights[:, :1])], axis=-1)
    sums = [p @ weights for p in psis]
    return quotient_derivatives([x[..., :-1] for x in sums], [x[..., -1:] for x in sums])


def evaluate(path: GeometricPath, s, order: int = 2, method: str = "closed_form") -> tuple[jax.Array, ...]:
    """Evaluate ``y*(s)`` and its derivatives in ``s`` (eq. 10, 12).

    Parameters
    ----------
    path : GeometricPath of one demonstration (``jax.vmap`` over a batch of paths).
    s : (...) arc-length values (not clamped; clamp with :func:`gdmp_jax.phase.clamp_phase`).
    order : highest derivative, 0 to 3.
    method : ``"closed_form"`` (the derivatives of :mod:`gdmp_jax.basis`) or ``"autodiff"``
        (nested forward-mode ``jax.jvp`` through the basis); both agree to rounding.

    Returns
    -------
    tuple ``(y*, y*', y*'', y*''')[: order + 1]``, each of shape ``(..., d)``.
    """
    _validation.of_type("path", path, GeometricPath)
    if s is None or isinstance(s, (str, bytes)):
        raise TypeError(f"s must be a number or an array of arc lengths, got {s!r}")
    if method == "closed_form":
        return _closed_form(path, s, order)
    if method == "autodiff":
        if not 0 <= order <= 3:
            raise ValueError(f"order must be 0, 1, 2 or 3, got {order}")

        def value(x):
            (phi,) = basis_functions(path.basis, x)
            return phi @ path.weights

        derivs = [value]
        for _ in range(order):
            prev = derivs[-1]
            derivs.append(lambda x, f=prev: jax.jvp(f, (x,), (jnp.ones_like(x),))[1])
        s = jnp.asarray(s)
        flat = s.reshape(-1)
        outs = [jax.vmap(f)(flat) for f in derivs]
        return tuple(o.reshape(s.shape + o.shape[-1:]) for o in outs)
    raise ValueError(f"method must be 'closed_form' or 'autodiff', got {method!r}")


def curve(path: GeometricPath, points: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """``(s, y*(s))``, (points,) and (points, d): the path at ``points`` equally spaced phases in
    [0, s_f], on the host (what a figure draws)."""
    grid = np.linspace(0.0, float(path.s_f), points)
    return grid, np.asarray(evaluate(path, grid, order=0)[0])


def fit_quality(path: GeometricPath, samples: SpatialSamples) -> FitQuality:
    """RMS and maximum deviation of ``y*`` from the samples, and the range of ``||y*'||``.

    Both arguments carry the same leading batch dimensions.
    """
    return _fit_quality(path, samples, jnp.ndim(samples.count))


@functools.partial(programs.jit, static_argnames="n_batch")
def _fit_quality(path: GeometricPath, samples: SpatialSamples, n_batch: int) -> FitQuality:
    def single(path_, s, y, mask):
        value, slope = evaluate(path_, s, order=1)
        err = jnp.where(mask[:, None], value - y, 0.0)
        n = jnp.sum(mask)
        speed = jnp.linalg.norm(slope, axis=-1)
        return FitQuality(
            rms=jnp.sqrt(jnp.sum(err**2, axis=0) / n),
            max=jnp.max(jnp.linalg.norm(err, axis=-1)),
            speed_min=jnp.min(jnp.where(mask, speed, jnp.inf)),
            speed_max=jnp.max(jnp.where(mask, speed, -jnp.inf)),
        )

    return over_leading(single, n_batch)(path, samples.s, samples.y, valid_mask(samples))
