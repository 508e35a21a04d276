"""Mapping a single-instance function over leading batch dimensions."""

from __future__ import annotations

from typing import Callable

import jax


def over_leading(fn: Callable, n_batch_dims: int) -> Callable:
    """``fn`` vmapped ``n_batch_dims`` times over the leading axis of every argument."""
    for _ in range(n_batch_dims):
        fn = jax.vmap(fn)
    return fn
