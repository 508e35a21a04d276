"""Deprecated: the exact reachability solver moved to :mod:`gdmp_jax.min_time.topp`.

``ToppSolution``, ``topp``, ``evaluate_at`` and ``sample_uniform`` (and the rest of the module)
are served from there, with a ``DeprecationWarning``, for one release.
"""

from __future__ import annotations

import warnings

from gdmp_jax.min_time import topp as _home

__all__ = list(_home.__all__)


def __getattr__(name: str):
    """PEP 562: the names of :mod:`gdmp_jax.min_time.topp`, with a ``DeprecationWarning``."""
    if name.startswith("__") or not hasattr(_home, name):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(f"gdmp_jax.topp.{name} moved to gdmp_jax.min_time.topp.{name}; gdmp_jax.topp goes in the next "
                  f"release", DeprecationWarning, stacklevel=2)
    return getattr(_home, name)
