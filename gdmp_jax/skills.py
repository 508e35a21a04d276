"""Many demonstrations, one skill: alignment in the normalised arc length, a Gaussian over the
path's weights, via-points.

Alignment (Braglia, Tebaldi, Lazzaretti & Biagiotti 2025): every demonstration ``i`` is spatially
sampled with the same ``Delta`` (Alg. 1), ``s_ik = k Delta`` up to its length ``s_f,i``; the
normalised arc length ``sigma = s / s_f,i`` in [0, 1] aligns them whatever their speeds and
pauses, which produce no samples (time alignment, ``t / T_i``, does not).

Padding
-------
Demonstrations of different raw lengths are stacked by :func:`pad_demonstrations`, each held at
its last sample up to the longest (a pause at the end, the time going on with its last step): a
pause gives no spatial samples, so the batch samples exactly as each demonstration alone. The
spatial samples are padded as in :mod:`gdmp_jax.sampling` (capacity and ``count``); the fit gives
padding zero weight.

The weight Gaussian
-------------------
Each demonstration is fitted by eq. (10)-(11) over ``s = sigma s_bar`` (``s_bar`` the mean
length), so all share the basis ``authors_basis(s_bar)`` and the path is ``y(sigma) = Phi(sigma) W``
over a basis in sigma. With ``w = vec(W)`` (row-major, ``n_basis d``) and ``H(sigma) =
phi(sigma)^T ⊗ I_d``, ``y(sigma) = H(sigma) w``. From the N fitted ``w_i`` (as ProMPs, Paraschos
et al. 2013)::

    mu_w = mean_i w_i,   Sigma_w = 1/(N-1) sum_i (w_i - mu_w)(w_i - mu_w)^T + lambda I,
    y(sigma) ~ N(H mu_w, H Sigma_w H^T).

The endpoint constraints of eq. (11) are linear in ``w`` (``H(0) w_i = y_i(0)``, ``H(1) w_i =
g_i``): the distribution carries the spread of the starts and goals, and the start and goal of
any path made from weights are ``H(0) w`` and ``H(1) w`` (:func:`path_from_weights`).

Conditioning on via-points ``y(sigma_j) = x_j`` (``H`` the stacked ``H(sigma_j)``, ``x`` stacked)::

    mu' = mu + Sigma H^T (H Sigma H^T)^-1 (x - H mu),   Sigma' = Sigma - Sigma H^T (H Sigma H^T)^-1 H Sigma.

A path from weights is an arc-length :class:`~gdmp_jax.path.GeometricPath`: ``y*(s) =
Phi(s / l) W`` on ``[0, l]`` with ``l = int_0^1 ||Phi'(sigma) W|| dsigma`` its own length.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation, programs
from gdmp_jax._batch import over_leading
from gdmp_jax.basis import RBFBasis, basis_functions
from gdmp_jax.path import GeometricPath, fit_path
from gdmp_jax.sampling import SpatialSamples, _sampling, capacity_for

__all__ = ["DemoFits", "WeightGaussian", "pad_demonstrations", "fit_demonstrations", "aligned_mean",
           "weight_gaussian", "path_moments", "condition", "sample_weights", "arc_length", "path_from_weights",
           "REGULARISATION", "SINGULAR_RCOND"]

#: Default ``lambda`` [m^2] added to the weight covariance (a standard deviation of 0.1 mm).
REGULARISATION = 1e-8
#: A conditioning whose ``H Sigma H^T`` has a smaller reciprocal condition number is refused.
SINGULAR_RCOND = 1e-12


class DemoFits(NamedTuple):
    """N demonstrations aligned in sigma and fitted on one basis.

    Attributes
    ----------
    samples : SpatialSamples with fields ``(..., N, capacity[, d])`` (``s`` in metres).
    sigma : (..., N, capacity) normalised arc length ``s / s_f,i`` (padding: 1).
    weights : (..., N, n_basis, d) RBF weights of ``y_i(sigma)``.
    basis : RBFBasis ``(..., n_basis)`` in sigma (centres / s_bar, widths / s_bar^2).
    lengths : (..., N) ``s_f,i`` [m].
    """

    samples: SpatialSamples
    sigma: jax.Array
    weights: jax.Array
    basis: RBFBasis
    lengths: jax.Array


class WeightGaussian(NamedTuple):
    """A Gaussian over the weights ``W (n_basis, d)`` of ``y(sigma) = Phi(sigma) W``.

    Attributes
    ----------
    mean : (n_basis, d). covariance : (n_basis d, n_basis d) over ``vec(W)`` (row-major).
    basis : RBFBasis ``(n_basis,)`` in sigma. count : int, the number of demonstrations.
    regularisation : ``lambda`` [m^2] on the diagonal of the covariance.
    Leading batch dimensions (skills) on every field, ``count`` and ``regularisation`` included.
    """

    mean: jax.Array
    covariance: jax.Array
    basis: RBFBasis
    count: jax.Array
    regularisation: jax.Array


def pad_demonstrations(demos, names=None, length: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stack demonstrations ``[(t_i (N_i,), y_i (N_i, d)), ...]`` by holding each one's last sample.

    Parameters
    ----------
    demos : sequence of ``(t, y)`` pairs, at least one. names : labels for the errors (default
        ``demonstration 1, 2, ...``). length : pad to this many samples (default the longest;
        a common length stacks several skills into ``(S, N, L, d)``).

    Returns
    -------
    t : (N, L) times, ``L = max(length, max N_i)``; padding continues with each demonstration's last step.
    y : (N, L, d) samples; padding repeats the last one.

    Raises
    ------
    ValueError
        No demonstrations, shapes that disagree, or different dimensions ``d`` (named).
    """
    demos = list(demos)
    if not demos:
        raise ValueError("demos must hold at least one demonstration")
    names = _names(names, len(demos))
    arrays = []
    for name, (t, y) in zip(names, demos):
        t = _validation.as_finite(f"{name}: t", t, ndim=1)
        y = _validation.as_finite(f"{name}: y", y, ndim=2)
        if y.shape[0] != t.shape[0] or t.shape[0] < 2:
            raise ValueError(f"{name}: t and y must hold the same number (>= 2) of samples, got {t.shape}, {y.shape}")
        arrays.append((t, y))
    dims = [y.shape[1] for _, y in arrays]
    other = next((i for i, d in enumerate(dims) if d != dims[0]), None)
    if other is not None:
        raise ValueError(f"the demonstrations have different dimensions: {names[0]} has {dims[0]} columns, "
                         f"{names[other]} has {dims[other]}")
    length = max([t.shape[0] for t, _ in arrays] + [0 if length is None else int(length)])
    t_out = np.empty((len(arrays), length))
    y_out = np.empty((len(arrays), length, dims[0]))
    for i, (t, y) in enumerate(arrays):
        n = t.shape[0]
        t_out[i, :n], y_out[i, :n] = t, y
        t_out[i, n:] = t[-1] + (t[-1] - t[-2]) * np.arange(1, length - n + 1)
        y_out[i, n:] = y[-1]
    return t_out, y_out


