"""The spatial-adaptation scenarios of Fig. 3: original, new goal, new start, obstacle.

Used by ``gdmp demo`` and ``experiments/fig03_spatial_adaptation.py``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import programs
from gdmp_jax.path import evaluate
from gdmp_jax.phase import Phase, original_phase
from gdmp_jax.primitives import Trajectory
from gdmp_jax.primitives.gdmp import GDMPModel, SphereObstacles, reference, rollout
from gdmp_jax.scaling import check_scaling, scaling

__all__ = ["Adaptation", "spatial_adaptation", "obstacle_on_path"]


class Adaptation(NamedTuple):
    """Rollouts of the four scenarios under the original timing law, with their metrics."""

    phase: Phase
    original: Trajectory
    new_goal: Trajectory
    new_start: Trajectory
    obstacle: Trajectory
    obstacles: SphereObstacles
    goal: np.ndarray
    start: np.ndarray
    metrics: dict


#: Fig. 3c's obstacle: its radius [m] and where it stands, as a fraction of ``s_f``.
OBSTACLE_RADIUS, OBSTACLE_FRACTION = 0.03, 0.5


def obstacle_on_path(model: GDMPModel, radius: float = OBSTACLE_RADIUS, fraction: float = OBSTACLE_FRACTION) -> SphereObstacles:
    """A sphere centred 1 cm beside the path at ``s = fraction * s_f`` (so it blocks the path)."""
    return _obstacle_on_path(model.path, radius, fraction)


def _obstacle_on_path(path, radius, fraction) -> SphereObstacles:
    point, tangent = evaluate(path, fraction * path.s_f, order=1)
    side = jnp.cross(tangent, jnp.array([0.0, 0.0, 1.0]))
    side = side / jnp.linalg.norm(side)
    return SphereObstacles(
        centres=(point + 0.01 * side)[None],
        radii=jnp.array([radius]),
        gain=jnp.asarray(2e-5),
        influence=jnp.asarray(0.05),
    )


def _deviation(path, phase, traj, start, goal):
    """The largest distance from ``traj`` to the scaled reference of ``(start, goal)`` (eq. 14)."""
    y_ref = reference(path, phase.s, phase.sdot, phase.sddot, scaling(path, start, goal), goal)[0]
    return jnp.max(jnp.linalg.norm(traj.y - y_ref, axis=-1))


@programs.jit
def _scenarios(path, phase, start, goal):
    """The four rollouts of :func:`spatial_adaptation`, the obstacle and the three deviations, as
    one program (one load from the cache, where separately they were eight and 46 small ones).
    The three without the obstacle are one ``vmap``ped rollout: one loop to compile, as before."""
    obstacles = _obstacle_on_path(path, OBSTACLE_RADIUS, OBSTACLE_FRACTION)
    starts, goals = jnp.stack([path.start, path.start, start]), jnp.stack([path.goal, goal, path.goal])

    def free(start_, goal_):
        trajectory = rollout(path, phase, start_, goal_)
        return trajectory, _deviation(path, phase, trajectory, start_, goal_)

    trajectories, deviations = jax.vmap(free)(starts, goals)
    original, new_goal, new_start = (jax.tree_util.tree_map(lambda x, k=k: x[k], trajectories) for k in range(3))
    avoided = rollout(path, phase, obstacles=obstacles)
    return (original, new_goal, new_start, avoided), obstacles, deviations


def spatial_adaptation(
    model: GDMPModel,
    goal_offset=(0.05, -0.08, 0.06),
    start_offset=(-0.06, 0.05, 0.05),
    dt: float = 1e-3,
) -> Adaptation:
    """Roll the GDMP out with the original timing law in the four scenarios of Fig. 3."""
    path = model.path
    phase = original_phase(model.samples, dt=dt)
    goal = np.asarray(path.goal) + np.asarray(goal_offset)
    start = np.asarray(path.start) + np.asarray(start_offset)
    check_scaling(path, path.start, goal)  # the program's scaling cannot raise: checked here
    check_scaling(path, start, path.goal)
    (original, new_goal, new_start, avoided), obstacles, deviations = _scenarios(path, phase, start, goal)
    centre, radius = np.asarray(obstacles.centres)[0], float(np.asarray(obstacles.radii)[0])  # host-side metrics: NumPy
    clearance = np.linalg.norm(np.asarray(avoided.y) - centre, axis=-1) - radius
    deviations = np.asarray(deviations)
    metrics = {
        "tracking_error_original_m": float(deviations[0]),
        "tracking_error_new_goal_m": float(deviations[1]),
        "tracking_error_new_start_m": float(deviations[2]),
        "final_error_new_goal_m": float(np.linalg.norm(np.asarray(new_goal.y)[-1] - goal)),
        "final_error_new_start_m": float(np.linalg.norm(np.asarray(new_start.y)[-1] - np.asarray(path.goal))),
        "obstacle_min_clearance_m": float(np.min(clearance)),
        "obstacle_final_error_m": float(np.linalg.norm(np.asarray(avoided.y)[-1] - np.asarray(path.goal))),
        "path_min_clearance_m": float(
            np.min(np.linalg.norm(np.asarray(original.y) - centre, axis=-1) - radius)
        ),
    }
    return Adaptation(phase, original, new_goal, new_start, avoided, obstacles, goal, start, metrics)
