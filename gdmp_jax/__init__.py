"""gdmp_jax: Geometric (phase-independent) Dynamic Movement Primitives in JAX.

Importing the package changes no JAX or matplotlib setting. Every function computes in the
dtype of its inputs; for float64 (which the minimum-time solver needs) call
``jax.config.update("jax_enable_x64", True)`` before creating arrays, as the ``gdmp`` command
line, the experiments and the tests do. The one exception is documented: on jaxlib < 0.11
importing the package adds ``--xla_cpu_use_fusion_emitters=false`` to ``XLA_FLAGS`` (see
:mod:`gdmp_jax._xla_flags`), which only takes effect when ``gdmp_jax`` is imported before ``jax``.
"""

from gdmp_jax import _xla_flags

_xla_flags.configure()

from gdmp_jax.basis import RBFBasis, authors_basis, basis_functions  # noqa: E402
from gdmp_jax.demos import Demonstration, make_demo  # noqa: E402
from gdmp_jax.path import FitQuality, GeometricPath, evaluate, fit_path, fit_quality  # noqa: E402
from gdmp_jax.phase import Phase, clamp_phase, original_phase, phase_from_arrays  # noqa: E402
from gdmp_jax.primitives import Trajectory  # noqa: E402
from gdmp_jax.primitives.gdmp import SphereObstacles, obstacle_acceleration, reference, rollout  # noqa: E402
from gdmp_jax.sampling import SpatialSamples, default_capacity, spatial_sampling, valid_mask  # noqa: E402
from gdmp_jax.scaling import Gains, default_gains, scaling  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Demonstration",
    "FitQuality",
    "Gains",
    "GeometricPath",
    "Phase",
    "RBFBasis",
    "SpatialSamples",
    "SphereObstacles",
    "Trajectory",
    "authors_basis",
    "basis_functions",
    "clamp_phase",
    "default_capacity",
    "default_gains",
    "evaluate",
    "fit_path",
    "fit_quality",
    "make_demo",
    "obstacle_acceleration",
    "original_phase",
    "phase_from_arrays",
    "reference",
    "rollout",
    "scaling",
    "spatial_sampling",
    "valid_mask",
]
