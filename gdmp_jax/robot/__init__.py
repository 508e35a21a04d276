"""Robots that track the GDMP: ideal / delayed / low-pass tracking, and the Panda in MJX."""

from gdmp_jax.robot.tracking import TrackingRobot

__all__ = ["TrackingRobot"]
