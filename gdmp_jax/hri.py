"""Deprecated: the closed loop moved to :mod:`gdmp_jax.loop` (removed in the next release).

Every name this module had resolves to its new home with a ``DeprecationWarning``:
``from gdmp_jax.loop import simulate, LoopParams, ...``.
"""

from __future__ import annotations

import importlib
import warnings

#: Old name -> (new module, new name).
_MOVED = {
    **{name: ("gdmp_jax.loop.params", name) for name in (
        "Admittance", "RobotParams", "Human", "TaskParams", "LoopParams", "LoopConfig", "loop_params",
        "validate_params")},
    **{name: ("gdmp_jax.loop.metrics", name) for name in (
        "LoopMetrics", "LoopRecord", "StepCounts", "step_counts", "finish_metrics")},
    "_Sums": ("gdmp_jax.loop.metrics", "Sums"),
    **{name: ("gdmp_jax.loop.human", name) for name in (
        "TREMOR_HZ", "WANDER_HZ", "intention_phase", "tremor_wave", "wander_wave")},
    "_tremor_phases": ("gdmp_jax.loop.human", "tremor_phases"),
    "_wander_phases": ("gdmp_jax.loop.human", "wander_phases"),
    "simulate": ("gdmp_jax.loop.scan", "simulate"),
    "Guide": ("gdmp_jax.primitives._guide", "Guide"),
}
__all__ = ["Admittance", "RobotParams", "Human", "TaskParams", "LoopParams", "LoopConfig", "Guide", "LoopMetrics",
           "LoopRecord", "loop_params", "simulate", "validate_params"]


def __getattr__(name: str):
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module, new = _MOVED[name]
    warnings.warn(f"gdmp_jax.hri.{name} moved to {module}.{new} (gdmp_jax.hri is deprecated)", DeprecationWarning,
                  stacklevel=2)
    return getattr(importlib.import_module(module), new)


def __dir__():
    return sorted(_MOVED)
