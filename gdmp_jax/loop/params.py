"""Parameters of the closed loop (Sect. 7.2), grouped by role, and their one check.

:class:`LoopParams` groups :class:`Admittance` (m, b of eq. 27), :class:`RobotParams` (t0, tau
of the command path), :class:`Human` (K_h, B_h, tremor, wander, seed) and :class:`TaskParams`
(the intention); every leaf is an array, so a batch is a ``vmap`` away. :class:`LoopConfig`
holds the static settings. :func:`validate_params` is called once, by the public entry of a
run (:func:`gdmp_jax.loop.simulate`, :func:`gdmp_jax.loop.simulate_fused`,
:func:`gdmp_jax.sweep.sweep_loops`, :func:`gdmp_jax.tuning.admittance_objective`); the engines
below it do not check again.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax.path import GeometricPath

__all__ = ["MAX_SPEED", "Admittance", "RobotParams", "Human", "TaskParams", "LoopParams", "LoopConfig", "loop_params",
           "validate_params"]

#: The fastest intention [m/s] :func:`validate_params` takes (a human hand moves below ~3 m/s).
MAX_SPEED = 10.0


class Admittance(NamedTuple):
    """The admittance phase of eq. (27): mass ``m`` [kg] (> 0) and damping ``b`` [N s/m] (> 0)."""

    m: jax.Array
    b: jax.Array


class RobotParams(NamedTuple):
    """The command path of the robot: delay ``t0`` [s] (>= 0) and first-order low-pass ``tau`` [s]
    (>= 0, 0 = none), read by every robot model (:mod:`gdmp_jax.robot`)."""

    t0: jax.Array
    tau: jax.Array


class Human(NamedTuple):
    """The human arm: stiffness ``k_h`` [N/m] and damping ``b_h`` [N s/m] (>= 0), peak ``tremor``
    force per axis [N] (8-12 Hz), peak ``wander`` [m] of a slow drift of the intention off the
    task (0.3 and 0.7 Hz per axis: a hand that errs, as in welding, Sect. 7.4) and the integer
    ``seed`` of both."""

    k_h: jax.Array
    b_h: jax.Array
    tremor: jax.Array
    wander: jax.Array
    seed: jax.Array


class TaskParams(NamedTuple):
    """What the human intends.

    Attributes
    ----------
    target : (3,) the intended point when ``speed == 0`` [m].
    speed : speed of the intention along the path [m/s]; 0 means the fixed ``target``.
    s_start : where the intention and the phase start along the path [m].
    s_stop : where a moving intention stops (Fig. 11c with ``s_stop < s_f``; clipped to s_f) [m].
    s_turn : where a moving intention turns back and returns to ``s = 0`` at the same speed
        (inf: never; the reversal test of Sect. 7.3) [m].
    """

    target: jax.Array
    speed: jax.Array
    s_start: jax.Array
    s_stop: jax.Array
    s_turn: jax.Array


class LoopParams(NamedTuple):
    """Parameters of one closed loop, grouped by role; every leaf is an array, so a batch is a
    ``vmap`` away. A new robot or human model reads (or adds) only its own group."""

    admittance: Admittance
    robot: RobotParams
    human: Human
    task: TaskParams


class LoopConfig(NamedTuple):
    """Static settings of a run (Python values, not traced).

    Attributes
    ----------
    dt : step [s]. duration : simulated time [s]. max_delay : capacity of the delay line [s]
        (every ``t0`` must be <= it). window : averaging window of ``sdot_RMSD`` [s]: an
        exponential moving average of time constant ``window / 2`` (the mean lag of a boxcar of
        length ``window``), so the loop carries O(1) state instead of a window of samples.
    record : also return the trajectories. completion : fraction of ``s_f`` that counts as done.
    goal_radius : distance of the hand from the goal that counts as arrived (``goal_time``) [m].
    force_floor : below this ``||F_h||`` [N] the direction cosine is not counted.
    path_knots : knots of the Hermite table through which the loop reads the scaled path
        (:func:`gdmp_jax.scaling.scaled_path_table`; relative error about 1e-9 at 1,024).
    """

    dt: float = 1e-3
    duration: float = 10.0
    max_delay: float = 0.05
    window: float = 0.5
    record: bool = False
    completion: float = 0.99
    goal_radius: float = 5e-3
    force_floor: float = 0.1
    path_knots: int = 1024



def loop_params(
    path: GeometricPath,
    m=2.0,
    b=17.0,
    t0=0.0,
    tau=0.0,
    k_h=300.0,
    b_h=10.0,
    target=None,
    speed=0.0,
    s_start=0.0,
    s_stop=None,
    tremor=0.0,
    seed=0,
    s_turn=np.inf,
    wander=0.0,
) -> LoopParams:
    """Build (and broadcast to one batch shape) the parameters of closed loops.

    ``target`` defaults to the path's goal, ``s_stop`` to ``s_f``. Scalars and arrays broadcast together; the result
    has leading batch shape equal to the broadcast shape (``target`` gets a trailing ``(3,)``).
    ``TypeError`` for a ``path`` that is not a GeometricPath, ``ValueError`` naming a parameter
    that is None, a string or complex; the ranges are checked by :func:`validate_params`.
    """
    _validation.of_type("path", path, GeometricPath)
    target = path.goal if target is None else target
    s_stop = path.s_f if s_stop is None else s_stop
    scalars = dict(m=m, b=b, t0=t0, tau=tau, k_h=k_h, b_h=b_h, speed=speed, s_start=s_start, s_stop=s_stop, tremor=tremor,
                   s_turn=s_turn, wander=wander)
    for name, value in (*scalars.items(), ("target", target), ("seed", seed)):
        if _validation.not_a_number(value):
            raise ValueError(f"{name} must be numeric (real), got {value!r}")
    concrete = _validation.is_concrete(target, seed, *scalars.values())
    xp = np if concrete else jnp  # NumPy on the host: each eager JAX conversion compiles a program
    dtype = path.weights.dtype
    target = xp.asarray(target, dtype=dtype)
    shape = np.broadcast_shapes(*(np.shape(v) for v in scalars.values()), np.shape(seed), target.shape[:-1])
    v = {k: xp.broadcast_to(xp.asarray(x, dtype=dtype), shape) for k, x in scalars.items()}
    params = LoopParams(
        admittance=Admittance(m=v["m"], b=v["b"]),
        robot=RobotParams(t0=v["t0"], tau=v["tau"]),
        human=Human(k_h=v["k_h"], b_h=v["b_h"], tremor=v["tremor"], wander=v["wander"],
                    seed=xp.broadcast_to(xp.asarray(seed, dtype=xp.int32), shape)),
        task=TaskParams(target=xp.broadcast_to(target, shape + (3,)), speed=v["speed"], s_start=v["s_start"],
                        s_stop=v["s_stop"], s_turn=v["s_turn"]),
    )
    return jax.device_put(params) if concrete else params


def validate_params(params: LoopParams, config: LoopConfig) -> None:
    """Host-side checks of a (batch of) loop parameters; ``ValueError`` naming the argument."""
    adm, rob, hum, task = params
    _validation.loop_parameters(adm.m, adm.b, rob.t0, hum.k_h, hum.b_h)
    for name, value in (("tau", rob.tau), ("speed", task.speed), ("tremor", hum.tremor), ("wander", hum.wander)):
        _validation.positive(name, value, allow_zero=True)
    if np.max(np.asarray(task.speed)) > MAX_SPEED:
        raise ValueError(f"speed={float(np.max(np.asarray(task.speed))):g} m/s: the human's intention moves at most "
                         f"{MAX_SPEED:g} m/s along the path (a hand in co-manipulation stays below 1 m/s)")
    _validation.as_finite("target", task.target)
    _validation.positive("dt", config.dt)
    _validation.positive("duration", config.duration)
    if config.dt > config.duration:
        raise ValueError(f"dt={config.dt:g} s exceeds the duration ({config.duration:g} s)")
    steps = config.duration / config.dt
    if steps > _validation.MAX_STEPS:
        raise ValueError(f"duration={config.duration:g} s at dt={config.dt:g} s is {steps:,.0f} steps per loop, "
                         f"more than {_validation.MAX_STEPS:,}: choose a larger dt")
    m = np.asarray(adm.m, dtype=float)
    rate = float(np.max(np.maximum(np.sqrt(np.asarray(hum.k_h) / m), (np.asarray(adm.b) + np.asarray(hum.b_h)) / m)))
    if config.dt * rate > 1:
        raise ValueError(f"dt={config.dt:g} s is too long for the loop's fastest mode ({rate:.3g} rad/s: "
                         f"sqrt(K_h / m) or (b + B_h) / m): use dt <= {1 / rate:.3g} s")
    t0_max = float(np.max(np.asarray(rob.t0)))
    if t0_max > config.max_delay + 1e-12:
        raise ValueError(f"t0={t0_max:g} exceeds max_delay={config.max_delay:g}: raise LoopConfig.max_delay")
    t0 = np.asarray(rob.t0, dtype=np.float64)
    inexact = (t0 > 0) & (np.abs(t0 / config.dt - np.round(t0 / config.dt)) > 1e-3)  # float32 t0 allowed
    if np.any(t0 > 0) and (config.dt > np.min(t0[t0 > 0]) or np.any(inexact)):
        raise ValueError(
            f"dt={config.dt:g} is too coarse for t0={float(np.min(t0[t0 > 0])):g}: the delay must be a whole "
            "number (>= 1) of steps"
        )
    tau = np.asarray(rob.tau)
    if np.any((tau > 0) & (tau < config.dt)):
        raise ValueError(f"tau must be 0 or >= dt={config.dt:g}, got {float(np.min(tau[tau > 0])):g}")
    if config.window <= 0 or config.window >= config.duration:
        raise ValueError(f"window={config.window:g} must be > 0 and shorter than the run ({config.duration:g} s)")
