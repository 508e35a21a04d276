"""``gdmp plan``: the minimum-time phase under phase, task-space and Panda joint limits (eq. 23-26)."""

from __future__ import annotations

import os

import numpy as np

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
    p.add_argument("--angular-vmax", type=float, metavar="W",
                   help="limit on the norm of the angular velocity [rad/s] (a model with an orientation)")
    p.add_argument("--n-cells", type=int, default=512, help="spline cells in time (a multiple of 16, default 512)")
    p.add_argument("--figures", metavar="DIR", help="also write phase.png and ratios.png to DIR")
    p.add_argument("-o", "--output", required=True, help="output CSV: t,s,sdot,sddot,sdddot")


def plan_phase(model, *, sdot_max=None, sddot_max=None, sdddot_max=None, task_vmax=None, task_amax=None,
               joint_limits: bool = False, angular_vmax=None, n_cells: int = 512):
    """The min-time phase of the GDMP ``model`` (eq. 23-26); a limit that is None does not bind.

    Parameters
    ----------
    model : a fitted GDMP. sdot_max, sddot_max, sdddot_max : phase limits.
    task_vmax, task_amax : task-space limits. joint_limits : the Panda's joint velocity and
        acceleration limits (the model needs its joint path). angular_vmax : [rad/s] (a model
        with an orientation). n_cells : spline cells in time.
    """
    from gdmp_jax.min_time import limits, min_time_phase
    from gdmp_jax.robot.panda import QDDOT_MAX, QDOT_MAX

    if joint_limits and model.joints is None:
        raise ValueError("--panda-joint-limits needs a model with joint data: fit it with 'gdmp fit --panda'")
    lim = limits(sdot=unlimited(sdot_max), sddot=unlimited(sddot_max), sdddot=unlimited(sdddot_max),
                 task_v=unlimited(task_vmax), task_a=unlimited(task_amax),
                 joint_v=QDOT_MAX if joint_limits else np.inf, joint_a=QDDOT_MAX if joint_limits else np.inf)
    if angular_vmax is not None and model.orientation is None:
        raise ValueError("--angular-vmax needs a model with an orientation: fit a demonstration with qw, qx, qy, qz")
    return min_time_phase(model.path, lim, joint_path=model.joints if joint_limits else None, n_cells=n_cells,
                          orientation=model.orientation, angular_v=unlimited(angular_vmax))


def plan_json(result) -> dict:
    """The summary of a min-time phase: its duration, largest constraint ratio and binding constraints."""
    from gdmp_jax.min_time import binding

    return {"T_f": float(result.T_f), "max_ratio": float(result.max_ratio), "binding": binding(result)}


def run(args) -> dict:
    """Write the min-time phase of ``args.model`` to ``args.output`` (and figures); the summary."""
    from gdmp_jax.io import load_model
    from gdmp_jax.plots import plot_constraint_ratios, plot_phase_profiles

    model = load_model(args.model)
    result = plan_phase(model, sdot_max=args.sdot_max, sddot_max=args.sddot_max, sdddot_max=args.sdddot_max,
                        task_vmax=args.task_vmax, task_amax=args.task_amax, joint_limits=args.panda_joint_limits,
                        angular_vmax=args.angular_vmax, n_cells=args.n_cells)
    write_csv(args.output, ["t", "s", "sdot", "sddot", "sdddot"], [result.t, result.s, result.sdot, result.sddot, result.sdddot])
    summary = {"output": args.output, **plan_json(result)}
    if args.figures:
        os.makedirs(args.figures, exist_ok=True)
        summary["figures"] = [
            plot_phase_profiles({"min-time": (result.t, result.s)}, os.path.join(args.figures, "phase.png")),
            plot_constraint_ratios(result, os.path.join(args.figures, "ratios.png")),
        ]
    return summary
