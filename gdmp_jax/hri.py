"""Human-in-the-loop co-manipulation along a GDMP (Sect. 6-7): the closed loop and its metrics.

One step of the loop (semi-implicit Euler, step ``dt``):

1. the robot reports its hand position and velocity ``y_m, y_m'`` (:mod:`gdmp_jax.robot`; every
   robot receives its command through the delay ``t0`` and the low-pass ``tau``);
2. the human pushes ``F_h = K_h (x_h - y_m) + B_h (x_h' - y_m') + tremor``, toward an
   intention ``x_h``: a fixed point (Fig. 11c, "stop at a point") or a point moving along the
   scaled path at a chosen speed (Fig. 11a, b);
3. the admittance phase (eq. 27) ``m s'' + b s' = F_r = y_eta*'(s)^T F_h``
   (:func:`gdmp_jax.primitives.timing.admittance_update`);
4. the HIL transformation system (eq. 28), ``F_h`` entering as an acceleration
   (:func:`gdmp_jax.primitives.acceleration`, the one transformation system of every primitive);
5. the robot receives the new ``y``.

The ends of the path stop the phase without injecting energy: at ``s = 0`` or ``s = s_f`` an
outward ``s''`` is set to 0, and after the step ``s`` is clamped with the outward part of
``s'`` removed (an inelastic stop: kinetic energy ``m s'^2 / 2`` can only be taken out).

Everything is a pure function of arrays: :func:`simulate` ``jit``s and ``vmap``s over
:class:`LoopParams`, grouped by role: :class:`Admittance` (m, b), :class:`RobotParams` (t0, tau),
:class:`Human` (K_h, B_h, tremor, wander, seed) and :class:`TaskParams` (the intention). Metrics are accumulated
in the scan carry, so memory is O(1) per loop unless ``record=True``.

The passivity residual is ``max_t [S(t) - S(0) - int_0^t P_T dt]`` with the storage function
(32), ``S = 1/2 e'^T e' + 1/2 e^T A B e + 1/2 m s'^2`` for ``e = y - g - E (y*(s) - g_r)``
(eq. 30), and the port power ``P_T = y_m'^T F_h``. For the ideal robot (33)-(37) give
``S' - P_T = -e'^T A e' - b s'^2 <= 0``, so the residual is 0 up to the integration error;
with a delay it can grow.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax.dmp import Gains, default_gains, scaled_path_table, scaling
from gdmp_jax.hermite import interpolate
from gdmp_jax.path import GeometricPath
from gdmp_jax.primitives._base import LawInputs, PhaseState, Reference, TimingLaw, acceleration
from gdmp_jax.primitives._guide import Guide
from gdmp_jax.primitives.timing import admittance
from gdmp_jax.robot.tracking import CommandPath

__all__ = [
    "Admittance", "RobotParams", "Human", "TaskParams", "LoopParams", "LoopConfig", "Guide", "LoopMetrics", "LoopRecord",
    "loop_params", "simulate", "validate_params",
]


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
    """Static settings of :func:`simulate` (Python values, not traced).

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
        (:func:`gdmp_jax.dmp.scaled_path_table`; relative error about 1e-9 at 1,024).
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


class LoopMetrics(NamedTuple):
    """Metrics of one closed loop (Sect. 7.2); scalars unless recorded.

    cos_theta_rms : rms of the cosine between F_h and the path tangent.
    sdot_rmsd : rms of ``sdot`` minus its moving average (see ``LoopConfig.window``).
    effort : mean ``||F_h||`` [N]. effort_lateral : mean ``||F_h|| - |F_r|`` [N].
    tracking_error : mean ``||y - y_m||`` [m]. path_error_max : max distance of the hand from
    the scaled path point ``y_ref(s)`` [m]. power_mean : mean ``P_r = F_r sdot`` [W].
    completion_time : first time ``s >= completion s_f`` (``duration`` if never) [s].
    progress_lag : ``int (s_goal - s)^+ / s_goal dt`` with ``s_goal = min(s_stop, s_f)``, a smooth
        (differentiable) stand-in for the completion time [s].
    sdot_tail_rms : rms of ``sdot`` over the last quarter of the run (oscillation) [m/s].
    sdot_peak : max ``|sdot|`` [m/s]. passivity_residual : see the module docstring [J/kg].
    goal_time : first time the hand is within ``LoopConfig.goal_radius`` of the goal (``duration``
    if never) [s]: the completion of the task whatever the phase means.
    s_final : the final phase [m]. finite : no NaN or inf anywhere in the run or in any metric.
    trajectory : LoopRecord of arrays ``(n_steps, ...)`` with ``LoopConfig(record=True)``, else None.
    """

    cos_theta_rms: jax.Array
    sdot_rmsd: jax.Array
    effort: jax.Array
    effort_lateral: jax.Array
    tracking_error: jax.Array
    path_error_max: jax.Array
    power_mean: jax.Array
    completion_time: jax.Array
    progress_lag: jax.Array
    sdot_tail_rms: jax.Array
    sdot_peak: jax.Array
    passivity_residual: jax.Array
    goal_time: jax.Array
    s_final: jax.Array
    finite: jax.Array
    trajectory: "LoopRecord | None"