def _names(names, n: int) -> list[str]:
    """``names``, or ``demonstration 1, ..., n``."""
    return [f"demonstration {i + 1}" for i in range(n)] if names is None else list(names)


def _fit_aligned(samples: SpatialSamples, n_basis: int):
    """``(sigma, weights, basis, lengths)`` of a batch of spatial samples ``(N, capacity)``."""
    lengths = jnp.take_along_axis(samples.s, samples.count[:, None] - 1, axis=-1)[:, 0]
    sigma = samples.s / lengths[:, None]
    s_bar = jnp.mean(lengths)
    paths = fit_path(samples._replace(s=sigma * s_bar), n_basis)
    basis = RBFBasis(centres=paths.basis.centres[0] / s_bar, widths=paths.basis.widths[0] / s_bar**2)
    return sigma, paths.weights, basis, lengths


@functools.partial(programs.jit, static_argnames="n_basis")
def _fit_samples(samples: SpatialSamples, n_basis: int) -> DemoFits:
    """The fit in sigma of spatial samples ``(..., N, capacity)``: a program of its own, as XLA:CPU
    runs the sampling and this fit as one program at half their speed as two (21.9 ms against 11.8
    ms for LASA's 210 demonstrations)."""
    fit = over_leading(lambda s: _fit_aligned(s, n_basis), jnp.ndim(samples.count) - 1)
    return DemoFits(samples, *fit(samples))


