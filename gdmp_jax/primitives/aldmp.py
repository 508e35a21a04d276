"""ALDMP, the arc-length DMP (GasPar, Nemec, Morimoto & Ude, RAS 2018), as the GDMP paper
compares against it (Sect. 4.2, eq. 22).

The demonstration is filtered, its speed ``||y'(t)||`` computed, and it is **segmented at
pauses**: samples slower than ``speed_threshold`` (default 2 % of the peak speed) are pause
samples, and motion segments shorter than ``min_segment`` (0.2 s) are dropped. Within the
segments the arc length ``lambda(t) = int ||y'|| dt`` is strictly increasing (the inversion of
eq. 22 exists); pauses add nothing. The segments are joined in order into one path
``y*(lambda)`` fitted with RBFs on the time samples (so ``||dy*/dlambda||`` is close to, but not
held at, 1), and the speed ``lambda'(t)`` is kept separately as the demonstration's
``lambda(t)``: the primitive's own clock. The transformation system is the GDMP's
(``K = A B``, ``D = A``): what differs from the GDMP is how the arc length is obtained.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax._options import Option
from gdmp_jax.basis import uniform_basis
from gdmp_jax.path import GeometricPath, fit_path
from gdmp_jax.primitives._base import Primitive
from gdmp_jax.primitives._checks import check_fields, check_n_basis
from gdmp_jax.primitives._demo import smoothed_demo
from gdmp_jax.primitives._guide import admittance_guide
from gdmp_jax.primitives.gdmp import check_path_task, path_reference, path_task, stretched_law
from gdmp_jax.sampling import SpatialSamples
from gdmp_jax.scaling import default_gains

__all__ = ["ALDMPParams", "segment", "fit_aldmp", "aldmp_primitive"]


class ALDMPParams(NamedTuple):
    """An ALDMP: the path over ``lambda``, the demonstration's ``lambda(t)`` and the TS gains.

    Attributes
    ----------
    path : GeometricPath over ``lambda`` [m]. t, lam : (n,) the demonstrated arc length over
    time (the encoded speed). segments : (k, 2) start and end times of the motion segments [s].
    alpha, beta : transformation gains (40, 10).
    """

    path: GeometricPath
    t: jax.Array
    lam: jax.Array
    segments: jax.Array
    alpha: jax.Array
    beta: jax.Array


def segment(speed, dt, threshold, min_segment):
    """Boolean mask of the motion samples and the (k, 2) index ranges of the motion segments."""
    moving = speed > threshold
    edges = np.flatnonzero(np.diff(np.concatenate([[0], moving.astype(int), [0]])))
    ranges = edges.reshape(-1, 2)
    keep = (ranges[:, 1] - ranges[:, 0]) * dt >= min_segment
    ranges = ranges[keep]
    mask = np.zeros_like(moving)
    for lo, hi in ranges:
        mask[lo:hi] = True
    return mask, ranges


def fit_aldmp(t, y, n_basis: int = 30, speed_threshold: float | None = None, min_segment: float = 0.2,
              smoothing: float = 0.05, width_scale: float = 1.5) -> ALDMPParams:
    """Segment the demonstration at pauses, integrate its arc length and fit ``y*(lambda)``.

    Parameters
    ----------
    t : (N,) times. y : (N, d) positions. n_basis : RBFs along ``lambda``.
    speed_threshold : pause speed [m/s] (default 2 % of the peak speed of the filtered demo).
    min_segment : shortest motion segment kept [s]. smoothing : Gaussian filter [s] (50 ms: the
        8-12 Hz tremor is then below 1 % of itself, so it does not count as motion).

    Raises
    ------
    ValueError
        No motion segment is left: the demonstration never moves faster than the threshold.
    """
    grid, yd, ydot, _ = smoothed_demo(t, y, smoothing)
    dt = float(grid[1] - grid[0])
    speed = np.linalg.norm(ydot, axis=-1)
    threshold = 0.02 * float(np.max(speed)) if speed_threshold is None else float(speed_threshold)
    mask, ranges = segment(speed, dt, threshold, min_segment)
    if not ranges.size or float(np.max(speed)) <= 0:
        raise ValueError(
            f"aldmp: the demonstration has no motion segment (speed above {threshold:.3g} m/s for at least "
            f"{min_segment:g} s): there is nothing to parameterise by arc length"
        )
    lam = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] * mask[1:] + speed[:-1] * mask[:-1]) * dt)])
    s, points = lam[mask], yd[mask]
    keep = np.concatenate([[True], np.diff(s) > 0])
    s, points = s[keep], points[keep]
    samples = SpatialSamples(s=jnp.asarray(s - s[0]), y=jnp.asarray(points), t=jnp.asarray(grid[mask][keep]),
                             count=jnp.asarray(len(s)), overflow=jnp.asarray(False))
    path = fit_path(samples, n_basis, make_basis=lambda s_f, n: uniform_basis(s_f, n, width_scale))
    lam_t = np.clip(lam - s[0], 0.0, float(path.s_f))
    gains = default_gains(1)
    return ALDMPParams(path=path, t=jnp.asarray(grid - grid[0]), lam=jnp.asarray(lam_t),
                       segments=jnp.asarray(grid[ranges.clip(max=len(grid) - 1)] - grid[0]),
                       alpha=gains.alpha[0], beta=gains.beta[0])


def _reference(p: ALDMPParams, phase, task):
    return path_reference(p.path, phase, task, p.alpha * p.beta, p.alpha)


def aldmp_primitive() -> Primitive:
    """The registry entry ``aldmp``; its clock replays the demonstrated ``lambda(t)``, its guide
    is the admittance (27) on ``lambda``."""

    def clock(p, task, dt, duration=None, settle: float = 0.0):
        return stretched_law(np.asarray(p.t), np.asarray(p.lam), float(np.asarray(p.t)[-1]), dt, duration, settle,
                             dtype=p.path.weights.dtype)

    return Primitive(
        name="aldmp",
        fit=fit_aldmp,
        reference=_reference,
        clock=clock,
        demonstrated=lambda p: path_task(p.path),
        check_task=lambda p, task: check_path_task(p.path, task),
        reversible=True,
        params_type=ALDMPParams,
        options=(Option("--n-basis", "n_basis", int, default=30, help="number of RBFs"),),
        check_options=check_n_basis,
        check_params=lambda params: check_fields(params, ("alpha", "beta")),
        guide=admittance_guide(_reference),
    )
