"""Host-side input checks for the public boundary.

Every public function validates its inputs here when they are concrete arrays, and skips the
checks when it is traced under ``jit``/``vmap``/``grad`` (where values are unknown and the
numerical core guards its own divisions instead).
"""

from __future__ import annotations

import numpy as np
import jax


def is_concrete(*arrays) -> bool:
    """True when none of ``arrays`` is a JAX tracer (so values can be read on the host)."""
    leaves = jax.tree_util.tree_leaves(arrays)
    return not any(isinstance(x, jax.core.Tracer) for x in leaves)


def as_finite(name: str, value, ndim: int | None = None, min_ndim: int | None = None) -> np.ndarray:
    """Return ``value`` as a float NumPy array, raising ``ValueError`` naming ``name`` if bad."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {value!r}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if min_ndim is not None and arr.ndim < min_ndim:
        raise ValueError(f"{name} must have at least {min_ndim} dimension(s), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} must be finite, found {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}")
    return arr


def require_float64(what: str) -> None:
    """Raise ``ValueError`` unless JAX computes in float64 (``jax_enable_x64``)."""
    if not jax.config.jax_enable_x64:
        raise ValueError(f"{what} needs float64: call jax.config.update(\"jax_enable_x64\", True) before "
                         f"creating arrays (importing gdmp_jax leaves JAX's settings as they are)")


def positive(name: str, value, allow_zero: bool = False) -> np.ndarray:
    """Check that ``value`` is finite and > 0 (or >= 0) everywhere."""
    arr = as_finite(name, value)
    bad = arr < 0 if allow_zero else arr <= 0
    if np.any(bad):
        relation = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {relation}, got {arr[bad].ravel()[0]:g}")
    return arr


def loop_parameters(m, b, t0, k_h, b_h) -> None:
    """The HIL loop's parameters (eq. 27, 41): ``m, b > 0`` and ``t0, K_h, B_h >= 0``."""
    positive("m", m)
    positive("b", b)
    for name, value in (("t0", t0), ("k_h", k_h), ("b_h", b_h)):
        positive(name, value, allow_zero=True)