@functools.partial(programs.jit, static_argnames="p")
def _summary(t, y, p: int):
    """Per demonstration of ``t (..., L)``, ``y (..., L, d)``: finite, times strictly increasing, and
    the length of the polyline of the ``p`` position columns (one program: 0.3 ms for LASA's 210
    demonstrations, against 3 ms for the same reductions in NumPy)."""
    finite = jnp.all(jnp.isfinite(t), axis=-1) & jnp.all(jnp.isfinite(y), axis=(-2, -1))
    increasing = jnp.all(jnp.diff(t, axis=-1) > 0, axis=-1)
    steps = jnp.diff(y[..., :p], axis=-2)
    return finite, increasing, jnp.sum(jnp.sqrt(jnp.sum(steps * steps, axis=-1)), axis=-1)


def _as_float(t, y) -> tuple[jax.Array, jax.Array]:
    """``t`` and ``y`` as JAX arrays of ``y``'s floating dtype (or the default float)."""
    y = jnp.asarray(y)
    y = y if jnp.issubdtype(y.dtype, jnp.floating) else y.astype(float)
    return jnp.asarray(t, y.dtype), y


def _check_inputs(t, y, delta, names) -> tuple[jax.Array, jax.Array, np.ndarray]:
    """Checks of stacked demonstrations (each named): finite, times increasing, positions moving;
    ``t`` and ``y`` as float arrays on the device and the lengths ``(...)`` of the position polylines."""
    for name, value, ndim in (("t", t, 2), ("y", y, 3)):
        if _validation.not_a_number(value) or np.ndim(value) < ndim:
            _validation.as_finite(name, value, min_ndim=ndim)  # raises, naming the argument
    t, y = _as_float(t, y)
    if y.shape[:-1] != t.shape:
        raise ValueError(f"y must have shape (..., N, L, d) matching t of shape {t.shape}, got {y.shape}")
    _validation.positive("delta", delta)
    finite, increasing, lengths = (np.asarray(x).reshape(-1) for x in _summary(t, y, min(y.shape[-1], 3)))
    if not np.all(finite):
        for name, value in (("t", t), ("y", y)):
            _validation.as_finite(name, value)  # the first non-finite value, by index
    bad = np.flatnonzero(~increasing | (lengths == 0))
    if bad.size:
        k = bad[0]
        name = _names(names, lengths.shape[0])[k]
        raise ValueError(f"{name}: t must be strictly increasing" if not increasing[k] else
                         f"{name} has no motion: every position sample is identical")
    return t, y, lengths.reshape(y.shape[:-2])


def _check_fits(fits: DemoFits, n_basis: int, names) -> None:
    """Host-side checks of the spatial samples: capacity enough, at least ``max(2, n_basis)`` each."""
    count = np.asarray(fits.samples.count).reshape(-1)
    if np.any(np.asarray(fits.samples.overflow)):
        raise ValueError("capacity is too small for these demonstrations and delta")
    for name, c in zip(_names(names, count.shape[0]), count):
        if c < max(2, n_basis):
            raise ValueError(f"{name} gives {c} spatial samples, fewer than n_basis = {n_basis} (and 2): "
                             f"choose a smaller delta or fewer RBFs")


