"""``gdmp plan``: the minimum-time phase under phase, task-space and Panda joint (and torque) limits (eq. 23-26)."""

from __future__ import annotations

import os

import numpy as np

from gdmp_jax import _validation
from gdmp_jax.cli._common import subcommand, unlimited, write_csv


def add_parser(subparsers) -> None:
    """Add ``gdmp plan`` to ``subparsers``."""
    p = subcommand(subparsers, "plan", run, "minimum-time phase under phase, task-space and Panda joint limits (eq. 23-26)",
                   inputs=("model",), outputs=("output",), folders=(("figures", ("phase.png", "ratios.png")),))
    p.add_argument("model", help="model file written by 'gdmp fit'")
    p.add_argument("--sdot-max", type=float, metavar="V", help="phase velocity limit [m/s]")
    p.add_argument("--sddot-max", type=float, metavar="A", help="phase acceleration limit [m/s^2]")
    p.add_argument("--sdddot-max", type=float, metavar="J", help="phase jerk limit [m/s^3]")
    p.add_argument("--task-vmax", type=float, metavar="V", help="task-space speed limit ||eta y*' sdot|| [m/s]")
    p.add_argument("--task-amax", type=float, metavar="A", help="task-space acceleration limit [m/s^2]")
    p.add_argument("--panda-joint-limits", action="store_true", help="the Panda joint velocity and acceleration limits")
    p.add_argument("--panda-torque-limits", action="store_true",
                   help="the Panda joint torque limits tau_max along q*(s) (rigid-body dynamics of its model; no jerk limit)")
    p.add_argument("--sdot-start", type=float, default=0.0, metavar="V",
                   help="phase velocity at the start [m/s] (default 0: rest)")
    p.add_argument("--sdot-end", type=float, default=0.0, metavar="V",
                   help="phase velocity at the end [m/s] (default 0: rest)")
    p.add_argument("--sddot-start", type=float, metavar="A",
                   help="phase acceleration at the start [m/s^2] (with a jerk limit only; default 0)")
    p.add_argument("--sddot-end", type=float, metavar="A",
                   help="phase acceleration at the end [m/s^2] (with a jerk limit only; default 0)")
    p.add_argument("--angular-vmax", type=float, metavar="W",
                   help="limit on the norm of the angular velocity [rad/s] (a model with an orientation)")
    p.add_argument("--n-cells", type=int, default=512, help="spline cells in time (a multiple of 16, default 512)")
    p.add_argument("--figures", metavar="DIR", help="also write phase.png and ratios.png to DIR")
    p.add_argument("-o", "--output", required=True,
                   help="output CSV: t,s,sdot,sddot,sdddot; or NAME.mcap (NAME.db3): the ROS 2 bag NAME/ of the "
                        "poses y*(s(t)) and, with a joint path, a JointTrajectory")


