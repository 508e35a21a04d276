"""One step of the human-in-the-loop closed loop (Sect. 6-7), written once for both engines.

One step (semi-implicit Euler, step ``dt``):

1. the robot reports its hand ``y_m, y_m'`` (every robot behind the command path: the delay
   ``t0`` and the low-pass ``tau`` of Sect. 7.2);
2. the human pushes ``F_h`` (:func:`gdmp_jax.loop.human.human_force`);
3. the phase law steps: for the GDMP the admittance (27) ``m s'' + b s' = F_r = y*'(s)^T F_h``
   with inelastic end stops (:func:`gdmp_jax.primitives.timing.admittance_update`);
4. the HIL transformation system (28), ``F_h`` entering as an acceleration
   (:func:`gdmp_jax.primitives.acceleration`), at this step's phase acceleration;
5. the new ``y, y'`` go down the command path to the robot;
6. the metric sums are updated (:func:`gdmp_jax.loop.metrics.accumulate`).

The passivity residual is ``max_t [S(t) - S(0) - int_0^t P_T dt]`` with the storage function
(32), ``S = 1/2 e'^T e' + 1/2 e^T K e + 1/2 m s'^2`` for ``e = y - y_ref`` (eq. 30) and the
port power ``P_T = y_m'^T F_h``. For the ideal robot (33)-(37) give ``S' - P_T = -e'^T D e' -
b s'^2 <= 0``, so the residual is 0 up to the integration error; a delay can make it grow.

What differs between the engines is injected through :class:`StepParts`: how the path is
read (a Hermite table by :func:`gdmp_jax.hermite.interpolate` in the scan, 4-wide row gathers in
the kernel), the phase law (any :class:`~gdmp_jax.primitives.Guide`'s in the scan), the command
path and robot (a carry ring buffer and any robot in the scan, rows of device memory and the
ideal robot in the kernel) and the 3-vectors (:mod:`gdmp_jax.loop.vector`).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from gdmp_jax.loop import vector
from gdmp_jax.loop.metrics import LoopRecord, Sample, StepCounts, Sums, accumulate
from gdmp_jax.loop.params import LoopConfig
from gdmp_jax.primitives._base import LawInputs, PhaseState, Reference, acceleration

__all__ = ["LoopState", "StepParts", "path_reference", "storage", "step"]


class LoopState(NamedTuple):
    """The loop's state between steps: the phase law's state, the transformation system's
    ``y, y'``, the robot's state (its command path's included), the ``x'`` average, the energy
    put in by the human and the metric sums."""

    law: object
    y: object
    ydot: object
    robot: object
    sdot_average: jax.Array
    energy_in: jax.Array
    sums: Sums


class StepParts(NamedTuple):
    """What an engine plugs into :func:`step` (3-vectors are ``(3,)`` arrays or ``Vec3``).

    Attributes
    ----------
    reference : ``PhaseState -> Reference`` at ``xddot = 0`` (the step adds ``tangent x''``).
    phase : ``law state -> PhaseState``.
    advance : ``(law state, LawInputs, F_r) -> law state``, the phase law over ``dt``.
    output : ``robot state -> (y_m, y_m')``. command : ``(robot state, y, y', F_h) -> robot state``.
    force : ``(t, y_m, y_m') -> F_h``, the human.
    m : admittance mass (the storage function 32). goal : the task's goal (3-vector).
    x_done : ``completion * x_end``. x_goal : the intention's end on the phase.
    s_init : ``S(0)`` (None: 0, a loop that starts on its reference at rest).
    force_gain : the share of ``F_h`` in eq. (28) (None: 1).
    dt : step [s].
    """

    reference: Callable
    phase: Callable
    advance: Callable
    output: Callable
    command: Callable
    force: Callable
    m: jax.Array
    goal: object
    x_done: jax.Array
    x_goal: jax.Array
    s_init: jax.Array | None
    force_gain: object
    dt: object


def path_reference(lookup: Callable, stiffness, damping) -> Callable:
    """The GDMP's reference ``PhaseState -> Reference`` on its scaled path: ``y*(s)``,
    ``y*' s'``, ``y*'' s'^2`` (eq. 28 at ``s'' = 0``), gains ``K = alpha beta``, ``D = alpha``.

    ``lookup(s, order)`` returns ``y*(s)`` and its first ``order`` derivatives in ``s``."""

    def reference(phase: PhaseState) -> Reference:
        y_ref, dy, ddy = lookup(phase.x, 2)
        return Reference(y=y_ref, ydot=dy * phase.xdot, yddot=ddy * phase.xdot**2, stiffness=stiffness,
                         damping=damping, tangent=dy)

    return reference


def storage(ref: Reference, m, xdot, y, ydot):
    """Eq. (32): ``1/2 e'^T e' + 1/2 e^T K e + 1/2 m x'^2`` for ``e = y - y_ref``."""
    e, edot = y - ref.y, ydot - ref.ydot
    return vector.scaled_dot(0.5, edot, edot) + vector.scaled_dot(0.5, e, ref.stiffness * e) + 0.5 * m * xdot**2


def step(state: LoopState, k, t, parts: StepParts, config: LoopConfig, counts: StepCounts):
    """One step of the closed loop (see the module docstring).

    Parameters
    ----------
    state : LoopState at ``t``. k : step index. t : ``k dt`` [s]. parts : StepParts.
    config : LoopConfig (static). counts : StepCounts of ``config``.

    Returns
    -------
    (LoopState at ``t + dt``, LoopRecord of the step if ``config.record`` else None).
    """
    dt = parts.dt
    y, ydot = state.y, state.ydot
    y_m, ydot_m = parts.output(state.robot)
    force = parts.force(t, y_m, ydot_m)
    phase = parts.phase(state.law)
    ref = parts.reference(phase)  # the reference at the current phase (evaluated once per step)
    xdot = phase.xdot
    stored = storage(ref, parts.m, xdot, y, ydot)  # S(t) - S(0) - int_0^t P_T: the residual (eq. 29, 32)
    residual = stored - state.energy_in if parts.s_init is None else stored - parts.s_init - state.energy_in
    f_r = ref.tangent @ force
    new_law = parts.advance(state.law, LawInputs(t=t, y=y, ydot=ydot, reference=ref, force=force), f_r)
    new_phase = parts.phase(new_law)
    # Eq. (28) at this step's phase acceleration (for the admittance, eq. 27's s'' from this force).
    ts_ref = ref._replace(yddot=ref.yddot + ref.tangent * new_phase.xddot)
    push = force if parts.force_gain is None else parts.force_gain * force
    new_ydot = ydot + dt * acceleration(ts_ref, y, ydot, push)
    new_y = y + dt * new_ydot
    new_robot = parts.command(state.robot, new_y, new_ydot, force)
    new_x, new_xdot = new_phase.x, new_phase.xdot

    norm_f = vector.norm(force)
    average = state.sdot_average + counts.smoothing * (new_xdot - state.sdot_average)
    power = f_r * xdot
    sample = Sample(k=k, t=t, force=force, norm_f=norm_f,
                    tangent=ref.tangent / jnp.maximum(vector.norm(ref.tangent), 1e-12), f_r=f_r, power=power, y=y,
                    y_m=y_m, y_ref=ref.y, x=new_x, xdot=new_xdot, average=average, residual=residual,
                    finite=vector.all_finite(new_y) & jnp.isfinite(new_xdot))
    sums = accumulate(state.sums, sample, config, counts, goal=parts.goal, dt=dt, x_done=parts.x_done,
                      x_goal=parts.x_goal)
    new_state = LoopState(law=new_law, y=new_y, ydot=new_ydot, robot=new_robot, sdot_average=average,
                          energy_in=state.energy_in + dt * (ydot_m @ force), sums=sums)
    record = None
    if config.record:
        record = LoopRecord(t=t + dt, s=new_x, sdot=new_xdot, y=new_y, y_m=y_m, y_ref=ref.y, force=force, f_r=f_r,
                            power=power, residual=residual)  # residual: at t
    return new_state, record