def fit_demonstrations(t, y, delta, *, n_basis: int = 22, capacity: int | None = None, append_last: bool = False,
                       names=None) -> DemoFits:
    """Spatially sample N padded demonstrations and fit each in sigma, in one jitted, batched call.

    Parameters
    ----------
    t : (..., N, L) times, y : (..., N, L, d) samples (:func:`pad_demonstrations`); leading
        dimensions are skills. delta : Delta [m] (one for all).
    n_basis : RBFs (the authors' 22). capacity : spatial samples per demonstration (default
        :func:`~gdmp_jax.sampling.default_capacity`; required under ``jit``).
    append_last : as in :func:`~gdmp_jax.sampling.spatial_sampling`. names : labels for errors.

    Returns
    -------
    DemoFits. It composes with ``jax.jit`` and ``jax.vmap`` (the checks then skipped).

    Raises
    ------
    ValueError
        (concrete inputs) non-finite or mismatched arrays, ``delta <= 0``, a demonstration whose
        times do not increase, without motion, or with fewer than ``max(2, n_basis)`` spatial samples.
    """
    concrete = _validation.is_concrete(t, y, delta)
    if concrete:
        t, y, lengths = _check_inputs(t, y, delta, names)
        if capacity is None:
            capacity = capacity_for(lengths, delta, append_last)
    elif capacity is None:
        raise ValueError("capacity must be given when fit_demonstrations is traced (jit/vmap/grad)")
    else:
        t, y = _as_float(t, y)
    delta = jnp.broadcast_to(jnp.asarray(delta, y.dtype), y.shape[:-2])
    # The sampling's program, not spatial_sampling: the checks above are these (by name), and
    # spatial_sampling's own would double the host time of the call (4 ms of 17 on LASA).
    samples = _sampling(t, y, delta, None, int(capacity), min(y.shape[-1], 3), False, bool(append_last), concrete)
    fits = _fit_samples(samples, int(n_basis))
    if concrete:
        _check_fits(fits, int(n_basis), names)
    return fits


@programs.jit
def aligned_mean(fits: DemoFits, sigma) -> tuple[jax.Array, jax.Array]:
    """The demonstrations' mean time and position at ``sigma``, each linear between samples.

    Returns
    -------
    t : (M,) ``mean_i (t_i(sigma) - t_i(0))``, the mean timing law (increasing). y : (M, d).
    """
    def one(sig, t, y):
        y_i = jax.vmap(lambda column: jnp.interp(sigma, sig, column), in_axes=-1, out_axes=-1)(y)
        return jnp.interp(sigma, sig, t) - t[0], y_i

    t_i, y_i = jax.vmap(one)(fits.sigma, fits.samples.t, fits.samples.y)
    return jnp.mean(t_i, axis=0), jnp.mean(y_i, axis=0)


def weight_gaussian(weights, basis: RBFBasis, regularisation: float = REGULARISATION) -> WeightGaussian:
    """The Gaussian of N weight matrices ``(..., N, n_basis, d)``: mean, ``1/(N-1)`` covariance + ``lambda I``.

    With N = 1 the sample covariance is taken as 0 (only ``lambda I`` remains).
    """
    _validation.positive("regularisation", regularisation)
    return _gaussian(jnp.asarray(weights), basis, regularisation)


@programs.jit
def _gaussian(weights, basis: RBFBasis, regularisation) -> WeightGaussian:
    n = weights.shape[-3]
    flat = weights.reshape(*weights.shape[:-2], -1)
    mean = jnp.mean(flat, axis=-2)
    diff = flat - mean[..., None, :]
    cov = jnp.einsum("...ni,...nj->...ij", diff, diff) / max(n - 1, 1)
    cov = cov + regularisation * jnp.eye(flat.shape[-1], dtype=flat.dtype)
    lead = weights.shape[:-3]
    return WeightGaussian(mean=mean.reshape(lead + weights.shape[-2:]), covariance=cov, basis=basis,
                          count=jnp.full(lead, n, jnp.int32), regularisation=jnp.full(lead, regularisation, cov.dtype))


