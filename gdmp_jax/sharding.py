"""Spreading a batched computation over all local devices with ``jax.sharding``.

:func:`shard_batch` runs a function that is already batched over the leading axis of its
arguments (a ``jax.vmap`` of a closed loop, a rollout, a sweep) with that axis split over a
1-D ``Mesh`` of the local devices. Any batch size works: the batch is padded, by repeating its
last entry, to a multiple of the device count with at least two entries per device, and the
padding is dropped from the results. The computation is the same XLA program, partitioned by
the compiler, so the results equal the unsharded ones. Two entries at least, because XLA
compiles a batch of one otherwise (the unit axis is dropped and other kernels are chosen): a
closed loop alone in its batch differs from the same loop in a larger batch in the last bits,
while from two entries on a ``vmap``-ed item's floats do not depend on its batch
(``tests/test_distributed.py``).

Several processes (after ``jax.distributed.initialize``): ``jax.devices()`` then lists every
process's devices, but these functions stay on this process's ``jax.local_devices()``: a mesh
over other processes' devices would need global arrays, and its results cannot be read back
on one process (``np.asarray`` raises). :mod:`gdmp_jax.distributed` splits work over the
processes instead. On the CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (set
before jax is imported) splits the processor into N devices, one per core.
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from gdmp_jax import programs

__all__ = ["shard_batch", "spread_batch"]


def _pad(x, size: int):
    extra = size - x.shape[0]
    if extra == 0:
        return x
    return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)], axis=0)


def shard_batch(fn: Callable, *args, devices: Sequence[jax.Device] | None = None):
    """Evaluate ``jax.jit(fn)(*args)`` with the leading (batch) axis split over ``devices``.

    Parameters
    ----------
    fn : function of pytrees whose every leaf has the batch as its leading axis, returning
        pytrees batched the same way (e.g. ``jax.vmap(single)``).
    *args : the batched arguments; every leaf has the same leading size ``B``.
    devices : default ``jax.local_devices()`` (this process's devices).

    Returns
    -------
    The outputs of ``fn`` with leading size ``B`` (the padding removed).
    """
    devices = list(jax.local_devices() if devices is None else devices)
    leaves = jax.tree.leaves(args)
    if not leaves:
        raise ValueError("shard_batch needs at least one batched argument")
    sizes = {np.shape(x)[0] if np.ndim(x) else None for x in leaves}
    if len(sizes) != 1 or None in sizes:
        raise ValueError(f"every argument leaf must share the leading batch size, got sizes {sorted(map(str, sizes))}")
    batch = sizes.pop()
    padded_size = max(2, -(-batch // len(devices))) * len(devices)  # two a device at least (see above)
    mesh = Mesh(np.array(devices), ("batch",))
    sharding = NamedSharding(mesh, PartitionSpec("batch"))
    placed = jax.tree.map(lambda x: jax.device_put(_pad(jnp.asarray(x), padded_size), sharding), args)
    out = (fn if isinstance(fn, programs.jit) else jax.jit(fn))(*placed)  # a stored program as it is
    return jax.tree.map(lambda x: x[:batch], out)


def spread_batch(tree, devices: Sequence[jax.Device] | None = None):
    """Pad a batched pytree to a multiple of the device count and lay it out over the devices.

    For use inside functions that are traced as a whole (``jax.grad`` of a batched objective):
    the batch is constrained to a ``NamedSharding`` over a 1-D mesh, so the compiler splits the
    ``vmap`` over the devices. On one device it is returned unchanged.

    Returns
    -------
    tree : the padded (and, on several devices, sharded) pytree.
    weight : (B_padded,) 1 for real entries, 0 for padding (use it in means).
    """
    devices = list(jax.local_devices() if devices is None else devices)
    batch = jax.tree.leaves(tree)[0].shape[0]
    padded_size = -(-batch // len(devices)) * len(devices)
    tree = jax.tree.map(lambda x: _pad(x, padded_size), tree)
    weight = (jnp.arange(padded_size) < batch).astype(float)
    if len(devices) > 1:
        sharding = NamedSharding(Mesh(np.array(devices), ("batch",)), PartitionSpec("batch"))
        tree = jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, sharding), tree)
    return tree, weight
