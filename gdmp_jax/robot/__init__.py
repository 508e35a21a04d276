"""Robots of the co-manipulation loop: the command path (delay, low-pass), the ideal robot, the Panda."""

from gdmp_jax.robot.tracking import CommandPath, IdealRobot

__all__ = ["CommandPath", "IdealRobot"]
