"""Deprecated: the GDMP transformation system moved to :mod:`gdmp_jax.primitives.gdmp`.

``SphereObstacles``, ``reference``, ``obstacle_acceleration`` and ``rollout`` are in
:mod:`gdmp_jax.primitives.gdmp`, ``Trajectory`` in :mod:`gdmp_jax.primitives`, and ``Gains``,
``default_gains``, ``scaling``, ``scaled_path``, ``scaled_path_table`` in :mod:`gdmp_jax.scaling`.
Importing them from here still works, with a ``DeprecationWarning``, for one release.
"""

from __future__ import annotations

import warnings

#: Each moved name and the module that holds it now.
_MOVED = {
    **dict.fromkeys(("SphereObstacles", "reference", "obstacle_acceleration", "rollout"), "gdmp_jax.primitives.gdmp"),
    "Trajectory": "gdmp_jax.primitives",
    **dict.fromkeys(("Gains", "default_gains", "scaling", "scaled_path", "scaled_path_table"), "gdmp_jax.scaling"),
}

__all__ = list(_MOVED)


def __getattr__(name: str):
    """PEP 562: the moved names, with a ``DeprecationWarning``."""
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from gdmp_jax.primitives import Trajectory, gdmp
    from gdmp_jax.scaling import Gains, default_gains, scaled_path, scaled_path_table, scaling

    homes = {"Trajectory": Trajectory, "Gains": Gains, "default_gains": default_gains, "scaling": scaling,
             "scaled_path": scaled_path, "scaled_path_table": scaled_path_table}
    warnings.warn(f"gdmp_jax.dmp.{name} moved to {_MOVED[name]}.{name}; gdmp_jax.dmp goes in the next release",
                  DeprecationWarning, stacklevel=2)
    return homes[name] if name in homes else getattr(gdmp, name)
