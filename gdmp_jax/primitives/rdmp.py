"""The reversible DMP (Sidiropoulos & Doulgeri, ICRA 2021) and DMP*_p (Sidiropoulos,
Papageorgiou & Doulgeri, Autonomous Robots 2023), which shares its reference.

RDMP: the phase is normalised time ``x in [0, 1]`` of the demonstration, ``x' = 1 / tau`` (a
negative ``x'`` plays it backwards). ``y_s = K_s (W phi(x) - y0_d) + y0`` with
``K_s = diag((g - y0) / (g_d - y0_d))``, ``y_s' = K_s W phi'(x) x'``,
``y_s'' = K_s W (phi'' x'^2 + phi' x'')``, and ``y'' = y_s'' + D (y_s' - y') + K (y_s - y)``
with ``K = 100``, ``D = 30``; 30 kernels of width scale 1.5 (facts.md §4). ``W phi(x)`` is a
:class:`~gdmp_jax.path.GeometricPath` over ``x`` fitted with the endpoint constraints, so the
reference is that of the GDMP with ``s`` replaced by ``x`` (which is what the GDMP paper
starts from): the demonstration's pauses stay in it, where ``dy/dx`` vanishes.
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

__all__ = ["RDMPParams", "fit_rdmp", "time_samples", "rdmp_primitive"]

#: Scalar parameters that a model file must hold > 0.
POSITIVE_FIELDS = ("stiffness", "damping", "duration")


class RDMPParams(NamedTuple):
    """A reversible DMP: the path over ``x in [0, 1]``, the gains and the duration of ``x: 0 -> 1``.

    Attributes
    ----------
    path : GeometricPath over ``x`` (``s_f = 1``). stiffness, damping : scalars ``K``, ``D``.
    duration : seconds for ``x`` to run from 0 to 1 (the demonstration's, or DMP*_p's ``T``).
    """

    path: GeometricPath
    stiffness: jax.Array
    damping: jax.Array
    duration: jax.Array


def time_samples(t, y) -> tuple[SpatialSamples, float]:
    """The demonstration as samples over normalised time ``x = (t - t_0) / T`` (uniform grid).

    Returns
    -------
    SpatialSamples with ``s = x`` and the duration ``T`` [s].
    """
    grid, yd, _, _ = smoothed_demo(t, y, smoothing=0.0)
    duration = float(grid[-1] - grid[0])
    x = (grid - grid[0]) / duration
    n = len(x)
    samples = SpatialSamples(s=jnp.asarray(x), y=jnp.asarray(yd), t=jnp.asarray(grid), count=jnp.asarray(n),
                             overflow=jnp.asarray(False))
    return samples, duration


def fit_rdmp(t, y, n_basis: int = 30, width_scale: float = 1.5, stiffness: float = 100.0, damping: float = 30.0) -> RDMPParams:
    """Fit ``W phi(x)`` to the time-normalised demonstration (least squares, endpoints exact)."""
    samples, duration = time_samples(t, y)
    path = fit_path(samples, n_basis, make_basis=lambda s_f, n: uniform_basis(s_f, n, width_scale))
    return RDMPParams(path=path, stiffness=jnp.asarray(float(stiffness)), damping=jnp.asarray(float(damping)),
                      duration=jnp.asarray(duration))


def linear_clock(params: RDMPParams, task, dt, duration=None, settle: float = 0.0):
    """``x = t / T`` from 0 to 1 over ``duration`` (default ``params.duration``), then ``settle`` s at 1."""
    demo = float(params.duration)
    ends = np.array([0.0, demo])
    return stretched_law(ends, np.array([0.0, 1.0]), demo, dt, duration, settle, dtype=params.path.weights.dtype)


def _reference(p: RDMPParams, phase, task):
    return path_reference(p.path, phase, task, p.stiffness, p.damping)


def rdmp_primitive(name: str = "rdmp", fit=fit_rdmp) -> Primitive:
    """A primitive over :class:`RDMPParams` (``rdmp``; ``dmp_p`` with its QP fit, its own options
    and no guide). Its guide: the admittance (27) on ``x``, whose tangent ``dy/dx`` vanishes in
    the demonstration's pauses."""
    return Primitive(
        name=name,
        fit=fit,
        reference=_reference,
        clock=linear_clock,
        demonstrated=lambda p: path_task(p.path),
        check_task=lambda p, task: check_path_task(p.path, task),
        reversible=True,
        params_type=RDMPParams,
        options=(Option("--n-basis", "n_basis", int, default=30, help="number of RBFs"),),
        check_options=check_n_basis,
        check_params=lambda params: check_fields(params, POSITIVE_FIELDS),
        guide=admittance_guide(_reference),
    )
