"""Robots of the co-manipulation loop: the :class:`Robot` protocol, the command path (delay,
low-pass), the ideal robot, the two MJX Pandas (``panda``: torque controlled, as the real arm;
``panda-position``: position actuators, the low-bandwidth case), and the registry of robots by name.

The registry is the one list of robots: the command line's ``--robot`` choices and the robot's
own flags (:attr:`RobotSpec.options`), the tuning checks and the experiments read it. A new
robot is one module plus one :class:`RobotSpec` in :data:`REGISTRY`.

Examples
--------
>>> robot = build("panda", path, dt=1e-3, impl="jax")  # doctest: +SKIP
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Callable, NamedTuple

from gdmp_jax._options import Option
from gdmp_jax.path import GeometricPath
from gdmp_jax.robot import panda, panda_torque
from gdmp_jax.robot._protocol import Robot
from gdmp_jax.robot.tracking import CommandPath, IdealRobot

__all__ = ["Robot", "CommandPath", "IdealRobot", "RobotSpec", "REGISTRY", "NAMES", "get", "build"]


class RobotSpec(NamedTuple):
    """One registered robot.

    Attributes
    ----------
    name : the registry and ``--robot`` name.
    build : ``build(path, *, dt, **options) -> Robot`` for a task ``path`` (GeometricPath) at
        the control step ``dt`` [s]; the keywords of ``options`` include every ``dest`` of
        :attr:`options` (and may take more, e.g. the Panda's ``start`` and ``orientation``).
    summary : one line (the ``--robot`` help).
    options : the command-line options it takes (their ``dest`` is the keyword of ``build``).
    """

    name: str
    build: Callable[..., Robot]
    summary: str
    options: tuple[Option, ...] = ()


def _ideal(path: GeometricPath, *, dt: float) -> IdealRobot:
    """The ideal robot (``path`` and ``dt`` unused: it has no model)."""
    return IdealRobot()


#: The robots by name, in the order of the command line's choices.
REGISTRY = MappingProxyType({spec.name: spec for spec in (
    RobotSpec("ideal", _ideal, "pure-JAX tracking: the hand is the command (behind the delay t0 and low-pass tau)"),
    RobotSpec("panda", panda_torque.for_path,
              "the Franka Panda in MuJoCo MJX driven as the real one: differential IK, joint impedance with gravity and "
              "Coriolis compensation on torque motors (tau_max), ~10 ms equivalent delay", panda.OPTIONS),
    RobotSpec("panda-position", panda.for_path,
              "the MJX Panda on position actuators (differential IK; kp 300-1000): the low-bandwidth case, "
              "26-48 ms equivalent delay at the loops' crossover", panda.OPTIONS),
)})
#: The registered names, ``tuple(REGISTRY)``.
NAMES = tuple(REGISTRY)


def get(name: str) -> RobotSpec:
    """The :class:`RobotSpec` registered as ``name``; ``ValueError`` naming the known robots otherwise."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown robot {name!r}: choose one of {', '.join(NAMES)}") from None


def build(name: str, path: GeometricPath, *, dt: float, **options) -> Robot:
    """The robot ``name`` for the task ``path`` at the control step ``dt`` [s].

    Parameters
    ----------
    name : a registered name (:data:`NAMES`). path : GeometricPath of the task.
    dt : control step [s] (the loop's ``LoopConfig.dt``).
    **options : the robot's keywords (:attr:`RobotSpec.options` by ``dest``, defaults when left
        out; e.g. ``impl``, ``joint_limits``, ``start``, ``orientation`` for the Panda).

    Returns
    -------
    Robot (not yet behind a :class:`CommandPath`: the loop adds it).
    """
    return get(name).build(path, dt=dt, **options)
