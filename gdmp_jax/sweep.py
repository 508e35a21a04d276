"""Grids of closed loops and margin maps (Fig. 12, 16): batched, sharded, with a progress bar.

:func:`sweep_loops` checks the Cartesian product of parameter values once and runs it, in
chunks sized to the device's memory, on an engine of :mod:`gdmp_jax.loop.engines`: the scan
(:func:`gdmp_jax.loop.simulate`, ``vmap``-ed and split over all local devices by
:func:`gdmp_jax.sharding.shard_batch`) or, on a GPU, the fused kernel
(:func:`gdmp_jax.loop.fused_loops`). Results come back as arrays shaped by the grid, in the
order of the grid's keys.

In several processes (after ``jax.distributed.initialize``; every process calls
:func:`sweep_loops` with the same arguments) each process runs its contiguous part of the
grid's flat (C-order) index range (:func:`gdmp_jax.distributed.process_part`) on its local
devices, and the parts are gathered so that every process returns the whole grid, equal bit
for bit to one process's sweep.
"""

from __future__ import annotations

import csv
import itertools
from typing import Mapping

import jax
import numpy as np

from gdmp_jax._files import atomic_write
from gdmp_jax.distributed import gather_parts, process_part
from gdmp_jax.loop.engines import choose
from gdmp_jax.loop.metrics import LoopMetrics
from gdmp_jax.loop.params import LoopConfig, loop_params, validate_params
from gdmp_jax.path import GeometricPath
from gdmp_jax.sharding import shard_batch
from gdmp_jax.stability import margins

__all__ = ["GRID_KEYS", "METRIC_NAMES", "HUMANS", "sweep_loops", "margin_map", "write_csv"]

#: Eight arm endpoints (K_h [N/m], B_h [N s/m]) spanning relaxed to stiffened humans (facts.md §6).
HUMANS = ((100.0, 5.0), (300.0, 10.0), (800.0, 20.0), (2000.0, 30.0), (200.0, 15.0), (500.0, 10.0), (1200.0, 25.0), (4000.0, 30.0))

#: The loop parameters a grid may span (see :class:`gdmp_jax.loop.LoopParams`).
GRID_KEYS = ("m", "b", "t0", "tau", "k_h", "b_h", "speed", "s_start", "s_stop", "tremor", "wander", "seed")
#: The scalar metrics a sweep returns (see :class:`gdmp_jax.loop.LoopMetrics`).
METRIC_NAMES = tuple(f for f in LoopMetrics._fields if f != "trajectory")


def _names(key) -> tuple:
    """The parameters an axis sets: one name, or several zipped (``"k_h,b_h"``)."""
    return tuple(key.split(","))


def _flat_grid(grid: Mapping[str, object]):
    """``(axes, flat, shape)``: the values of each axis, every parameter flattened over the
    Cartesian product of the axes, and the product's shape. An axis named ``"k_h,b_h"`` holds
    ``(n, 2)`` rows that set both parameters together (a zipped axis: paired humans)."""
    names = [name for key in grid for name in _names(key)]
    unknown = set(names) - set(GRID_KEYS)
    if unknown:
        raise ValueError(f"unknown grid parameter(s) {sorted(unknown)}; use {GRID_KEYS}")
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise ValueError(f"grid parameter(s) {twice} set by more than one axis")
    axes = {}
    for key, values in grid.items():
        v = np.asarray(values, dtype=float)
        v = v.reshape(-1, 1) if len(_names(key)) == 1 and v.ndim <= 1 else v
        if v.ndim != 2 or v.shape[0] == 0 or v.shape[1] != len(_names(key)):
            raise ValueError(f"grid axis {key} must be a non-empty list of {len(_names(key))}-value rows, got shape {v.shape}")
        axes[key] = v if len(_names(key)) > 1 else v[:, 0]
    index = np.meshgrid(*(np.arange(len(v)) for v in axes.values()), indexing="ij")
    shape = index[0].shape if index else ()
    flat = {}
    for (key, v), i in zip(axes.items(), index):
        rows = np.asarray(v).reshape(len(v), -1)[i.ravel()]
        flat.update({name: rows[:, j] for j, name in enumerate(_names(key))})
    return axes, flat, shape


