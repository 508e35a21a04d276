"""The closed loop fused into one Pallas kernel, for forward sweeps of the GDMP with the ideal robot.

:func:`simulate_fused` runs a batch of GDMP co-manipulation loops with the whole time horizon
inside one ``jax.experimental.pallas`` kernel per block of loops: on the GPU it lowers through
Triton, one loop per thread, its state in registers for all ``n_steps``; elsewhere it runs in
Pallas' interpreter (slow; it is there so the CPU tests check the kernel's arithmetic).

The kernel calls the loop's one step, :func:`gdmp_jax.loop.step.step`, as the scan does
(:mod:`gdmp_jax.loop.scan`, the reference, the CPU path and the path for gradients: the kernel
has no VJP). It plugs in its own pieces: 3-vectors as :class:`~gdmp_jax.loop.vector.Vec3` of
lanes, the path read by 4-wide row gathers (one per 4 columns per lookup), the admittance (27)
on ``(s, s')``, the delay line in rows of device memory and the ideal robot; tremor and wander
are left out statically when no loop of the batch has them.

Memory per loop: the inputs (33 numbers), the delay line ``6 (round(max_delay / dt) + 1)``
numbers in device memory (one row written and one read per step: the only per-step traffic
besides the path table, 1,024 rows of 128 bytes in float32 that stay in the caches) and 16
outputs. :func:`fused_loops` builds the path's table once for any number of batches.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax.hermite import hermite_weights
from gdmp_jax.loop.human import HumanModel, human_force, tremor_phases, wander_phases
from gdmp_jax.loop.metrics import LoopMetrics, Sums, finish_metrics, initial_sums, step_counts
from gdmp_jax.loop.params import Human, LoopConfig, LoopParams, TaskParams, validate_params
from gdmp_jax.loop.step import LoopState, StepParts, path_reference, step
from gdmp_jax.loop.vector import Vec3
from gdmp_jax.path import GeometricPath
from gdmp_jax.primitives.timing import admittance_update
from gdmp_jax.robot.tracking import CommandPath, delay_steps, low_pass
from gdmp_jax.scaling import Gains, default_gains, scaled_path_table, scaling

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


class _Phase(NamedTuple):
    """The kernel's admittance state ``(s, s')``; ``xddot`` (eq. 27's ``s''``) lives within a
    step only (None in the loop's carry)."""

    x: jax.Array
    xdot: jax.Array
    xddot: jax.Array | None = None


class _Block(NamedTuple):
    """What the kernel reads for its block of loops: the path's constants and the loops' rows."""

    s_f: jax.Array
    goal: Vec3
    alpha: Vec3
    stiffness: Vec3
    m: jax.Array
    b: jax.Array
    lag: jax.Array
    tau: jax.Array
    y0: Vec3
    human: HumanModel


def _read_block(c_ref, p_ref, cols, trembling: bool, wandering: bool) -> _Block:
    """The block's inputs: constants ``c_ref`` (s_f, goal, alpha, alpha beta) and rows of ``p_ref``."""

    def row(name):
        return p_ref[_ROW[name], cols]

    def rows(prefix, n):  # one Vec3 of axes per frequency
        return tuple(Vec3(*(row(f"{prefix}_{f}{a}") for a in range(3))) for f in range(n))

    s_f = c_ref[0]
    goal, alpha, stiffness = (Vec3(*(c_ref[1 + 3 * g + a] for a in range(3))) for g in range(3))
    m, b, k_h, b_h, tremor, wander, speed = (row(n) for n in ("m", "b", "k_h", "b_h", "tremor", "wander", "speed"))
    task = TaskParams(target=Vec3(*(row(f"target_{a}") for a in range(3))), speed=speed, s_start=row("s_start"),
                      s_stop=row("s_stop"), s_turn=row("s_turn"))
    lag, tau = row("lag").astype(jnp.int32), row("tau")
    human = HumanModel(human=Human(k_h=k_h, b_h=b_h, tremor=tremor, wander=wander, seed=None), task=task, s_f=s_f,
                       moving=speed > 0, tremor_phases=rows("tremor_phase", 3) if trembling else None,
                       wander_phases=rows("wander_phase", 2) if wandering else None)
    return _Block(s_f=s_f, goal=goal, alpha=alpha, stiffness=stiffness, m=m, b=b, lag=lag, tau=tau,
                  y0=Vec3(*(row(f"y0_{a}") for a in range(3))), human=human)


def _delay_line(buf_ref, cols, lanes, capacity: int, k, lag, direct, values):
    """The delay line in device memory: write ``values`` (6 per lane) at row ``k + 1`` of each
    ring, read them ``lag`` rows back (``direct``: no delay, the values themselves)."""
    index = (k + 1) % capacity
    back = (index - lag + capacity) % capacity
    delayed = []
    for a, value in enumerate(values):
        buf_ref[a * capacity + index, cols] = value
        delayed.append(jnp.where(direct, value, buf_ref[a * capacity + back, lanes]))
    return delayed


def _loop_kernel(c_ref, p_ref, tab_ref, out_ref, buf_ref, *, config: LoopConfig, block: int, n_knots: int,
                 trembling: bool, wandering: bool):
    """One block of ``block`` loops, every step of the horizon (see the module docstring);
    ``trembling``/``wandering``: whether any loop of the batch has tremor/wander."""
    from jax.experimental import pallas as pl  # here, not at import: Pallas costs 0.6 s to import

    counts = step_counts(config)
    capacity = _capacity(config)
    dt, dtype = config.dt, out_ref.dtype
    i = pl.program_id(0)
    cols = pl.ds(i * block, block)
    lanes = i * block + jnp.arange(block, dtype=jnp.int32)
    blk = _read_block(c_ref, p_ref, cols, trembling, wandering)
    zero = jnp.zeros((block,), dtype)
    direct = blk.lag == 0

    def gather4(j, c):  # a (block, 4) gather: one vector load per lane (4x fewer L1 wavefronts)
        group = tab_ref[j[:, None], c + jnp.arange(4, dtype=jnp.int32)[None, :]]
        return [jnp.squeeze(v, 1) for v in jnp.split(group, 4, axis=1)]

    def lookup(s, order):
        values = _lookup(gather4, n_knots, blk.s_f, s, range(3 * (order + 1)))
        return tuple(Vec3(*values[3 * d: 3 * d + 3]) for d in range(order + 1))

    def fill(r, carry):  # the delay line starts at rest at y0 (CommandPath.init)
        for a in range(3):
            buf_ref[a * capacity + r, cols] = blk.y0[a]
            buf_ref[(3 + a) * capacity + r, cols] = zero
        return carry

    jax.lax.fori_loop(jnp.int32(0), jnp.int32(capacity), fill, 0)

    parts = StepParts(
        reference=path_reference(lookup, blk.stiffness, blk.alpha), phase=lambda phase: phase,
        advance=lambda phase, inputs, f_r: _Phase(*admittance_update(phase.x, phase.xdot, f_r, blk.m, blk.b, blk.s_f,
                                                                     dt)),
        output=lambda hand: hand, command=None,
        force=lambda t, y_m, ydot_m: human_force(blk.human, lookup, t, y_m, ydot_m), m=blk.m, goal=blk.goal,
        x_done=config.completion * blk.s_f, x_goal=jnp.clip(blk.human.task.s_stop / blk.s_f, 1e-9, 1.0) * blk.s_f,
        s_init=None, force_gain=None, dt=dt)  # S(0) = 0: the loop starts on its reference, at rest

    def body(k, state: LoopState):
        def command(hand, y, ydot, force):  # the command path; the ideal robot's hand is the command
            delayed = _delay_line(buf_ref, cols, lanes, capacity, k, blk.lag, direct, (*y, *ydot))
            filtered = [low_pass(hand[0][a], delayed[a], delayed[3 + a], blk.tau, dt) for a in range(3)]
            return Vec3(*(p for p, _ in filtered)), Vec3(*(v for _, v in filtered))

        new, _ = step(state, k, k.astype(dtype) * dt, parts._replace(command=command), config, counts)
        return new._replace(law=new.law._replace(xddot=None))

    rest = Vec3(zero, zero, zero)
    init = LoopState(law=_Phase(jnp.clip(blk.human.task.s_start, 0.0, blk.s_f), zero), y=blk.y0, ydot=rest,
                     robot=(blk.y0, rest), sdot_average=zero, energy_in=zero,
                     sums=initial_sums(zero, config, zero + 1.0))
    final = jax.lax.fori_loop(jnp.int32(0), jnp.int32(counts.n_steps), body, init)
    for r, value in enumerate((*final.sums, final.law.x)):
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
    tremor = jax.vmap(lambda h: tremor_phases(h, dtype))(params.human).reshape(-1, 9)
    wander = jax.vmap(lambda h: wander_phases(h, dtype))(params.human).reshape(-1, 6)
    adm, rob, hum, task = params
    rows = [adm.m, adm.b, hum.k_h, hum.b_h, hum.tremor, hum.wander, *task.target.T, task.speed, task.s_start,
            task.s_stop, task.s_turn, delay_steps(rob.t0, config.dt).astype(dtype), rob.tau, *y0.T, *tremor.T,
            *wander.T]
    return jnp.stack([jnp.asarray(r, dtype) for r in rows])
@functools.partial(jax.jit, static_argnames=("config", "block", "num_warps", "interpret", "trembling", "wandering"))
def _run(constants, table, params, *, config: LoopConfig, block: int, num_warps: int, interpret: bool,
         trembling: bool = True, wandering: bool = True):
    from jax.experimental import pallas as pl

    inputs = _loop_inputs(params, table, constants[0], config)
    total = inputs.shape[1]
    padded = -(-total // block) * block
    inputs = jnp.concatenate([inputs, jnp.repeat(inputs[:, -1:], padded - total, axis=1)], axis=1)
    capacity = _capacity(config)
    kernel = functools.partial(_loop_kernel, config=config, block=block, n_knots=config.path_knots,
                               trembling=trembling, wandering=wandering)
    out, _ = pl.pallas_call(
        kernel,
        out_shape=(jax.ShapeDtypeStruct((len(Sums._fields) + 1, padded), inputs.dtype),
                   jax.ShapeDtypeStruct((6 * capacity, padded), inputs.dtype)),
        grid=(padded // block,),
        name="gdmp_fused_loop",
        interpret=interpret,
        compiler_params=None if interpret else _triton_params(num_warps),
    )(constants, inputs, table)
    sums = Sums(*out[:-1, :total])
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
    gains, start, goal : as for :func:`~gdmp_jax.loop.simulate`.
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
        (B, 3)``), checked by :func:`~gdmp_jax.loop.validate_params`. config : LoopConfig.
    **options : ``gains, start, goal, block, num_warps, interpret`` of :func:`fused_loops`
        (which repeated calls on one path should use: it builds the path's table once).

    Returns
    -------
    LoopMetrics with every field ``(B,)`` and ``trajectory=None``.
    """
    run = fused_loops(path, config, **options)
    validate_params(params, config)
    return run(params)
