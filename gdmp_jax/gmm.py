"""Gaussian mixture models by expectation maximisation, and Gaussian mixture regression (GMR).

A GMM of ``K`` components over points ``x = (x_in, x_out)`` of dimension ``D`` has priors
``pi_k``, means ``mu_k`` and full covariances ``Sigma_k``. EM (Dempster, Laird & Rubin 1977)
alternates the responsibilities ``r_pk = pi_k N(x_p; mu_k, Sigma_k) / sum_j pi_j N(x_p; mu_j,
Sigma_j)`` (E-step) and the weighted moments (M-step)::

    n_k = sum_p r_pk,  pi_k = n_k / sum_j n_j,  mu_k = sum_p r_pk x_p / n_k,
    Sigma_k = sum_p r_pk (x_p - mu_k)(x_p - mu_k)^T / n_k + reg I.

GMR conditions the mixture on ``x_in`` (here the normalised arc length sigma of
:mod:`gdmp_jax.skills`): with ``h_k(x_in) ∝ pi_k N(x_in; mu_k^i, Sigma_k^ii)``,
``m_k = mu_k^o + Sigma_k^oi (Sigma_k^ii)^-1 (x_in - mu_k^i)`` and
``S_k = Sigma_k^oo - Sigma_k^oi (Sigma_k^ii)^-1 Sigma_k^io``, the prediction is the moment-matched
Gaussian ``mean = sum_k h_k m_k``, ``cov = sum_k h_k (S_k + m_k m_k^T) - mean mean^T``.

Padding: every point carries a weight ``mask`` (0 for padding), so one ``jit``/``vmap`` call fits
a batch of skills with different numbers of points, each padded to the same length. A tiny
``10 eps`` is added to every ``n_k`` (as the ``gmr`` package does) so that an empty component
gives a finite mean instead of 0/0.

The skill of the follow-up paper (:func:`fit_skill_gmm`, :func:`gmr_path`) is this GMM over the
points ``(sigma, y)`` of demonstrations aligned by :func:`gdmp_jax.skills.fit_demonstrations`,
its GMR mean fitted on the same basis in sigma as the weight Gaussian of :mod:`gdmp_jax.skills`.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import programs
from gdmp_jax._batch import over_leading
from gdmp_jax.basis import RBFBasis
from gdmp_jax.path import GeometricPath, fit_path
from gdmp_jax.sampling import SpatialSamples, valid_mask
from gdmp_jax.skills import DemoFits, path_from_weights

__all__ = ["GMM", "binned_responsibilities", "m_step", "responsibilities", "fit_gmm", "gmr", "fit_skill_gmm",
           "gmr_path"]


class GMM(NamedTuple):
    """A Gaussian mixture: ``priors (..., K)``, ``means (..., K, D)``, ``covariances (..., K, D, D)``."""

    priors: jax.Array
    means: jax.Array
    covariances: jax.Array


def _log_normal(x, mean, covariance):
    """``log N(x; mean, covariance)`` for ``x (P, D)`` against every component ``(K, D)``: ``(P, K)``."""
    chol = jnp.linalg.cholesky(covariance)  # (K, D, D)
    d = x.shape[-1]
    # L^-1 applied by broadcasting over the P points, not a triangular solve with P right-hand
    # sides or a batched matmul, which XLA's CPU backend runs 20-1000x slower for small D.
    inv_chol = jax.scipy.linalg.solve_triangular(chol, jnp.broadcast_to(jnp.eye(d, dtype=chol.dtype), chol.shape),
                                                 lower=True)
    diff = x[None, :, :] - mean[:, None, :]  # (K, P, D)
    z = jnp.sum(inv_chol[:, None, :, :] * diff[:, :, None, :], axis=-1)  # (K, P, D)
    log_det = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)  # (K,)
    return (-0.5 * (d * np.log(2.0 * np.pi) + log_det[:, None] + jnp.sum(z * z, axis=-1))).T


def responsibilities(gmm: GMM, x, mask) -> jax.Array:
    """E-step: ``r (P, K)`` of points ``x (P, D)``, zero where ``mask (P,)`` is 0."""
    log_p = jnp.log(gmm.priors) + _log_normal(x, gmm.means, gmm.covariances)
    r = jax.nn.softmax(log_p, axis=-1)
    return r * mask[:, None].astype(x.dtype)


def m_step(x, r, reg_covar: float = 0.0) -> GMM:
    """M-step: the weighted moments of ``x (P, D)`` under responsibilities ``r (P, K)``."""
    n = jnp.sum(r, axis=0) + 10.0 * jnp.finfo(x.dtype).eps  # (K,)
    weights = r / n  # (P, K)
    means = weights.T @ x  # (K, D)
    # sum_p w_pk (x_p - mu_k)(x_p - mu_k)^T from second moments about the points' centre c, one
    # matmul (the (K, P, D) differences run 10x slower on XLA's CPU backend): with x_c = x - c,
    # S_k = sum_p w_pk x_c x_c^T, m_k = sum_p w_pk x_c and a_k = mu_k - c, it is
    # S_k - m_k a_k^T - a_k m_k^T + (sum_p w_pk) a_k a_k^T (float64: the cancellation is ~eps |a_k|^2).
    centre = jnp.sum(r, axis=1) @ x / (jnp.sum(r) + 10.0 * jnp.finfo(x.dtype).eps)  # (D,)
    xc = x - centre
    m = weights.T @ xc  # (K, D)
    a = means - centre
    cross = m[:, :, None] * a[:, None, :]
    cov = (jnp.einsum("pk,pi,pj->kij", weights, xc, xc) - cross - jnp.swapaxes(cross, -1, -2)
           + jnp.sum(weights, axis=0)[:, None, None] * a[:, :, None] * a[:, None, :])
    cov = cov + reg_covar * jnp.eye(x.shape[-1], dtype=x.dtype)
    return GMM(priors=n / jnp.sum(n), means=means, covariances=cov)


def binned_responsibilities(x, mask, n_components: int) -> jax.Array:
    """Hard responsibilities ``(P, K)``: ``K`` equal bins of the first column over its valid range.

    The usual start of EM for GMR over a phase (Calinon's time-based initialisation): component
    ``k`` begins with the points whose ``x_in`` lies in the ``k``-th of ``K`` equal intervals;
    :func:`m_step` of them gives the initial mixture.
    """
    first = x[:, 0]
    valid = mask > 0
    lo = jnp.min(jnp.where(valid, first, jnp.inf))
    hi = jnp.max(jnp.where(valid, first, -jnp.inf))
    span = jnp.where(hi > lo, hi - lo, 1.0)
    k = jnp.clip(jnp.floor((first - lo) / span * n_components), 0, n_components - 1).astype(jnp.int32)
    return jax.nn.one_hot(k, n_components, dtype=x.dtype) * valid[:, None]


def _fit_single(x, mask, init: GMM | None, n_components: int, n_iter: int, reg_covar: float) -> GMM:
    if init is None:
        init = m_step(x, binned_responsibilities(x, mask, n_components), reg_covar)

    def step(gmm, _):
        return m_step(x, responsibilities(gmm, x, mask), reg_covar), None

    gmm, _ = jax.lax.scan(step, init, None, length=n_iter)
    return gmm


@functools.partial(programs.jit, static_argnames=("n_components", "n_iter", "reg_covar"))
def _fit_batch(x, mask, init, n_components: int, n_iter: int, reg_covar: float) -> GMM:
    fit = over_leading(lambda x_, m_, i_: _fit_single(x_, m_, i_, n_components, n_iter, reg_covar), mask.ndim - 1)
    return fit(x, mask, init)


def fit_gmm(x, mask, n_components: int, *, n_iter: int = 100, reg_covar: float = 1e-8, init: GMM | None = None) -> GMM:
    """Fit a GMM with full covariances by ``n_iter`` EM iterations (E-step then M-step).

    Parameters
    ----------
    x : (..., P, D) points, padded. mask : (..., P) weight of each point (1 valid, 0 padding).
    n_components : K >= 1.
    n_iter : EM iterations (fixed, no early stop, so it jits and vmaps).
    reg_covar : added to the diagonal of every covariance in the M-step (keeps them invertible).
    init : the mixture to start from, fields with the same leading dimensions; default the
        :func:`binned_responsibilities` of the first column.

    Returns
    -------
    GMM with leading dimensions as ``mask``.
    """
    if int(n_components) != n_components or n_components < 1:
        raise ValueError(f"n_components must be an integer >= 1, got {n_components}")
    if int(n_iter) != n_iter or n_iter < 0:
        raise ValueError(f"n_iter must be an integer >= 0, got {n_iter}")
    if not reg_covar >= 0:
        raise ValueError(f"reg_covar must be >= 0, got {reg_covar}")
    x = jnp.asarray(x)
    mask = jnp.asarray(mask, x.dtype)
    if x.ndim < 2 or mask.shape != x.shape[:-1]:
        raise ValueError(f"x must have shape (..., P, D) and mask (..., P), got {x.shape} and {mask.shape}")
    return _fit_batch(x, mask, init, int(n_components), int(n_iter), float(reg_covar))


@functools.partial(programs.jit, static_argnames="n_in")
def gmr(gmm: GMM, x_in, n_in: int = 1) -> tuple[jax.Array, jax.Array]:
    """Gaussian mixture regression: the moment-matched Gaussian of ``x_out`` given ``x_in``.

    Parameters
    ----------
    gmm : GMM of one skill (``jax.vmap`` over a batch). x_in : (M,) or (M, n_in) inputs.
    n_in : the number of leading input dimensions.

    Returns
    -------
    mean : (M, D - n_in). cov : (M, D - n_in, D - n_in).
    """
    x_in = jnp.asarray(x_in, gmm.means.dtype).reshape(-1, n_in)
    mu_i, mu_o = gmm.means[:, :n_in], gmm.means[:, n_in:]
    s_ii = gmm.covariances[:, :n_in, :n_in]
    s_oi = gmm.covariances[:, n_in:, :n_in]
    s_oo = gmm.covariances[:, n_in:, n_in:]
    gain = jnp.swapaxes(jnp.linalg.solve(s_ii, jnp.swapaxes(s_oi, -1, -2)), -1, -2)  # (K, o, i)
    h = jax.nn.softmax(jnp.log(gmm.priors) + _log_normal(x_in, mu_i, s_ii), axis=-1)  # (M, K)
    m = mu_o[None] + jnp.einsum("koi,mki->mko", gain, x_in[:, None, :] - mu_i[None])  # (M, K, o)
    s = s_oo - gain @ jnp.swapaxes(s_oi, -1, -2)  # (K, o, o)
    mean = jnp.einsum("mk,mko->mo", h, m)
    second = jnp.einsum("mk,koq->moq", h, s) + jnp.einsum("mk,mko,mkq->moq", h, m, m)
    return mean, second - mean[:, :, None] * mean[:, None, :]


def fit_skill_gmm(fits: DemoFits, n_components: int, *, n_iter: int = 100, reg_covar: float = 1e-8,
                  init: GMM | None = None) -> GMM:
    """The follow-up's skill: a GMM over the points ``(sigma, y)`` of all N demonstrations (padding masked).

    Its GMR in sigma (:func:`gmr`) gives the mean path and its covariance; :func:`gmr_path` makes
    the mean a GeometricPath.

    Fields of ``fits`` ``(..., N, capacity, ...)``: the leading dimensions are skills, each fitted
    in the same batched EM (:func:`gdmp_jax.gmm.fit_gmm`, arguments as there).
    """
    x = jnp.concatenate([fits.sigma[..., None], fits.samples.y], axis=-1)
    mask = valid_mask(fits.samples)
    lead = x.shape[:-3]
    return fit_gmm(x.reshape(*lead, -1, x.shape[-1]), mask.reshape(*lead, -1), n_components, n_iter=n_iter,
                   reg_covar=reg_covar, init=init)


@functools.partial(programs.jit, static_argnames="n_points")
def gmr_path(gmm: GMM, basis: RBFBasis, n_points: int = 200) -> tuple[GeometricPath, jax.Array]:
    """The GMR mean as an arc-length GeometricPath, and its weights.

    The GMR mean (:func:`gdmp_jax.gmm.gmr`) at ``n_points`` equally spaced ``sigma`` is fitted on
    ``basis`` (in sigma) by eq. (10)-(11) (its ends are the GMR mean at 0 and 1), then made an
    arc-length path by :func:`path_from_weights`. Returns ``(path, weights (n_basis, d))``.
    """
    sigma = jnp.linspace(0.0, 1.0, int(n_points), dtype=gmm.means.dtype)
    mean, _ = gmr(gmm, sigma)
    grid = SpatialSamples(s=sigma, y=mean, t=sigma, count=jnp.int32(n_points), overflow=jnp.bool_(False))
    n_basis = basis.centres.shape[-1]
    fitted = fit_path(grid, n_basis, make_basis=lambda s_f, n: basis)
    return path_from_weights(fitted.weights, basis), fitted.weights