def plan_phase(model, *, sdot_max=None, sddot_max=None, sdddot_max=None, task_vmax=None, task_amax=None,
               joint_limits: bool = False, angular_vmax=None, n_cells: int = 512, torque_limits: bool = False,
               sdot_start: float = 0.0, sdot_end: float = 0.0, sddot_start=None, sddot_end=None):
    """The min-time phase of the GDMP ``model`` (eq. 23-26); a limit that is None does not bind.

    Parameters
    ----------
    model : a fitted GDMP. sdot_max, sddot_max, sdddot_max : phase limits.
    task_vmax, task_amax : task-space limits. joint_limits : the Panda's joint velocity and
        acceleration limits (the model needs its joint path). angular_vmax : [rad/s] (a model
        with an orientation). n_cells : spline cells in time. torque_limits : the Panda's joint
        torque limits (:data:`~gdmp_jax.robot.panda_torque.TAU_MAX`, with
        :func:`~gdmp_jax.robot.dynamics.panda_inverse_dynamics`). sdot_start, sdot_end : the
        phase velocity at the ends; sddot_start, sddot_end : its acceleration there, with a jerk
        limit (None: 0) (:class:`~gdmp_jax.min_time.Boundary`).
    """
    from gdmp_jax.min_time import Boundary, limits, min_time_phase
    from gdmp_jax.robot.dynamics import panda_inverse_dynamics
    from gdmp_jax.robot.panda import QDDOT_MAX, QDOT_MAX
    from gdmp_jax.robot.panda_torque import TAU_MAX

    for flag, wanted in (("--panda-joint-limits", joint_limits), ("--panda-torque-limits", torque_limits)):
        if wanted and model.joints is None:
            raise ValueError(f"{flag} needs a model with joint data: fit it with 'gdmp fit --panda'")
    lim = limits(sdot=unlimited(sdot_max), sddot=unlimited(sddot_max), sdddot=unlimited(sdddot_max),
                 task_v=unlimited(task_vmax), task_a=unlimited(task_amax),
                 joint_v=QDOT_MAX if joint_limits else np.inf, joint_a=QDDOT_MAX if joint_limits else np.inf,
                 joint_torque=TAU_MAX if torque_limits else np.inf)
    if angular_vmax is not None and model.orientation is None:
        raise ValueError("--angular-vmax needs a model with an orientation: fit a demonstration with qw, qx, qy, qz")
    for flag, value in (("--sdot-start", sdot_start), ("--sdot-end", sdot_end)):
        _validation.positive(flag, value, allow_zero=True)  # named by its flag, before the library names the field
    return min_time_phase(model.path, lim, joint_path=model.joints if joint_limits or torque_limits else None,
                          n_cells=n_cells, orientation=model.orientation, angular_v=unlimited(angular_vmax),
                          dynamics=panda_inverse_dynamics() if torque_limits else None,
                          boundary=Boundary(sdot_start, sdot_end, sddot_start, sddot_end))


def plan_json(result) -> dict:
    """The summary of a min-time phase: its duration, largest constraint ratio and binding constraints."""
    from gdmp_jax.min_time import binding

    return {"T_f": float(result.T_f), "max_ratio": float(result.max_ratio), "binding": binding(result)}


def run(args) -> dict:
    """Write the min-time phase of ``args.model`` to ``args.output`` (and figures); the summary."""
    from gdmp_jax import bags
    from gdmp_jax.io import load_model

    bag = bags.is_bag(args.output)
    if bag:
        bags.check_output(args.output)
    model = load_model(args.model)
    result = plan_phase(model, sdot_max=args.sdot_max, sddot_max=args.sddot_max, sdddot_max=args.sdddot_max,
                        task_vmax=args.task_vmax, task_amax=args.task_amax, joint_limits=args.panda_joint_limits,
                        angular_vmax=args.angular_vmax, n_cells=args.n_cells, torque_limits=args.panda_torque_limits,
                        sdot_start=args.sdot_start, sdot_end=args.sdot_end, sddot_start=args.sddot_start,
                        sddot_end=args.sddot_end)
    if bag:
        joints = None if model.joints is None else bags.joint_points(model.joints, result.s, result.sdot, result.sddot)
        output = bags.write_trajectory(args.output, result.t, *bags.path_poses(model, result.s), joints)
        summary = {"output": output, **plan_json(result), "joint_trajectory": joints is not None}
    else:
        write_csv(args.output, ["t", "s", "sdot", "sddot", "sdddot"],
                  [result.t, result.s, result.sdot, result.sddot, result.sdddot])
        summary = {"output": args.output, **plan_json(result)}
    if args.figures:
        from gdmp_jax.plots import plot_constraint_ratios, plot_phase_profiles  # matplotlib: only when asked for

        os.makedirs(args.figures, exist_ok=True)
        summary["figures"] = [
            plot_phase_profiles({"min-time": (result.t, result.s)}, os.path.join(args.figures, "phase.png")),
            plot_constraint_ratios(result, os.path.join(args.figures, "ratios.png")),
        ]
    return summary