class LoopRecord(NamedTuple):
    """One recorded loop, every field ``(n_steps, ...)``: time, phase and its rate, GDMP output
    ``y``, robot hand ``y_m``, human force, its tangential part ``F_r``, ``P_r = F_r sdot`` and the
    running passivity residual."""

    t: jax.Array
    s: jax.Array
    sdot: jax.Array
    y: jax.Array
    y_m: jax.Array
    force: jax.Array
    f_r: jax.Array
    power: jax.Array
    residual: jax.Array


class _Sums(NamedTuple):
    """Running sums and extrema of the metrics (the scan carry's metric part)."""

    cos2: jax.Array
    cos_n: jax.Array
    rmsd2: jax.Array
    effort: jax.Array
    lateral: jax.Array
    track: jax.Array
    path_err: jax.Array
    power: jax.Array
    done: jax.Array
    lag: jax.Array
    tail2: jax.Array
    peak: jax.Array
    residual: jax.Array
    goal: jax.Array
    finite: jax.Array


class _Carry(NamedTuple):
    """The scan carry: the timing law's state, TS state, robot state, the ``sdot`` average, the
    energy put in, ``S(0)`` and the sums (the reference is evaluated from the phase each step)."""

    law: object
    y: jax.Array
    ydot: jax.Array
    robot: object
    sdot_average: jax.Array
    energy_in: jax.Array
    s_init: jax.Array
    sums: _Sums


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
    """
    target = path.goal if target is None else target
    s_stop = path.s_f if s_stop is None else s_stop
    scalars = dict(m=m, b=b, t0=t0, tau=tau, k_h=k_h, b_h=b_h, speed=speed, s_start=s_start, s_stop=s_stop, tremor=tremor,
                   s_turn=s_turn, wander=wander)
    target = jnp.asarray(target, dtype=path.weights.dtype)
    shape = jnp.broadcast_shapes(*(jnp.shape(v) for v in scalars.values()), jnp.shape(seed), target.shape[:-1])
    v = {k: jnp.broadcast_to(jnp.asarray(x, dtype=path.weights.dtype), shape) for k, x in scalars.items()}
    return LoopParams(
        admittance=Admittance(m=v["m"], b=v["b"]),
        robot=RobotParams(t0=v["t0"], tau=v["tau"]),
        human=Human(k_h=v["k_h"], b_h=v["b_h"], tremor=v["tremor"], wander=v["wander"],
                    seed=jnp.broadcast_to(jnp.asarray(seed, dtype=jnp.int32), shape)),
        task=TaskParams(target=jnp.broadcast_to(target, shape + (3,)), speed=v["speed"], s_start=v["s_start"],
                        s_stop=v["s_stop"], s_turn=v["s_turn"]),
    )


def validate_params(params: LoopParams, config: LoopConfig) -> None:
    """Host-side checks of a (batch of) loop parameters; ``ValueError`` naming the argument."""
    adm, rob, hum, task = params
    _validation.loop_parameters(adm.m, adm.b, rob.t0, hum.k_h, hum.b_h)
    for name, value in (("tau", rob.tau), ("speed", task.speed), ("tremor", hum.tremor), ("wander", hum.wander)):
        _validation.positive(name, value, allow_zero=True)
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


#: Frequencies [Hz] of the tremor's three sinusoids and of the wander's two, per axis.
TREMOR_HZ = (8.0, 10.0, 12.0)
WANDER_HZ = (0.3, 0.7)


def _seeded_phases(key, n_frequencies: int, dtype):
    """Phases ``(n_frequencies, 3 axes)`` in [0, 2 pi), drawn in float32 whatever ``dtype``, so
    that a float32 and a float64 loop meet the same human."""
    return jax.random.uniform(key, (n_frequencies, 3), maxval=2 * jnp.pi, dtype=jnp.float32).astype(dtype)


def _tremor_phases(human: Human, dtype):
    """Seeded phases ``(3 frequencies, 3 axes)`` of the tremor, drawn once per loop."""
    return _seeded_phases(jax.random.key(human.seed), len(TREMOR_HZ), dtype)


def _wander_phases(human: Human, dtype):
    """Seeded phases ``(2 frequencies, 3 axes)`` of the wander (the seed's second stream)."""
    return _seeded_phases(jax.random.fold_in(jax.random.key(human.seed), 1), len(WANDER_HZ), dtype)


def wander_wave(phases, t):
    """The wander's shape and its rate at ``t``: per axis, the mean of two sinusoids of
    :data:`WANDER_HZ` with seeded ``phases`` (one row per frequency, (2, ...)); scale by the
    peak ``wander`` [m]. Elementwise over the rows' shape (the fused kernel calls it per axis)."""
    omega = [2 * np.pi * f for f in WANDER_HZ]
    wave = sum(jnp.sin(w * t + p) for w, p in zip(omega, phases)) / 2.0
    rate = sum(w * jnp.cos(w * t + p) for w, p in zip(omega, phases)) / 2.0
    return wave, rate


def tremor_wave(phases, t):
    """The tremor's shape at ``t``: per axis, the mean of three sinusoids of :data:`TREMOR_HZ`
    with seeded ``phases`` (one row per frequency, (3, ...)); scale by the peak ``tremor`` [N]."""
    return sum(jnp.sin(2 * np.pi * f * t + p) for f, p in zip(TREMOR_HZ, phases)) / 3.0


def intention_phase(task: TaskParams, s_f, t):
    """Where a moving intention is along the path at ``t``, ``s_h``, and its rate ``s_h'``
    (elementwise over the task's fields): from ``s_start`` at ``speed`` to ``s_stop`` (clipped to
    ``[0, s_f]``), or back to 0 from ``s_turn``."""
    s_end = jnp.clip(task.s_stop, 0.0, s_f)
    speed = jnp.where(task.speed > 0, task.speed, 1.0)
    turns = task.s_turn < s_end
    turn = jnp.minimum(task.s_turn, s_end)
    t_turn = jnp.maximum(turn - task.s_start, 0.0) / speed
    back = turns & (t >= t_turn)
    s_h = jnp.where(back, jnp.maximum(turn - speed * (t - t_turn), 0.0), jnp.minimum(task.s_start + speed * t, s_end))
    rate = jnp.where(back, jnp.where(s_h > 0, -speed, 0.0), jnp.where(s_h < s_end, speed, 0.0))
    return s_h, rate


class StepCounts(NamedTuple):
    """What :class:`LoopConfig` implies for the scan: ``n_steps``, the first step of the tail
    (the last quarter, ``sdot_tail_rms``) and the per-step gain of the ``sdot`` average."""

    n_steps: int
    tail_from: int
    smoothing: float


def step_counts(config: LoopConfig) -> StepCounts:
    """The :class:`StepCounts` of ``config``."""
    n_steps = int(round(config.duration / config.dt))
    return StepCounts(n_steps, n_steps - n_steps // 4, float(-np.expm1(-config.dt / (0.5 * config.window))))


def finish_metrics(sums: _Sums, s_final, config: LoopConfig, trajectory=None) -> LoopMetrics:
    """The metrics of a loop from its running sums at the end (shared by :func:`simulate` and
    the fused kernel, :mod:`gdmp_jax.fused_loop`; elementwise over a batch)."""
    n_steps, tail_from, _ = step_counts(config)
    n = jnp.asarray(n_steps, sums.cos2.dtype)
    m = sums
    metrics = LoopMetrics(
        cos_theta_rms=jnp.sqrt(m.cos2 / jnp.maximum(m.cos_n, 1.0)),
        sdot_rmsd=jnp.sqrt(m.rmsd2 / n),
        effort=m.effort / n,
        effort_lateral=m.lateral / n,
        tracking_error=m.track / n,
        path_error_max=m.path_err,
        power_mean=m.power / n,
        completion_time=m.done,
        progress_lag=m.lag * jnp.asarray(config.dt, n.dtype),
        sdot_tail_rms=jnp.sqrt(m.tail2 / (n_steps - tail_from)),
        sdot_peak=m.peak,
        passivity_residual=m.residual,
        goal_time=m.goal,
        s_final=s_final,
        finite=m.finite,
        trajectory=trajectory,
    )
    finite = m.finite
    for name in LoopMetrics._fields:
        if name not in ("finite", "trajectory"):
            finite = finite & jnp.isfinite(getattr(metrics, name))
    return metrics._replace(finite=finite)


def simulate(
    path: GeometricPath,
    params: LoopParams,
    config: LoopConfig = LoopConfig(),
    *,
    gains: Gains | None = None,
    start=None,
    goal=None,
    robot=None,
    remat: bool = False,
    guide: Callable[[LoopParams], Guide] | None = None,
) -> LoopMetrics:
    """Run one human-in-the-loop closed loop and return its metrics (``vmap`` for batches).

    Parameters
    ----------
    path : GeometricPath. params : LoopParams of ONE loop (scalar fields, ``target (3,)``).
    config : LoopConfig (static). gains : TS gains (default alpha = 40, beta = 10).
    start, goal : the scaled task (default: the demonstrated one, eta = 1).
    robot : a robot model (:mod:`gdmp_jax.robot`; default the ideal robot). Every robot runs
        behind :class:`~gdmp_jax.robot.tracking.CommandPath`: the GDMP output reaches it delayed by
        ``params.robot.t0`` and low-passed by ``params.robot.tau`` (Sect. 7.2).
    remat : rematerialise the step in reverse mode (``jax.checkpoint``): gradients through long
        loops then store only the carry per step.
    guide : ``LoopParams -> Guide``: another primitive and timing law to guide the hand
        (:mod:`gdmp_jax.guides`); default the GDMP of ``path`` under the admittance (27).

    Returns
    -------
    LoopMetrics.

    Raises
    ------
    ValueError
        For concrete parameters out of range (see :func:`validate_params`).
    """
    if _validation.is_concrete(params):
        validate_params(params, config)
    dtype = path.weights.dtype
    gains = default_gains(3) if gains is None else gains
    start = path.start if start is None else jnp.asarray(start, dtype)
    goal = path.goal if goal is None else jnp.asarray(goal, dtype)
    eta = scaling(path, start, goal)
    adm, human, task = params.admittance, params.human, params.task
    dt = jnp.asarray(config.dt, dtype)
    n_steps, tail_from, smoothing = step_counts(config)
    s_f = path.s_f
    robot = CommandPath(robot, config.max_delay, config.dt)

    table = scaled_path_table(path, eta, goal, config.path_knots)

    def scaled(s, order):
        return tuple(jnp.split(interpolate(table, s), 3, axis=-1)[: order + 1])

    s0 = jnp.clip(task.s_start, 0.0, s_f)
    if guide is None:  # the GDMP: its scaled path from the table, the admittance of eq. (27)
        ab = gains.alpha * gains.beta

        def path_reference(phase: PhaseState) -> Reference:
            y_ref, dy, ddy = scaled(phase.x, 2)
            return Reference(y=y_ref, ydot=dy * phase.xdot, yddot=ddy * phase.xdot**2, stiffness=ab,
                             damping=gains.alpha, tangent=dy)

        the_guide = Guide(reference=path_reference, law=admittance(adm.m, adm.b, s_f, s0), x_end=s_f)
    else:
        the_guide = guide(params)
    law, x_end = the_guide.law, the_guide.x_end
    x_goal = jnp.clip(task.s_stop / s_f, 1e-9, 1.0) * x_end  # the intention's end, on the guide's phase

    def reference(phase: PhaseState) -> Reference:
        return the_guide.reference(phase._replace(xddot=jnp.zeros_like(phase.xddot)))

    def intention(t):
        """The intention moves along the scaled path to ``s_stop`` (or turns back at ``s_turn``)."""
        s_h, rate = intention_phase(task, s_f, t)
        point, slope = scaled(s_h, 1)
        moving = task.speed > 0
        drift, drift_rate = wander_wave(wander_phases, t)
        return (jnp.where(moving, point, task.target) + human.wander * drift,
                jnp.where(moving, slope * rate, 0.0) + human.wander * drift_rate)

    def storage(ref: Reference, xdot, y, ydot):
        """Eq. (32): ``1/2 e'^T e' + 1/2 e^T K e + 1/2 m xdot^2`` for ``e = y - y_ref``."""
        e, edot = y - ref.y, ydot - ref.ydot
        return 0.5 * edot @ edot + 0.5 * e @ (ref.stiffness * e) + 0.5 * adm.m * xdot**2

    zero = jnp.zeros((), dtype)
    phases = _tremor_phases(human, dtype)
    wander_phases = _wander_phases(human, dtype)
    state0 = law.init()
    phase0 = law.phase(state0)
    ref0 = reference(phase0)
    y0 = ref0.y if the_guide.initial is None else jnp.asarray(the_guide.initial, dtype)
    sums0 = _Sums(*([zero] * 8), done=jnp.asarray(config.duration, dtype), lag=zero, tail2=zero, peak=zero, residual=zero,
                  goal=jnp.asarray(config.duration, dtype), finite=jnp.asarray(True))
    init = _Carry(law=state0, y=y0, ydot=ref0.ydot, robot=robot.init(y0, params), sdot_average=zero,
                  energy_in=zero, s_init=storage(ref0, phase0.xdot, y0, ref0.ydot), sums=sums0)

    def step(c: _Carry, k):
        t = k * dt
        # the robot may compute in its own precision (MJX's model is float64 under x64): the
        # loop reads its hand in the loop's dtype, so a float32 loop stays float32
        y_m, ydot_m = (jnp.asarray(v, dtype) for v in robot.output(c.robot, params))
        x_h, xdot_h = intention(t)
        force = human.k_h * (x_h - y_m) + human.b_h * (xdot_h - ydot_m) + human.tremor * tremor_wave(phases, t)
        phase = law.phase(c.law)
        ref = reference(phase)  # the reference at the current phase (evaluated once per step)
        xdot = phase.xdot
        # The passivity residual S(t) - S(0) - int_0^t P_T at the step's start (eq. 29, 32).
        residual = storage(ref, xdot, c.y, c.ydot) - c.s_init - c.energy_in
        f_r = ref.tangent @ force
        new_law = law.step(c.law, LawInputs(t=t, y=c.y, ydot=c.ydot, reference=ref, force=force), dt)
        new_phase = law.phase(new_law)
        # Eq. (28): the transformation system with the human force, at this step's phase
        # acceleration (for the admittance, the s'' of eq. 27 from this step's force).
        ts_ref = ref._replace(yddot=ref.yddot + ref.tangent * new_phase.xddot)
        new_ydot = c.ydot + dt * acceleration(ts_ref, c.y, c.ydot, the_guide.force_gain * force)
        new_y = c.y + dt * new_ydot
        new_robot = robot.step(c.robot, params, new_y, new_ydot, force)
        new_x, new_xdot = new_phase.x, new_phase.xdot

        # Metrics.
        norm_f = jnp.linalg.norm(force)
        tangent = ref.tangent / jnp.maximum(jnp.linalg.norm(ref.tangent), 1e-12)
        counted = norm_f > config.force_floor
        cos = jnp.where(counted, tangent @ force / jnp.where(counted, norm_f, 1.0), 0.0)
        average = c.sdot_average + smoothing * (new_xdot - c.sdot_average)
        energy_in = c.energy_in + dt * (ydot_m @ force)
        m = c.sums
        in_tail = k >= tail_from
        at_goal = jnp.linalg.norm(y_m - goal) <= config.goal_radius
        sums = _Sums(
            cos2=m.cos2 + cos**2, cos_n=m.cos_n + counted, rmsd2=m.rmsd2 + (new_xdot - average) ** 2,
            effort=m.effort + norm_f, lateral=m.lateral + norm_f - jnp.abs(f_r),
            track=m.track + jnp.linalg.norm(c.y - y_m),
            path_err=jnp.maximum(m.path_err, jnp.linalg.norm(y_m - ref.y)),
            power=m.power + f_r * xdot,
            done=jnp.where((m.done >= config.duration) & (new_x >= config.completion * x_end), t + dt, m.done),
            lag=m.lag + jnp.maximum(x_goal - new_x, 0.0) / x_goal,
            tail2=m.tail2 + jnp.where(in_tail, new_xdot**2, 0.0), peak=jnp.maximum(m.peak, jnp.abs(new_xdot)),
            residual=jnp.maximum(m.residual, residual),
            goal=jnp.where((m.goal >= config.duration) & at_goal, t, m.goal),
            finite=m.finite & jnp.all(jnp.isfinite(new_y)) & jnp.isfinite(new_xdot),
        )
        carry = _Carry(law=new_law, y=new_y, ydot=new_ydot, robot=new_robot,
                       sdot_average=average, energy_in=energy_in, s_init=c.s_init, sums=sums)
        record = None
        if config.record:
            record = LoopRecord(t=t + dt, s=new_x, sdot=new_xdot, y=new_y, y_m=y_m, force=force, f_r=f_r,
                                power=f_r * xdot, residual=residual)  # residual: at t
        return carry, record

    final, trajectory = jax.lax.scan(jax.checkpoint(step) if remat else step, init, jnp.arange(n_steps))
    return finish_metrics(final.sums, law.phase(final.law).x, config, trajectory)
