"""``gdmp reproduce``: roll a saved model (any method) out under its own clock; a skill of several
demonstrations through its via-points or as samples (:mod:`gdmp_jax.cli._skill`)."""

from __future__ import annotations

import numpy as np

from gdmp_jax.cli._common import (
    TRAJECTORY_HEADER,
    subcommand,
    trajectory_columns,
    write_csv,
)
from gdmp_jax.cli._skill import add_skill_flags, run_skill, uses_skill


def add_parser(subparsers) -> None:
    """Add ``gdmp reproduce`` to ``subparsers``."""
    p = subcommand(subparsers, "reproduce", run, "roll a saved model out under its own clock (the GDMP: the original timing law)",
                   inputs=("model",), outputs=("output",))
    p.add_argument("model", help="model file written by 'gdmp fit' (any method)")
    p.add_argument("--duration", type=float, help="time-scale the motion to this duration [s]")
    p.add_argument("--settle", type=float, default=0.0, help="extra seconds at the end, the phase at rest")
    p.add_argument("--backwards", action="store_true", help="play the motion from the goal back to the start")
    p.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "Z"), help="new start")
    p.add_argument("--goal", type=float, nargs=3, metavar=("X", "Y", "Z"), help="new goal")
    p.add_argument("--start-quat", type=float, nargs=4, metavar=("W", "X", "Y", "Z"),
                   help="new start orientation (a model fitted with quaternion columns)")
    p.add_argument("--goal-quat", type=float, nargs=4, metavar=("W", "X", "Y", "Z"), help="new goal orientation")
    p.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 0.001)")
    add_skill_flags(p)
    p.add_argument("-o", "--output", required=True,
                   help="output CSV: t,x,y,z[,qw,qx,qy,qz,wx,wy,wz], velocities, accelerations; or NAME.mcap "
                        "(NAME.db3): the ROS 2 bag NAME/ of the poses and, with a joint path, a JointTrajectory")


def _orientation_columns(params, start_quat, goal_quat, clock: dict) -> tuple[list, list]:
    """``qw, qx, qy, qz, wx, wy, wz`` of the orientation rollout under the GDMP's own clock
    (``clock``: the keywords of :func:`gdmp_jax.primitives.own_clock`)."""
    import jax
    import jax.numpy as jnp

    from gdmp_jax.orientation import check_quaternion, orientation_rollout
    from gdmp_jax.primitives import get, own_clock

    start, goal = (None if value is None else check_quaternion(flag, value)
                   for flag, value in (("--start-quat", start_quat), ("--goal-quat", goal_quat)))
    law, n_points = own_clock(get("gdmp"), params, **clock)
    rollout = orientation_rollout(params.orientation, jax.vmap(law.phase)(jnp.arange(n_points)), clock["dt"], start, goal)
    return ["qw", "qx", "qy", "qz", "wx", "wy", "wz"], [*np.asarray(rollout.q).T, *np.asarray(rollout.omega).T]


def run(args) -> dict:
    """Write the rollout of ``args.model`` to ``args.output``; the summary."""
    from gdmp_jax import bags
    from gdmp_jax.io import load_primitive
    from gdmp_jax.primitives import get, reproduce

    bag = bags.is_bag(args.output)
    if bag:
        bags.check_output(args.output)
    method, params = load_primitive(args.model)
    oriented = getattr(params, "orientation", None) is not None
    if not oriented and (args.start_quat is not None or args.goal_quat is not None):
        raise ValueError("--start-quat and --goal-quat need a model with an orientation: fit a demonstration "
                         "with the columns qw, qx, qy, qz")
    clock = dict(dt=args.dt, duration=args.duration, settle=args.settle, backwards=args.backwards)
    if uses_skill(args):
        if bag:
            raise ValueError("--via and --sample write a CSV, not a ROS 2 bag")
        return run_skill(args, method, params, clock)
    traj = reproduce(get(method), params, args.start, args.goal, **clock)
    header, cols = list(TRAJECTORY_HEADER), trajectory_columns(traj)
    if oriented:
        names, values = _orientation_columns(params, args.start_quat, args.goal_quat, clock)
        header, cols = header[:4] + names + header[4:], cols[:4] + values + cols[4:]
    output, extra = args.output, {}
    if bag:
        joints = None if method != "gdmp" else bags.rollout_joints(params, clock, args.start, args.goal,
                                                                   args.start_quat, args.goal_quat)
        quaternion = np.column_stack(cols[4:8]) if oriented else None
        output = bags.write_trajectory(output, traj.t, traj.y, quaternion, joints)
        extra = {"joint_trajectory": joints is not None}
    else:
        write_csv(output, header, cols)
    return {"output": output, "method": method, "steps": int(traj.t.shape[0]),
            "duration_s": float(traj.t[-1] - traj.t[0]), "orientation": oriented, **extra}
