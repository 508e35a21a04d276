"""gdmp_jax: Geometric (phase-independent) Dynamic Movement Primitives in JAX.

Importing the package changes no JAX or matplotlib setting. Every function computes in the
dtype of its inputs; for float64 (which the minimum-time solver needs) call
``jax.config.update("jax_enable_x64", True)`` before creating arrays, as the ``gdmp`` command
line, the experiments and the tests do. The one exception is documented: on jaxlib < 0.11
importing the package adds ``--xla_cpu_use_fusion_emitters=false`` to ``XLA_FLAGS`` (see
:mod:`gdmp_jax._xla_flags`), which only takes effect when ``gdmp_jax`` is imported before ``jax``.
The names below are imported from their modules on first use: ``import gdmp_jax`` alone imports
no JAX.
"""

import importlib as _importlib
import importlib.util as _importlib_util
import sys as _sys
import types as _types

from gdmp_jax import _xla_flags

_xla_flags.configure()

#: The module of :mod:`gdmp_jax` that defines each name of the package's namespace. A name is
#: imported on its first use (PEP 562), so that ``import gdmp_jax`` imports no JAX: the ``gdmp``
#: command forks its figure worker before JAX's import (:mod:`gdmp_jax.cli._figures`).
_EXPORTS = {
    "RBFBasis": "basis", "authors_basis": "basis", "basis_functions": "basis",
    "Demonstration": "demos", "make_demo": "demos",
    "FitQuality": "path", "GeometricPath": "path", "evaluate": "path", "fit_path": "path", "fit_quality": "path",
    "Phase": "phase", "clamp_phase": "phase", "original_phase": "phase", "phase_from_arrays": "phase",
    "Trajectory": "primitives",
    "SphereObstacles": "primitives.gdmp", "obstacle_acceleration": "primitives.gdmp", "reference": "primitives.gdmp",
    "rollout": "primitives.gdmp",
    "SpatialSamples": "sampling", "default_capacity": "sampling", "spatial_sampling": "sampling", "valid_mask": "sampling",
    "Gains": "scaling", "default_gains": "scaling", "scaling": "scaling",
}

__version__ = "0.1.0"

__all__ = sorted(_EXPORTS, key=str.lower)


def __getattr__(name: str):
    """A name of :data:`_EXPORTS`, imported from its module, or a submodule not imported yet."""
    if name in _EXPORTS:
        value = getattr(_importlib.import_module(f"gdmp_jax.{_EXPORTS[name]}"), name)
        globals()[name] = value  # found directly from now on
        return value
    if not name.startswith("_") and _importlib_util.find_spec(f"gdmp_jax.{name}") is not None:
        return _importlib.import_module(f"gdmp_jax.{name}")
    raise AttributeError(f"module 'gdmp_jax' has no attribute {name!r}")


def __dir__() -> list:
    return sorted({name for name in globals() if not name.startswith("_")} | set(_EXPORTS) | {"__version__"})


class _Package(_types.ModuleType):
    """The package, where importing a submodule that shares a name of :data:`_EXPORTS`
    (``gdmp_jax.scaling``, ``gdmp_jax.reference``) leaves that name the function it exports,
    as it was when the package imported every name at once."""

    def __setattr__(self, name, value):
        if name in _EXPORTS and isinstance(value, _types.ModuleType):
            return
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Package