def _observation(basis: RBFBasis, sigma, d: int):
    """``H (M d, n_basis d)``: ``y(sigma_j) = H_j vec(W)`` stacked over ``sigma (M,)``."""
    (phi,) = basis_functions(basis, jnp.atleast_1d(sigma))
    eye = jnp.eye(d, dtype=phi.dtype)
    return jnp.einsum("mn,ij->minj", phi, eye).reshape(phi.shape[0] * d, phi.shape[1] * d)


@programs.jit
def path_moments(dist: WeightGaussian, sigma) -> tuple[jax.Array, jax.Array]:
    """Mean ``(M, d)`` and covariance ``(M, d, d)`` of ``y(sigma)`` for ``sigma (M,)``."""
    (phi,) = basis_functions(dist.basis, jnp.atleast_1d(sigma))
    n, d = dist.mean.shape
    cov = dist.covariance.reshape(n, d, n, d)
    return phi @ dist.mean, jnp.einsum("ma,aibj,mb->mij", phi, cov, phi)


def _check_via(sigma, x, d: int) -> tuple[np.ndarray, np.ndarray]:
    """Host-side checks of via-points; duplicates (same sigma and x) are merged."""
    sigma = _validation.as_finite("sigma", sigma, ndim=1)
    x = _validation.as_finite("x", x, ndim=2)
    if x.shape != (sigma.shape[0], d) or sigma.shape[0] == 0:
        raise ValueError(f"x must have shape ({sigma.shape[0]}, {d}) for {sigma.shape[0]} via-points, got {x.shape}")
    outside = (sigma < 0) | (sigma > 1)
    if np.any(outside):
        raise ValueError(f"a via-point's S = {sigma[outside][0]:g} lies outside [0, 1] (a fraction of the arc length)")
    kept = {}
    for s_j, x_j in zip(sigma, x):
        if s_j in kept and not np.array_equal(kept[s_j], x_j):
            raise ValueError(f"two via-points at S = {s_j:g} with different positions {kept[s_j].tolist()} and "
                             f"{x_j.tolist()}")
        kept.setdefault(s_j, x_j)
    return np.array(list(kept)), np.array(list(kept.values()))


def _check_singular(dist: WeightGaussian, sigma: np.ndarray) -> None:
    """``ValueError`` when ``H Sigma H^T`` of the via-points at ``sigma`` is numerically singular."""
    n, d = dist.mean.shape
    h = np.asarray(_observation(dist.basis, sigma, d))
    eig = np.linalg.eigvalsh(h @ np.asarray(dist.covariance) @ h.T)
    rcond = eig[0] / eig[-1]
    if rcond < SINGULAR_RCOND:
        gaps = np.diff(np.sort(sigma))
        closest = f", the closest two {gaps.min():.3g} apart in S" if gaps.size else ""
        raise ValueError(f"the via-points leave the covariance H Sigma H^T singular (reciprocal condition "
                         f"{rcond:.2g} < {SINGULAR_RCOND:g}): {len(sigma)} via-points for {n} RBFs per axis{closest}; "
                         f"use fewer or farther apart")


