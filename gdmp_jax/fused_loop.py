"""The closed loop of :func:`gdmp_jax.hri.simulate` fused into one kernel, for forward sweeps.

:func:`simulate_fused` runs a batch of GDMP co-manipulation loops (the admittance phase of
eq. 27, the HIL transformation system of eq. 28, the ideal robot behind the delay line and the
low-pass of Sect. 7.2, the human of :class:`gdmp_jax.hri.Human`) with the whole time horizon
inside one ``jax.experimental.pallas`` kernel per block of loops: on the GPU it lowers through
Triton, one loop per thread, its state in registers for all ``n_steps``; elsewhere it runs in
Pallas' interpreter (slow; it is there so the CPU tests check the kernel's arithmetic).

The ``lax.scan`` of :func:`~gdmp_jax.hri.simulate` stays the reference, the CPU path and the
path for gradients: the kernel has no VJP. Both read the same pieces of the loop
(:func:`~gdmp_jax.hri.intention_phase`, :func:`~gdmp_jax.hri.tremor_wave`,
:func:`~gdmp_jax.hri.wander_wave`, :func:`~gdmp_jax.primitives.timing.admittance_update`,
:func:`~gdmp_jax.robot.tracking.low_pass`, :func:`~gdmp_jax.hermite.hermite_weights` and
:func:`~gdmp_jax.hri.finish_metrics`); the kernel spells out only the vector algebra of one
step, per axis, in the same order as the scan.

Memory per loop: the inputs (33 numbers), the delay line ``6 (round(max_delay / dt) + 1)``
numbers in device memory (one row written and one read per step: the only per-step traffic
besides the path table, 1,024 rows of 128 bytes in float32 that stay in the caches) and 16
outputs. :func:`fused_loops` builds the path's table once for any number of batches.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl

from gdmp_jax.dmp import Gains, default_gains, scaled_path_table, scaling
from gdmp_jax.hermite import hermite_weights
from gdmp_jax.hri import (
    LoopConfig, LoopMetrics, LoopParams, TaskParams, _Sums, _tremor_phases, _wander_phases, finish_metrics,
    intention_phase, step_counts, tremor_wave, validate_params, wander_wave,
)
from gdmp_jax.path import GeometricPath
from gdmp_jax.primitives.timing import admittance_update
from gdmp_jax.robot.tracking import CommandPath, delay_steps, low_pass

__all__ = ["fused_loops", "simulate_fused", "fused_available"]

#: Rows of the per-loop input array, in order (``tremor_phase_fa``: frequency f, axis a).
_INPUTS = (
    "m", "b", "k_h", "b_h", "tremor", "wander", "target_0", "target_1", "target_2", "speed", "s_start", "s_stop",
    "s_turn", "lag", "tau", "y0_0", "y0_1", "y0_2",
    *(f"tremor_phase_{f}{a}" for f in range(3) for a in range(3)),
    *(f"wander_phase_{f}{a}" for f in range(2) for a in range(3)),
)
_ROW = {name: i for i, name in enumerate(_INPUTS)}
#: Per knot, the path table holds y_ref and its first three derivatives in s (3 each): the
#: slope of column ``c`` is column ``c + 3`` (the numbers of ``scaled_path_table``).
_KNOT = 12
#: A row of the kernel's table is one interval, ``[knot j, knot j + 1]``, padded to 32 values:
#: 128 bytes in float32, one cache line, so each lane's lookup touches one line.
_ROW_WIDTH = 32


def _lookup(gather4, n_knots: int, s_f, s, columns):
    """Columns of the path table at ``s`` by cubic Hermite interpolation, with the weights of
    :func:`gdmp_jax.hermite.interpolate` (so the numbers are the same); ``gather4(j, c)`` reads
    columns ``c .. c + 3`` of interval row ``j`` (one 16-byte load per lane in float32), each
    group once (a slope is often another column's value)."""
    j, w0, w0s, w1, w1s = hermite_weights(n_knots, s_f, s)
    read = {}

    def at(c):
        if c // 4 not in read:
            read[c // 4] = gather4(j, c - c % 4)
        return read[c // 4][c % 4]

    return [w0 * at(c) + w0s * at(c + 3) + w1 * at(_KNOT + c) + w1s * at(_KNOT + c + 3) for c in columns]


def fused_available() -> bool:
    """Whether the kernel compiles for the default device (a CUDA GPU); elsewhere
    :func:`simulate_fused` interprets it."""
    return jax.default_backend() == "gpu"


def _capacity(config: LoopConfig) -> int:
    """Rows of the delay line, as :class:`~gdmp_jax.robot.tracking.CommandPath` sizes it."""
    return CommandPath(None, config.max_delay, config.dt).capacity


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _loop_kernel(c_ref, p_ref, tab_ref, out_ref, buf_ref, *, config: LoopConfig, block: int, n_knots: int,
                 trembling: bool, wandering: bool):
    """One block of ``block`` loops, every step of the horizon (see the module docstring);
    ``trembling``/``wandering``: whether any loop of the batch has tremor/wander."""
    n_steps, tail_from, smoothing = step_counts(config)
    capacity = _capacity(config)
    dt, dtype = config.dt, out_ref.dtype
    i = pl.program_id(0)
    cols = pl.ds(i * block, block)
    lanes = i * block + jnp.arange(block, dtype=jnp.int32)

    def row(name):
        return p_ref[_ROW[name], cols]

    s_f = c_ref[0]
    goal, alpha, stiffness = ([c_ref[1 + 3 * g + a] for a in range(3)] for g in range(3))
    m, b, k_h, b_h, tremor, wander, speed = (row(n) for n in ("m", "b", "k_h", "b_h", "tremor", "wander", "speed"))
    target = [row(f"target_{a}") for a in range(3)]
    task = TaskParams(target=None, speed=speed, s_start=row("s_start"), s_stop=row("s_stop"), s_turn=row("s_turn"))
    lag, tau = row("lag").astype(jnp.int32), row("tau")
    tremor_phases = [[row(f"tremor_phase_{f}{a}") for f in range(3)] for a in range(3)]
    wander_phases = [[row(f"wander_phase_{f}{a}") for f in range(2)] for a in range(3)]
    y0 = tuple(row(f"y0_{a}") for a in range(3))
    zero = jnp.zeros((block,), dtype)
    moving = speed > 0
    x_goal = jnp.clip(task.s_stop / s_f, 1e-9, 1.0) * s_f

    def gather4(j, c):  # a (block, 4) gather: one vector load per lane (4x fewer L1 wavefronts)
        group = tab_ref[j[:, None], c + jnp.arange(4, dtype=jnp.int32)[None, :]]
        return [jnp.squeeze(v, 1) for v in jnp.split(group, 4, axis=1)]

    def lookup(s, columns):
        return _lookup(gather4, n_knots, s_f, s, columns)

    def fill(r, carry):  # the delay line starts at rest at y0 (CommandPath.init)
        for a in range(3):
            buf_ref[a * capacity + r, cols] = y0[a]
            buf_ref[(3 + a) * capacity + r, cols] = zero
        return carry

    jax.lax.fori_loop(jnp.int32(0), jnp.int32(capacity), fill, 0)

    def step(k, c):
        s, sdot, y, ydot, y_m, ydot_m, average, energy_in, sums = c
        t = k.astype(dtype) * dt
        s_h, rate = intention_phase(task, s_f, t)
        point = lookup(s_h, range(6))
        # a batch without wander or tremor skips their sinusoids (x 0 adds exactly 0 in the scan)
        drifts = [wander_wave(wander_phases[a], t) for a in range(3)] if wandering else [(zero, zero)] * 3
        shakes = [tremor_wave(tremor_phases[a], t) for a in range(3)] if trembling else [zero] * 3
        force = []
        for a, ((drift, drift_rate), shake) in enumerate(zip(drifts, shakes)):
            x_h = jnp.where(moving, point[a], target[a]) + wander * drift
            xdot_h = jnp.where(moving, point[3 + a] * rate, 0.0) + wander * drift_rate
            force.append(k_h * (x_h - y_m[a]) + b_h * (xdot_h - ydot_m[a]) + tremor * shake)
        ref = lookup(s, range(9))
        y_ref, tangent, curvature = ref[0:3], ref[3:6], ref[6:9]
        ref_ydot = [tangent[a] * sdot for a in range(3)]
        ref_yddot = [curvature[a] * sdot**2 for a in range(3)]
        e = [y[a] - y_ref[a] for a in range(3)]
        edot = [ydot[a] - ref_ydot[a] for a in range(3)]
        storage = 0.5 * _dot(edot, edot) + 0.5 * _dot(e, [stiffness[a] * e[a] for a in range(3)]) + 0.5 * m * sdot**2
        residual = storage - energy_in  # S(0) = 0: the loop starts on its reference, at rest
        f_r = _dot(tangent, force)
        new_s, new_sdot, new_sddot = admittance_update(s, sdot, f_r, m, b, s_f, dt)
        new_ydot = tuple(ydot[a] + dt * ((ref_yddot[a] + tangent[a] * new_sddot) + alpha[a] * (ref_ydot[a] - ydot[a])
                                         + stiffness[a] * (y_ref[a] - y[a]) + force[a]) for a in range(3))
        new_y = tuple(y[a] + dt * new_ydot[a] for a in range(3))

        # The command path: the delay line (written at this step's row, read `lag` rows back)
        # and the low-pass; the ideal robot's hand is the command.
        index = (k + 1) % capacity
        back = (index - lag + capacity) % capacity
        delayed = []
        for a, value in enumerate(new_y + new_ydot):
            buf_ref[a * capacity + index, cols] = value
            delayed.append(jnp.where(lag == 0, value, buf_ref[a * capacity + back, lanes]))
        command = [low_pass(y_m[a], delayed[a], delayed[3 + a], tau, dt) for a in range(3)]
        new_y_m, new_ydot_m = tuple(p for p, _ in command), tuple(v for _, v in command)

        # Metrics, as in simulate's step.
        norm_f = jnp.sqrt(_dot(force, force))
        norm_t = jnp.maximum(jnp.sqrt(_dot(tangent, tangent)), 1e-12)
        counted = norm_f > config.force_floor
        cos = jnp.where(counted, _dot([tangent[a] / norm_t for a in range(3)], force) / jnp.where(counted, norm_f, 1.0),
                        0.0)
        new_average = average + smoothing * (new_sdot - average)
        to_goal = [y_m[a] - goal[a] for a in range(3)]
        off_path = [y_m[a] - y_ref[a] for a in range(3)]
        lagging = [y[a] - y_m[a] for a in range(3)]
        finite = jnp.isfinite(new_y[0]) & jnp.isfinite(new_y[1]) & jnp.isfinite(new_y[2]) & jnp.isfinite(new_sdot)
        m_ = sums
        new_sums = _Sums(
            cos2=m_.cos2 + cos**2, cos_n=m_.cos_n + counted.astype(dtype), rmsd2=m_.rmsd2 + (new_sdot - new_average) ** 2,
            effort=m_.effort + norm_f, lateral=m_.lateral + norm_f - jnp.abs(f_r),
            track=m_.track + jnp.sqrt(_dot(lagging, lagging)),
            path_err=jnp.maximum(m_.path_err, jnp.sqrt(_dot(off_path, off_path))),
            power=m_.power + f_r * sdot,
            done=jnp.where((m_.done >= config.duration) & (new_s >= config.completion * s_f), t + dt, m_.done),
            lag=m_.lag + jnp.maximum(x_goal - new_s, 0.0) / x_goal,
            tail2=m_.tail2 + jnp.where(k >= tail_from, new_sdot**2, 0.0), peak=jnp.maximum(m_.peak, jnp.abs(new_sdot)),
            residual=jnp.maximum(m_.residual, residual),
            goal=jnp.where((m_.goal >= config.duration) & (jnp.sqrt(_dot(to_goal, to_goal)) <= config.goal_radius), t,
                           m_.goal),
            finite=jnp.where(finite, m_.finite, 0.0),
        )
        return (new_s, new_sdot, new_y, new_ydot, new_y_m, new_ydot_m, new_average, energy_in + dt * _dot(ydot_m, force),
                new_sums)

    s0 = jnp.clip(task.s_start, 0.0, s_f)
    duration = jnp.full((block,), config.duration, dtype)
    sums0 = _Sums(*([zero] * 8), done=duration, lag=zero, tail2=zero, peak=zero, residual=zero, goal=duration,
                  finite=zero + 1.0)
    init = (s0, zero, y0, (zero,) * 3, y0, (zero,) * 3, zero, zero, sums0)
    final = jax.lax.fori_loop(jnp.int32(0), jnp.int32(n_steps), step, init)
    for r, value in enumerate((*final[-1], final[0])):
        out_ref[r, cols] = value


def _path_arrays(path: GeometricPath, config: LoopConfig, gains: Gains, start, goal):
    """Per-path constants (10,: s_f, the goal, the gains alpha and alpha beta) and the kernel's
    path table (n_knots, _ROW_WIDTH), one interval per row, evaluated op by op: under ``jit``
    with the path as an argument, XLA's GPU algebraic simplifier fails on the float32 path
    evaluation (docs/known-issues.md)."""
    dtype = path.weights.dtype
    table = scaled_path_table(path, scaling(path, start, goal), goal, config.path_knots)
    constants = jnp.concatenate([path.s_f[None], goal, gains.alpha, gains.alpha * gains.beta]).astype(dtype)
    knots = jnp.concatenate([table.values, table.slopes[:, 6:]], 1)  # (n_knots + 1, _KNOT)
    pad = jnp.zeros((config.path_knots, _ROW_WIDTH - 2 * _KNOT), dtype)
    return constants, jnp.concatenate([knots[:-1], knots[1:], pad], 1)


def _loop_inputs(params: LoopParams, table, s_f, config: LoopConfig):
    """The per-loop inputs, rows of ``_INPUTS``: (len(_INPUTS), B)."""
    dtype = table.dtype
    s0 = jnp.clip(params.task.s_start, 0.0, s_f)
    y0 = jnp.stack(_lookup(lambda j, c: [table[j, c + k] for k in range(4)], table.shape[0], s_f, s0, range(3)), -1)
    tremor = jax.vmap(lambda h: _tremor_phases(h, dtype))(params.human).reshape(-1, 9)
    wander = jax.vmap(lambda h: _wander_phases(h, dtype))(params.human).reshape(-1, 6)
    adm, rob, hum, task = params
    rows = [adm.m, adm.b, hum.k_h, hum.b_h, hum.tremor, hum.wander, *task.target.T, task.speed, task.s_start,
            task.s_stop, task.s_turn, delay_steps(rob.t0, config.dt).astype(dtype), rob.tau, *y0.T, *tremor.T,
            *wander.T]
    return jnp.stack([jnp.asarray(r, dtype) for r in rows])


@functools.partial(jax.jit, static_argnames=("config", "block", "num_warps", "interpret", "trembling", "wandering"))
def _run(constants, table, params, *, config: LoopConfig, block: int, num_warps: int, interpret: bool,
         trembling: bool = True, wandering: bool = True):
    inputs = _loop_inputs(params, table, constants[0], config)
    total = inputs.shape[1]
    padded = -(-total // block) * block
    inputs = jnp.concatenate([inputs, jnp.repeat(inputs[:, -1:], padded - total, axis=1)], axis=1)
    capacity = _capacity(config)
    kernel = functools.partial(_loop_kernel, config=config, block=block, n_knots=config.path_knots,
                               trembling=trembling, wandering=wandering)
    out, _ = pl.pallas_call(
        kernel,
        out_shape=(jax.ShapeDtypeStruct((len(_Sums._fields) + 1, padded), inputs.dtype),
                   jax.ShapeDtypeStruct((6 * capacity, padded), inputs.dtype)),
        grid=(padded // block,),
        name="gdmp_fused_loop",
        interpret=interpret,
        compiler_params=None if interpret else _triton_params(num_warps),
    )(constants, inputs, table)
    sums = _Sums(*out[:-1, :total])
    return finish_metrics(sums._replace(finite=sums.finite > 0.5), out[-1, :total], config)


def _triton_params(num_warps: int):
    from jax.experimental.pallas import triton as plgpu

    return plgpu.CompilerParams(num_warps=num_warps, num_stages=1)


def fused_loops(
    path: GeometricPath,
    config: LoopConfig = LoopConfig(),
    *,
    gains: Gains | None = None,
    start=None,
    goal=None,
    block: int = 128,
    num_warps: int = 4,
    interpret: bool | None = None,
) -> Callable[[LoopParams], LoopMetrics]:
    """``params -> LoopMetrics``: the fused loops of ``path`` for any batch of parameters, the
    path's table built once. The parameters are not checked (:func:`simulate_fused` checks them
    first; :func:`gdmp_jax.sweep.sweep_loops` checks its whole grid once).

    Parameters
    ----------
    path : GeometricPath. config : LoopConfig (``record`` must be False).
    gains, start, goal : as for :func:`~gdmp_jax.hri.simulate`.
    block : loops per kernel instance (a power of 2; one thread each with ``num_warps = block / 32``).
    num_warps : warps per block (Triton).
    interpret : run in Pallas' interpreter (default: unless :func:`fused_available`).
    """
    if config.record:
        raise ValueError("the fused kernel returns metrics only: use simulate with LoopConfig(record=True) for "
                         "trajectories")
    if block < 1 or block & (block - 1):
        raise ValueError(f"block must be a power of 2, got {block}")
    dtype = path.weights.dtype
    gains = default_gains(3) if gains is None else gains
    start = path.start if start is None else jnp.asarray(start, dtype)
    goal = path.goal if goal is None else jnp.asarray(goal, dtype)
    interpret = not fused_available() if interpret is None else bool(interpret)
    constants, table = _path_arrays(path, config, Gains(*(jnp.asarray(g, dtype) for g in gains)), start, goal)

    def run(params: LoopParams) -> LoopMetrics:
        if np.ndim(params.admittance.m) != 1:
            raise ValueError(f"params must have one batch axis, got shape {np.shape(params.admittance.m)}")
        return _run(constants, table, params, config=config, block=block, num_warps=num_warps, interpret=interpret,
                    trembling=bool(np.any(np.asarray(params.human.tremor) > 0)),
                    wandering=bool(np.any(np.asarray(params.human.wander) > 0)))

    return run


def simulate_fused(path: GeometricPath, params: LoopParams, config: LoopConfig = LoopConfig(), **options) -> LoopMetrics:
    """A batch of GDMP closed loops (default guide, ideal robot) by the fused kernel.

    The same loops and metrics as ``jax.vmap(simulate)`` over ``params``, without a
    ``robot``/``guide`` argument and without ``record``.

    Parameters
    ----------
    path : GeometricPath. params : LoopParams with a leading batch axis ``(B,)`` (``target
        (B, 3)``), checked by :func:`~gdmp_jax.hri.validate_params`. config : LoopConfig.
    **options : ``gains, start, goal, block, num_warps, interpret`` of :func:`fused_loops`
        (which repeated calls on one path should use: it builds the path's table once).

    Returns
    -------
    LoopMetrics with every field ``(B,)`` and ``trajectory=None``.
    """
    run = fused_loops(path, config, **options)
    validate_params(params, config)
    return run(params)
