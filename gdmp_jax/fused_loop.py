"""Deprecated: the fused closed-loop kernel moved to :mod:`gdmp_jax.loop.fused` (removed in the
next release).

Every name this module had resolves to its new home with a ``DeprecationWarning``:
``from gdmp_jax.loop import fused_loops, simulate_fused, fused_available``.
"""

from __future__ import annotations

import importlib
import warnings

#: Old names, all in :mod:`gdmp_jax.loop.fused` (the private ones for experiments/bench_closed_loop.py).
_MOVED = ("fused_loops", "simulate_fused", "fused_available", "_path_arrays", "_run", "_loop_inputs", "_loop_kernel",
          "_lookup", "_INPUTS", "_ROW", "_KNOT", "_ROW_WIDTH")
__all__ = ["fused_loops", "simulate_fused", "fused_available"]


def __getattr__(name: str):
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(f"gdmp_jax.fused_loop.{name} moved to gdmp_jax.loop.fused.{name} (gdmp_jax.fused_loop is deprecated)",
                  DeprecationWarning, stacklevel=2)
    return getattr(importlib.import_module("gdmp_jax.loop.fused"), name)


def __dir__():
    return sorted(_MOVED)
