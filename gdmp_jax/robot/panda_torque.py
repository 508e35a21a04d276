"""The torque-controlled Panda in MJX: the arm driven the way the real one is (registered as ``"panda"``).

The real Panda is torque controlled at 1 kHz; its joint impedance controller adds gravity and
Coriolis compensation to a spring-damper on the tracking error (facts.md §3). Here the same
model file as the position arm (:data:`gdmp_jax.robot.panda.MODEL_PATH`) gets motor actuators
limited to the published torques :data:`TAU_MAX` and gravity on, and each control step

``tau = clip(K (q_d - q) - D q' + qfrc_bias, -TAU_MAX, TAU_MAX)``

with the joint targets ``q_d`` of the position arm's differential IK
(:meth:`~gdmp_jax.robot.panda.MJXPanda._joint_target`, 3-D or 6-D) and the gravity and Coriolis
forces ``qfrc_bias`` that MJX computes. The gains are inertia-scaled, frozen at the start pose:
``K = w_n^2 M(q0)``, ``D = 2 zeta w_n M(q0) - B`` (``B`` the joints' own viscous damping of the
model, so the total damping is ``2 zeta w_n M(q0)``): at ``q0`` every joint direction is the same
critically damped second-order system ``w_n^2 / (s + w_n)^2``, whose phase lag is nearly a pure
delay ``2 / w_n`` up to ``w_n / 3`` with a gain that never exceeds 1. The damping acts on ``q'``
alone (``q'_d = 0``, as in libfranka's impedance examples): a velocity feed-forward ``D q'_d``
would lift the gain above 1 (1.155 at ``zeta = 1``) and cancel the low-frequency lag that
Sect. 7.2 models as the delay ``t0``.

The torque is computed once per control step ``dt`` and held over ``substeps`` MuJoCo steps of
``dt / substeps`` (the model's timestep), as the real arm holds its 1 kHz command. One substep
(timestep = dt = 1 ms, implicitfast) is the default: 4 substeps change the identified delay by
< 0.2 ms and the gain by < 2 % up to 80 rad/s (measured at w_n = 200).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax.robot import panda

__all__ = ["TAU_MAX", "GRAVITY", "NATURAL_FREQUENCY", "DAMPING_RATIO", "PandaTorqueRobot", "for_path"]

#: Joint torque limits [N m] (the maker's datasheet, facts.md §3): the motors' ``ctrlrange``.
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
GRAVITY = np.array([0.0, 0.0, -9.81])
#: ``w_n`` [rad/s] and ``zeta`` of the joint impedance, chosen by identification
#: (``experiments/fig16_mjx.py``, sine commands at the insertion's start): equivalent delay
#: 10.1, 10.1, 10.1, 10.0, 9.6 ms and gain 0.999, 0.997, 0.990, 0.961, 0.860 at 5, 10, 20, 40,
#: 80 rad/s (w_n = 200: 9.0 ms; 150: 12.3 ms), the middle of Sect. 7.2's t0 = 10-20 ms lower end.
NATURAL_FREQUENCY = 180.0
DAMPING_RATIO = 1.0


class PandaTorqueRobot(panda.MJXPanda):
    """The Panda in MJX following ``y(t)`` through differential IK and a joint impedance with
    gravity and Coriolis compensation, on motor actuators limited to :data:`TAU_MAX`.

    Parameters
    ----------
    dt, q0, gain, orientation, orientation_weight, impl, joint_limits : as
        :class:`~gdmp_jax.robot.panda.MJXPanda`.
    natural_frequency : ``w_n`` [rad/s] of the impedance. damping_ratio : ``zeta``.
    substeps : MuJoCo steps per control step (the model's timestep is ``dt / substeps``; the
        torque is held over them).

    Attributes
    ----------
    name : ``"panda"``. stiffness, damping : ``K``, ``D`` (7, 7) [N m/rad, N m s/rad].
    reads, differentiable : as :class:`~gdmp_jax.robot.panda.MJXPanda`.
    """

    name = "panda"

    def __init__(self, dt: float, q0, *, natural_frequency: float = NATURAL_FREQUENCY,
                 damping_ratio: float = DAMPING_RATIO, substeps: int = 1, **options):
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.substeps = int(substeps)
        super().__init__(dt, q0, **options)
        import mujoco

        rest = mujoco.MjData(self._mj_model)
        rest.qpos[:] = np.asarray(q0)
        mujoco.mj_forward(self._mj_model, rest)
        inertia = np.eye(7)
        for column in inertia:  # M(q0) by unit vectors (M is symmetric; any MuJoCo version)
            mujoco.mj_mulM(self._mj_model, rest, column, column.copy())
        w, zeta = natural_frequency, damping_ratio
        self.stiffness = jnp.asarray(w**2 * inertia)
        self.damping = jnp.asarray(2 * zeta * w * inertia - np.diag(self._mj_model.dof_damping))
        self._bias0 = jnp.asarray(rest.qfrc_bias.copy())  # gravity at rest in q0

    def _load_model(self, dt: float):
        """:data:`~gdmp_jax.robot.panda.MODEL_PATH` with motors limited to :data:`TAU_MAX`,
        gravity on and the timestep ``dt / substeps``."""
        import mujoco

        spec = mujoco.MjSpec.from_file(panda.MODEL_PATH)
        spec.option.gravity = GRAVITY
        spec.option.timestep = dt / self.substeps
        for actuator, limit in zip(spec.actuators, TAU_MAX):
            actuator.set_to_motor()
            actuator.ctrlrange = [-limit, limit]
            actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        return spec.compile()

    def _rest_ctrl(self, data):
        return self._clip(self._bias0.astype(data.ctrl.dtype))

    @staticmethod
    def _clip(tau):
        limit = jnp.asarray(TAU_MAX, tau.dtype)
        return jnp.clip(tau, -limit, limit)

    def torque(self, data, y):
        """The joint torque ``(7,)`` [N m] the controller commands in ``data`` for the command ``y``."""
        q, qdot = data.qpos, data.qvel
        error = self._joint_target(data, y) - q
        tau = self.stiffness.astype(q.dtype) @ error - self.damping.astype(q.dtype) @ qdot + data.qfrc_bias
        return self._clip(tau)

    def step(self, data, params, y, ydot, force):
        data = self._actuate(data, self.torque(data, y), force)
        if self.substeps == 1:
            return self._mjx.step(self.model, data)
        return jax.lax.fori_loop(0, self.substeps, lambda _, d: self._mjx.step(self.model, d), data)


def for_path(path, *, dt: float, **options) -> PandaTorqueRobot:
    """The torque Panda whose TCP starts at the loop's initial ``y``: :func:`gdmp_jax.robot.panda.for_path`
    with ``arm=PandaTorqueRobot`` (the same keywords: ``impl``, ``joint_limits``, ``start``,
    ``orientation``)."""
    return panda.for_path(path, dt=dt, arm=PandaTorqueRobot, **options)