def _chunk_size(total: int, config: LoopConfig, robot=None) -> int:
    """Loops per device call: the whole grid on an accelerator when a quarter of its memory holds
    it (a loop carries its delay line and a few hundred numbers), else as many as fit; 4,096 on
    the CPU, where the calls are long enough for a progress bar to be worth following, and
    behind a robot model (the MJX Panda), whose state this estimate does not cover; the ideal
    robot (None or ``name == "ideal"``) has none."""
    device = jax.local_devices()[0]
    if device.platform == "cpu" or getattr(robot, "name", "ideal") != "ideal":  # a model's state is not estimated
        return 4096
    per_loop = 8 * (6 * (int(round(config.max_delay / config.dt)) + 1) + 512)
    memory = (device.memory_stats() or {}).get("bytes_limit", 16 * 2**30) * len(jax.local_devices())
    return int(max(1, min(total, memory // 4 // per_loop)))


def sweep_loops(
    path: GeometricPath,
    grid: Mapping[str, object],
    config: LoopConfig = LoopConfig(),
    *,
    fixed: Mapping[str, object] | None = None,
    robot=None,
    guide=None,
    chunk: int | None = None,
    progress: bool = True,
    engine: str = "auto",
) -> dict:
    """Closed-loop metrics over the Cartesian product of ``grid``.

    Parameters
    ----------
    path : GeometricPath.
    grid : ``{name: 1-D values}`` over :data:`GRID_KEYS`, e.g. ``{"m": ..., "b": ..., "t0": ...}``;
        a key ``"k_h,b_h"`` with ``(n, 2)`` rows is one axis that sets both (e.g. :data:`HUMANS`).
    config : LoopConfig (static).
    fixed : other :func:`~gdmp_jax.loop.loop_params` arguments shared by every loop (e.g. ``target``).
    robot : robot model for :func:`~gdmp_jax.loop.simulate` (default: ideal/delay/low-pass tracking).
    guide : ``LoopParams -> Guide`` for :func:`~gdmp_jax.loop.simulate`: another method of the
        comparison (:func:`gdmp_jax.guides.guide`); default the GDMP of ``path``.
    chunk : loops per device call (device memory stays O(chunk)); default the whole grid (this
        process's part of it) on a GPU/TPU when it fits in a quarter of the memory of the local
        devices, 4,096 on the CPU. Each chunk's metrics are copied into the result while the
        next chunk runs.
    progress : show a tqdm bar (one step per chunk; in process 0 only).
    engine : a name of :data:`gdmp_jax.loop.engines.NAMES`: ``"scan"`` (:func:`~gdmp_jax.loop.simulate`,
        vmapped and sharded over the local devices), ``"fused"`` (:func:`~gdmp_jax.loop.fused_loops`:
        one kernel, the GDMP with the ideal robot only), or ``"auto"``: the first engine that
        supports the request and compiles here (fused on a GPU for the GDMP with the ideal
        robot and no trajectories, else scan; :func:`gdmp_jax.loop.engines.choose`).

    Returns
    -------
    dict with ``"axes"`` (the grid values), and one array of the grid's shape per name in
    :data:`METRIC_NAMES` (in every process).
    """
    axes, flat, shape = _flat_grid(grid)
    params = loop_params(path, **{**(fixed or {}), **flat})
    validate_params(params, config)
    total = int(np.prod(shape))
    first, last = process_part(total)  # this process's loops: all of them in one process
    chunk = _chunk_size(max(1, last - first), config, robot) if chunk is None else int(chunk)
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    chosen = choose(engine, robot, guide, config, params.admittance.m.dtype)
    loops = chosen.batched(path, config, robot, guide)
    run = (lambda part: shard_batch(loops, part)) if chosen.shards else loops
    part = {name: np.empty(last - first, dtype=bool if name == "finite" else params.admittance.m.dtype)
            for name in METRIC_NAMES}
    starts = range(first, last, chunk)
    if progress and jax.process_index() == 0:
        from tqdm.auto import tqdm

        starts = tqdm(starts, total=len(starts), unit="chunk", desc=f"{last - first} loops" + (f" of {total}" if last - first < total else ""))

    def store(start, metrics):  # blocks on the chunk's results: the next chunk is already queued
        for name in METRIC_NAMES:
            part[name][start - first : start - first + chunk] = np.asarray(getattr(metrics, name))

    pending = None
    for start in starts:
        metrics = run(jax.tree.map(lambda x: x[start : min(start + chunk, last)], params))  # dispatched asynchronously
        if pending is not None:
            store(*pending)
        pending = (start, metrics)
    if pending is not None:  # a process with no loops (fewer loops than processes) stores none
        store(*pending)
    return {"axes": axes, **{name: v.reshape(shape) for name, v in gather_parts(part, total).items()}}


def margin_map(grid: Mapping[str, object]) -> dict:
    """Phase margin, delay margin and crossover of eq. (41) over the product of ``grid``.

    ``grid`` holds 1-D values for ``m, b, t0, k_h, b_h`` (all five required).
    """
    needed = ("m", "b", "t0", "k_h", "b_h")
    missing = [k for k in needed if k not in grid]
    if missing:
        raise ValueError(f"margin_map needs values for {missing}")
    axes, flat, shape = _flat_grid({k: grid[k] for k in needed})
    r = margins(*(np.asarray(flat[k]) for k in needed))  # NumPy: jnp.asarray would compile a program
    return {"axes": axes, **{name: np.asarray(getattr(r, name)).reshape(shape) for name in r._fields}}


def write_csv(filename, result: dict) -> str:
    """One row per grid point: the grid values (a zipped axis gives one column per parameter),
    then every result array of the grid's shape."""
    axes = result["axes"]
    names = [k for k, v in result.items() if k != "axes" and np.ndim(v) == len(axes)]
    with atomic_write(filename, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow([*(name for key in axes for name in _names(key)), *names])
        for index in itertools.product(*(range(len(v)) for v in axes.values())):
            row = [x for k, i in zip(axes, index) for x in np.atleast_1d(axes[k][i])] + [result[n][index] for n in names]
            writer.writerow([f"{float(x):.6g}" for x in row])
    return str(filename)