def condition(dist: WeightGaussian, sigma, x) -> WeightGaussian:
    """Condition the weight Gaussian on ``y(sigma_j) = x_j`` (ProMP conditioning, module docstring).

    Parameters
    ----------
    dist : WeightGaussian of one skill. sigma : (m,) via-point positions in [0, 1] (0 the start,
        1 the goal). x : (m, d) the positions the path must pass [m].

    Returns
    -------
    The conditioned WeightGaussian (its covariance is singular in the conditioned directions:
    zero variance at the via-points).

    Raises
    ------
    ValueError
        ``sigma`` outside [0, 1], two via-points at one ``sigma`` with different ``x``, shapes
        that disagree, or an ``H Sigma H^T`` whose reciprocal condition is below
        :data:`SINGULAR_RCOND` (too many via-points, or too close), or positions so far out that the
        conditioned path is not finite; checked for concrete inputs
        (under ``jit`` none is, and duplicates are not merged). Needs float64.
    """
    _validation.require_float64("condition")
    concrete = _validation.is_concrete(dist, sigma, x)
    if concrete:
        sigma, x = _check_via(sigma, x, dist.mean.shape[-1])
        _check_singular(dist, sigma)
    out = _condition(dist, jnp.asarray(sigma, dist.mean.dtype), jnp.asarray(x, dist.mean.dtype))
    if concrete and not np.all(np.isfinite(np.asarray(out.mean))):
        raise ValueError(f"x: via-points this far out (max |x| = {np.max(np.abs(x)):g} m) give a non-finite path: "
                         f"give positions in metres")
    return out


@programs.jit
def _condition(dist: WeightGaussian, sigma, x) -> WeightGaussian:
    n, d = dist.mean.shape
    h = _observation(dist.basis, sigma, d)
    sh = dist.covariance @ h.T
    gram = h @ sh
    chol = jax.scipy.linalg.cho_factor(gram)
    mu = dist.mean.reshape(-1)
    mean = mu + sh @ jax.scipy.linalg.cho_solve(chol, x.reshape(-1) - h @ mu)
    cov = dist.covariance - sh @ jax.scipy.linalg.cho_solve(chol, sh.T)
    return dist._replace(mean=mean.reshape(n, d), covariance=0.5 * (cov + cov.T))


def sample_weights(dist: WeightGaussian, key, n: int) -> jax.Array:
    """``n`` weight matrices ``(n, n_basis, d)`` drawn from ``dist`` (a PSD, possibly singular, covariance).

    The square root is ``V sqrt(max(Lambda, 0))`` of the eigendecomposition, so the draws keep the
    zero variance of a conditioned distribution at its via-points.
    """
    return _sample(dist, key, int(n))


@functools.partial(programs.jit, static_argnames="n")
def _sample(dist: WeightGaussian, key, n: int) -> jax.Array:
    eig, vec = jnp.linalg.eigh(dist.covariance)
    root = vec * jnp.sqrt(jnp.maximum(eig, 0.0))
    z = jax.random.normal(key, (n, eig.shape[-1]), dist.covariance.dtype)
    return (dist.mean.reshape(-1) + z @ root.T).reshape(n, *dist.mean.shape)


@functools.cache
def _gauss_legendre(n: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1] for :func:`arc_length` (computed once, when first
    used: not at import)."""
    nodes, weights = np.polynomial.legendre.leggauss(n)
    return 0.5 * (nodes + 1.0), 0.5 * weights


@programs.jit
def arc_length(weights, basis: RBFBasis) -> jax.Array:
    """``l = int_0^1 ||Phi'(sigma) W|| dsigma`` of weights ``(..., n_basis, d)`` (256-point Gauss-Legendre)."""
    nodes, quad = _gauss_legendre()
    _, dphi = basis_functions(basis, jnp.asarray(nodes, jnp.asarray(weights).dtype), order=1)
    speed = jnp.linalg.norm(jnp.einsum("mn,...nd->...md", dphi, weights), axis=-1)
    return speed @ jnp.asarray(quad, speed.dtype)


@programs.jit
def path_from_weights(weights, basis: RBFBasis) -> GeometricPath:
    """The arc-length GeometricPath ``y*(s) = Phi(s / l) W`` on ``[0, l]`` of weights ``(n_basis, d)``."""
    weights = jnp.asarray(weights)
    length = arc_length(weights, basis)
    (ends,) = basis_functions(basis, jnp.asarray([0.0, 1.0], weights.dtype))
    start, goal = ends @ weights
    scaled = RBFBasis(centres=basis.centres * length, widths=basis.widths * length**2)
    return GeometricPath(weights=weights, basis=scaled, s_f=length, start=start, goal=goal)
