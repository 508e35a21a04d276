"""The ``gdmp`` command line. Run ``gdmp --help`` or ``gdmp SUBCOMMAND --help``.

Every bad input ends in one line ``gdmp: error: ...`` on stderr and exit code 2, before any
output is touched: output paths are checked first, files are written whole or not at all, and
a result that is not finite is not written. Warnings are one line ``gdmp: warning: ...``. Each
subcommand prints a short summary; ``--json`` prints its JSON instead. The command line computes
in float64 (it turns ``jax_enable_x64`` on; importing the package does not).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

import numpy as np

from gdmp_jax._files import atomic_write, check_output, check_output_folder, json_text, write_json

__all__ = ["main"]

#: The most lines of the human summary a command prints.
SUMMARY_LINES = 40


def _write_csv(filename, header, columns) -> None:
    table = np.column_stack([np.asarray(c, dtype=float) for c in columns])
    if not np.all(np.isfinite(table)):
        bad = np.argwhere(~np.isfinite(table))[0]
        raise ValueError(f"the result holds a non-finite value (row {bad[0] + 1}, column {header[bad[1]]}): "
                         f"{filename} was not written")
    with atomic_write(filename, "w", encoding="utf-8") as fh:
        np.savetxt(fh, table, delimiter=",", header=",".join(header), comments="", fmt="%.10g")


def _cmd_sample(args) -> dict:
    from gdmp_jax.io import load_demo
    from gdmp_jax.sampling import spatial_sampling

    t, y = load_demo(args.demo)
    smp = spatial_sampling(t, y, args.delta, quaternion=y.shape[1] == 7, append_last=args.append_last)
    c = int(smp.count)
    names = ["x", "y", "z", "qw", "qx", "qy", "qz"][: y.shape[1]]
    y_out = np.asarray(smp.y)[:c]
    _write_csv(args.output, ["t", "s", *names], [np.asarray(smp.t)[:c], np.asarray(smp.s)[:c], *y_out.T])
    return {"output": args.output, "count": c, "s_f": float(np.asarray(smp.s)[c - 1])}


def _quality_json(path, samples) -> dict:
    from gdmp_jax.path import fit_quality

    q = fit_quality(path, samples._replace(y=samples.y[..., :3]))
    return {
        "count": int(samples.count),
        "s_f": float(path.s_f),
        "rms_m": [float(v) for v in np.asarray(q.rms)],
        "max_m": float(q.max),
        "speed_min": float(q.speed_min),
        "speed_max": float(q.speed_max),
    }


def _orientation_error_deg(model) -> float:
    """The largest angle [deg] between ``R*(s_k)`` and the demonstrated orientation at the samples."""
    from gdmp_jax.orientation import evaluate_orientation
    from gdmp_jax.quaternion import angle_between

    count = int(model.samples.count)
    fitted = evaluate_orientation(model.orientation, model.samples.s[:count])[0]
    return float(np.degrees(np.max(angle_between(fitted, model.samples.y[:count, 3:7]))))


def _fit_options(args) -> dict:
    """The options of ``gdmp fit`` that the chosen method takes (others must not be given)."""
    method = args.method
    if method == "gdmp":
        if args.delta is None:
            raise ValueError("--delta is required for --method gdmp")
        options = {"delta": args.delta, "append_last": args.append_last}
    else:
        given = [flag for flag, value in (("--delta", args.delta), ("--append-last", args.append_last),
                                          ("--panda", args.panda)) if value]
        if given:
            raise ValueError(f"{', '.join(given)} only applies to --method gdmp, not {method}")
        options = {}
    if method == "dmp_p":
        options.update(duration=args.duration, v_max=np.inf if args.task_vmax is None else args.task_vmax,
                       a_max=np.inf if args.task_amax is None else args.task_amax)
    elif any(v is not None for v in (args.duration, args.task_vmax, args.task_amax)):
        raise ValueError(f"--duration, --task-vmax and --task-amax only apply to --method dmp_p, not {method}")
    if args.n_basis is not None:
        if args.n_basis < 2:
            raise ValueError(f"--n-basis must be >= 2, got {args.n_basis}")
        options["n_basis"] = args.n_basis
    return options


def _cmd_fit(args) -> dict:
    from gdmp_jax.io import load_demo, save_primitive, with_joint_path
    from gdmp_jax.primitives import get

    primitive = get(args.method)
    t, y = load_demo(args.demo)
    options = _fit_options(args)
    if options.get("n_basis", 0) > len(t):
        raise ValueError(f"--n-basis ({options['n_basis']}) must not exceed the demonstration's {len(t)} samples")
    params = primitive.fit(t, y if args.method == "gdmp" else y[:, :3], **options)
    if args.panda:
        params = with_joint_path(params)
    save_primitive(args.output, args.method, params)
    summary = {"model": args.output, "method": args.method, **{k: v for k, v in options.items() if np.isscalar(v)}}
    if args.method == "gdmp":
        summary.update(joint_data=params.joints is not None, **_quality_json(params.path, params.samples))
        if params.orientation is not None:
            summary["orientation_max_deg"] = _orientation_error_deg(params)
    return summary


def _orientation_columns(params, args) -> tuple[list, list]:
    """``qw, qx, qy, qz, wx, wy, wz`` of the orientation rollout under the reproduced phase."""
    import jax
    import jax.numpy as jnp

    from gdmp_jax.orientation import check_quaternion, orientation_rollout
    from gdmp_jax.primitives import get, own_clock

    start, goal = (None if value is None else check_quaternion(flag, value)
                   for flag, value in (("--start-quat", args.start_quat), ("--goal-quat", args.goal_quat)))
    law, n_points = own_clock(get("gdmp"), params, dt=args.dt, duration=args.duration, settle=args.settle,
                              backwards=args.backwards)
    rollout = orientation_rollout(params.orientation, jax.vmap(law.phase)(jnp.arange(n_points)), args.dt, start, goal)
    return ["qw", "qx", "qy", "qz", "wx", "wy", "wz"], [*np.asarray(rollout.q).T, *np.asarray(rollout.omega).T]


def _cmd_reproduce(args) -> dict:
    from gdmp_jax.io import load_primitive
    from gdmp_jax.primitives import get, reproduce

    method, params = load_primitive(args.model)
    oriented = getattr(params, "orientation", None) is not None
    if not oriented and (args.start_quat is not None or args.goal_quat is not None):
        raise ValueError("--start-quat and --goal-quat need a model with an orientation: fit a demonstration "
                         "with the columns qw, qx, qy, qz")
    traj = reproduce(get(method), params, args.start, args.goal, dt=args.dt, duration=args.duration,
                     settle=args.settle, backwards=args.backwards)
    header = ["t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az"]
    cols = [traj.t, *np.asarray(traj.y).T, *np.asarray(traj.ydot).T, *np.asarray(traj.yddot).T]
    if oriented:
        names, values = _orientation_columns(params, args)
        header, cols = header[:4] + names + header[4:], cols[:4] + values + cols[4:]
    _write_csv(args.output, header, cols)
    return {"output": args.output, "method": method, "steps": int(traj.t.shape[0]),
            "duration_s": float(traj.t[-1] - traj.t[0]), "orientation": oriented}


def _plan(model, args):
    """The min-time phase of ``model`` under the limits named in ``args`` (eq. 23-26)."""
    from gdmp_jax.min_time import limits, min_time_phase
    from gdmp_jax.robot.panda import QDDOT_MAX, QDOT_MAX

    joint_limits = getattr(args, "panda_joint_limits", False)
    if joint_limits and model.joints is None:
        raise ValueError("--panda-joint-limits needs a model with joint data: fit it with 'gdmp fit --panda'")
    option = lambda value: np.inf if value is None else value  # noqa: E731
    lim = limits(sdot=option(args.sdot_max), sddot=option(args.sddot_max), sdddot=option(args.sdddot_max),
                 task_v=option(args.task_vmax), task_a=option(args.task_amax),
                 joint_v=QDOT_MAX if joint_limits else np.inf, joint_a=QDDOT_MAX if joint_limits else np.inf)
    angular_v = getattr(args, "angular_vmax", None)
    if angular_v is not None and model.orientation is None:
        raise ValueError("--angular-vmax needs a model with an orientation: fit a demonstration with qw, qx, qy, qz")
    return min_time_phase(model.path, lim, joint_path=model.joints if joint_limits else None, n_cells=args.n_cells,
                          orientation=model.orientation, angular_v=option(angular_v))


def _plan_json(result) -> dict:
    from gdmp_jax.min_time import binding

    return {"T_f": float(result.T_f), "max_ratio": float(result.max_ratio), "binding": binding(result)}


def _cmd_plan(args) -> dict:
    from gdmp_jax.io import load_model
    from gdmp_jax.plots import plot_constraint_ratios, plot_phase_profiles

    model = load_model(args.model)
    result = _plan(model, args)
    _write_csv(args.output, ["t", "s", "sdot", "sddot", "sdddot"],
               [result.t, result.s, result.sdot, result.sddot, result.sdddot])
    summary = {"output": args.output, **_plan_json(result)}
    if args.figures:
        os.makedirs(args.figures, exist_ok=True)
        summary["figures"] = [
            plot_phase_profiles({"min-time": (result.t, result.s)}, os.path.join(args.figures, "phase.png")),
            plot_constraint_ratios(result, os.path.join(args.figures, "ratios.png")),
        ]
    return summary


def _demo_min_time(model, out_dir, figures) -> dict:
    """The min-time replay (eq. 23-26) under the phase limits and the Panda joint limits."""
    from argparse import Namespace

    from gdmp_jax.dmp import rollout
    from gdmp_jax.io import with_joint_path
    from gdmp_jax.phase import original_phase
    from gdmp_jax.plots import plot_constraint_ratios, plot_phase_profiles

    model = with_joint_path(model)
    limits = Namespace(sdot_max=0.5, sddot_max=10.0, sdddot_max=100.0, task_vmax=None, task_amax=None,
                       panda_joint_limits=True, n_cells=512)
    result = _plan(model, limits)
    original = original_phase(model.samples)
    replay = rollout(model.path, result.phase, model.path.start, model.path.goal)
    figures.append(plot_phase_profiles({"demonstration": (original.t, original.s), "min-time (24) + (26)": (result.t, result.s)},
                                       os.path.join(out_dir, "min_time_phase.png")))
    figures.append(plot_constraint_ratios(result, os.path.join(out_dir, "min_time_ratios.png")))
    T_demo = float(original.t[-1] - original.t[0])
    return {**_plan_json(result), "T_demonstration": T_demo, "reduction": 1 - float(result.T_f) / T_demo,
            "replay_goal_error_m": float(np.linalg.norm(np.asarray(replay.y[-1]) - np.asarray(model.path.goal)))}


def _demo_comanipulation(path, out_dir, figures) -> dict:
    """A stable and an oscillating co-manipulation loop (delay 20 ms) and a margin map."""
    import jax

    from gdmp_jax.hri import LoopConfig, loop_params, simulate
    from gdmp_jax.plots import plot_loop_traces, plot_maps
    from gdmp_jax.stability import margins
    from gdmp_jax.sweep import margin_map

    config = LoopConfig(duration=6.0, record=True)
    run = jax.jit(lambda p: simulate(path, p, config))
    traces, result = {}, {}
    for label, (m, b) in {"m=2, b=17": (2.0, 17.0), "m=0.2, b=1.7": (0.2, 1.7)}.items():
        out = run(loop_params(path, m=m, b=b, t0=0.02, k_h=500.0, b_h=10.0, speed=0.15, s_stop=0.3))
        traces[label] = out.trajectory
        result[label] = {"phase_margin_deg": float(margins(m, b, 0.02, 500.0, 10.0).phase_margin),
                         "sdot_tail_rms": float(out.sdot_tail_rms), "effort_N": float(out.effort)}
    figures.append(plot_loop_traces(traces, os.path.join(out_dir, "comanipulation.png")))
    grid = {"m": np.linspace(0.2, 4, 100), "b": np.linspace(1.7, 34, 100), "t0": [0.0, 0.01, 0.02], "k_h": [500.0], "b_h": [10.0]}
    pm = margin_map(grid)
    figures.append(plot_maps(pm, "phase_margin", os.path.join(out_dir, "phase_margin.png"),
                             overlay={"values": pm["phase_margin"], "level": 0.0, "label": "PM = 0"}))
    return result


def _cmd_demo(args) -> dict:
    from gdmp_jax.demos import make_demo
    from gdmp_jax.io import fit_model, save_model
    from gdmp_jax.plots import plot_spatial_adaptation, plot_spatial_sampling
    from gdmp_jax.sampling import spatial_sampling
    from gdmp_jax.scenarios import spatial_adaptation

    start_time = time.perf_counter()
    os.makedirs(args.out, exist_ok=True)
    demo = make_demo(args.kind, seed=args.seed)
    model = fit_model(demo.t, demo.y, args.delta)
    save_model(os.path.join(args.out, "model.npz"), model)
    coarse = spatial_sampling(demo.t, demo.y, 4 * args.delta)
    figures = [
        plot_spatial_sampling(demo.t, demo.y, model.samples, model.path, os.path.join(args.out, "spatial_sampling.png"), coarse),
    ]
    adaptation = spatial_adaptation(model)
    figures.append(plot_spatial_adaptation(adaptation, os.path.join(args.out, "spatial_adaptation.png")))
    comanipulation = _demo_comanipulation(model.path, args.out, figures)
    min_time = _demo_min_time(model, args.out, figures)
    summary = {
        "demo": {"kind": args.kind, "samples": int(demo.t.shape[0]), "duration_s": float(demo.t[-1])},
        "comanipulation": comanipulation,
        "fit": {"delta": args.delta, **_quality_json(model.path, model.samples)},
        "min_time": min_time,
        "reproduction": adaptation.metrics,
        "figures": figures,
        "wall_time_s": round(time.perf_counter() - start_time, 2),
    }
    write_json(os.path.join(args.out, "summary.json"), summary)
    print(f"wrote {len(figures)} figures, model.npz and summary.json to {os.path.abspath(args.out)}", file=sys.stderr)
    return summary


def _cmd_margin(args) -> dict:
    from gdmp_jax.stability import margins

    r = margins(args.m, args.b, args.t0, args.kh, args.bh)
    return {
        "m": args.m, "b": args.b, "t0": args.t0, "k_h": args.kh, "b_h": args.bh,
        "phase_margin_deg": float(r.phase_margin),
        "phase_margin_no_delay_deg": float(r.phase_margin_no_delay),
        "crossover_rad_s": float(r.crossover),
        "delay_margin_s": float(r.delay_margin),
    }


def _task_path(model_file):
    """The path of a model file, or of the embedded insertion demonstration (Delta = 6 mm)."""
    from gdmp_jax.demos import make_demo
    from gdmp_jax.io import fit_model, load_model

    if model_file:
        return load_model(model_file).path
    demo = make_demo("insertion")
    return fit_model(demo.t, demo.y, 0.006).path


#: The most closed loops one ``gdmp sweep`` may run (checked before the grid is built).
MAX_LOOPS = 10_000_000


def _check_stop_at(value: float) -> None:
    if not 0 <= value <= 1:
        raise ValueError(f"--stop-at must lie in [0, 1] (a fraction of s_f), got {value:g}")


def _axis_count(name: str, values) -> int:
    """The number of values of ``LO HI N`` (N) or of a single value (1); ``ValueError`` otherwise."""
    if len(values) == 1:
        return 1
    if len(values) == 3 and float(values[2]).is_integer() and 1 <= values[2] <= MAX_LOOPS:
        return int(values[2])
    raise ValueError(f"--{name} takes one value or LO HI N with 1 <= N <= {MAX_LOOPS:,}, got {values}")


def _axis(name: str, values) -> list:
    """``LO HI N`` (a linspace) or a single value."""
    count = _axis_count(name, values)
    return [values[0]] if len(values) == 1 else np.linspace(values[0], values[1], count).tolist()


def _cmd_sweep(args) -> dict:
    from gdmp_jax.hri import LoopConfig
    from gdmp_jax.plots import plot_maps
    from gdmp_jax.sweep import margin_map, sweep_loops, write_csv

    os.makedirs(args.out, exist_ok=True)
    _check_stop_at(args.stop_at)
    path = _task_path(args.model)
    axes = {"m": args.m, "b": args.b, "t0": args.t0, "kh": args.kh, "bh": args.bh}
    loops = np.prod([_axis_count(name, values) for name, values in axes.items()], dtype=float)
    if loops > MAX_LOOPS:
        raise ValueError(f"the grid holds {loops:.3g} loops, more than {MAX_LOOPS:,}: sweep it in parts")
    grid = {"m": _axis("m", args.m), "b": _axis("b", args.b), "t0": _axis("t0", args.t0),
            "k_h": _axis("kh", args.kh), "b_h": _axis("bh", args.bh)}
    s_stop = args.stop_at * float(path.s_f) if args.task == "stop" else float(path.s_f)
    config = LoopConfig(duration=args.duration, dt=args.dt, max_delay=max(0.05, max(grid["t0"])))
    robot = None
    if args.robot == "panda":
        from gdmp_jax.robot.panda import PandaRobot, inverse_kinematics

        q0, _ = inverse_kinematics(path.start[None])
        robot = PandaRobot(args.dt, q0[0], impl=args.mjx_impl, joint_limits=args.joint_limits)
    elif args.mjx_impl != "jax" or args.joint_limits:
        raise ValueError("--mjx-impl and --joint-limits set up the Panda: add --robot panda")
    result = sweep_loops(path, grid, config, fixed=dict(speed=args.speed, s_stop=s_stop, tremor=args.tremor), robot=robot,
                         engine=args.engine)
    result.update({k: v for k, v in margin_map(grid).items() if k != "axes"})
    files = [write_csv(os.path.join(args.out, "sweep.csv"), result)]
    with atomic_write(os.path.join(args.out, "sweep.npz"), "wb") as fh:
        np.savez(fh, **{k: v for k, v in result.items() if k != "axes"},
                 **{f"axis_{k}": np.asarray(v) for k, v in result["axes"].items()})
    files.append(os.path.join(args.out, "sweep.npz"))
    if len(grid["m"]) > 1 and len(grid["b"]) > 1:
        for metric in ("cos_theta_rms", "sdot_rmsd", "phase_margin"):
            files.append(plot_maps(result, metric, os.path.join(args.out, f"map_{metric}.png")))
    n = int(np.prod([len(v) for v in grid.values()]))
    print(f"wrote {len(files)} files to {os.path.abspath(args.out)}", file=sys.stderr)
    return {"loops": n, "robot": args.robot, "task": args.task, "files": files,
            "all_finite": bool(np.all(result["finite"]))}


def _cmd_tune(args) -> dict:
    from gdmp_jax.hri import LoopConfig
    from gdmp_jax.tuning import Weights, humans_by_delays, tune_admittance

    path = _task_path(args.model)
    _check_stop_at(args.stop_at)
    if args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    if len(args.kh) != len(args.bh):
        raise ValueError(f"--kh and --bh must list the same number of humans, got {len(args.kh)} and {len(args.bh)}")
    batch = humans_by_delays(path, np.stack([args.kh, args.bh], axis=1), args.t0, speed=args.speed,
                             s_stop=args.stop_at * float(path.s_f), tremor=args.tremor)
    config = LoopConfig(duration=args.duration, window=0.25, max_delay=max(0.05, max(args.t0)))
    weights = Weights(pm_floor=args.pm_floor)
    result = tune_admittance(path, batch, config, weights, start=(args.m0, args.b0), steps=args.steps, progress=True)
    out = {"m": result.m, "b": result.b, "objective": result.objective, "start": [args.m0, args.b0],
           "objective_at_start": float(result.history[0, 2]), "steps": args.steps,
           "humans": np.stack([args.kh, args.bh], axis=1).tolist(), "delays": list(args.t0)}
    write_json(args.output, out)
    return {"output": args.output, **out}


class _UsageError(ValueError):
    """A bad flag or argument, reported as one line like every other bad input."""


class _Parser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line ``gdmp: error: ...`` and exit code 2 (see :func:`main`)."""

    def error(self, message):
        raise _UsageError(f"{message} (see '{self.prog} --help')")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gdmp", description="Geometric DMPs: spatial sampling, fitting, reproduction.")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="print the result as JSON instead of a summary")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", parents=[common], help="the main job on an embedded demonstration: sample, fit, reproduce, adapt")
    p.add_argument("--out", default="gdmp_demo", help="output folder (default: gdmp_demo)")
    p.add_argument("--kind", default="insertion", choices=["insertion", "curve", "welding"], help="embedded demonstration")
    p.add_argument("--seed", type=int, default=0, help="tremor seed")
    p.add_argument("--delta", type=float, default=0.006, help="spatial period Delta [m] (default 0.006)")
    p.set_defaults(run=_cmd_demo, folders=(("out", ("model.npz", "summary.json")),))

    p = sub.add_parser("sample", parents=[common], help="spatially sample a demonstration file (Alg. 1)")
    p.add_argument("demo", help="demonstration file (.csv, .npy, .mat)")
    p.add_argument("--delta", type=float, required=True, help="spatial period Delta [m]")
    p.add_argument("--append-last", action="store_true", help="append the final raw point")
    p.add_argument("-o", "--output", required=True, help="output CSV: t,s, then the sample columns")
    p.set_defaults(run=_cmd_sample, outputs=("output",), inputs=("demo",))

    p = sub.add_parser("fit", parents=[common], help="fit a GDMP (or a baseline DMP: --method) to a demonstration file and save it")
    p.add_argument("demo", help="demonstration file (.csv, .npy, .mat)")
    p.add_argument("--method", default="gdmp", metavar="NAME",
                   help="gdmp (default), dmp, tcdmp, ssdmp, rdmp, dmp_p or aldmp")
    p.add_argument("--delta", type=float, help="spatial period Delta [m] (gdmp; required there)")
    p.add_argument("--n-basis", type=int, help="number of RBFs (default: 22 gdmp, 50 dmp family, 30 rdmp/dmp_p/aldmp)")
    p.add_argument("--duration", type=float, help="dmp_p: the fixed duration T [s] (default the demonstration's)")
    p.add_argument("--task-vmax", type=float, metavar="V", help="dmp_p: speed limit ||y'|| [m/s]")
    p.add_argument("--task-amax", type=float, metavar="A", help="dmp_p: acceleration limit ||y''|| [m/s^2]")
    p.add_argument("--append-last", action="store_true", help="append the final raw point")
    p.add_argument("--panda", action="store_true", help="add the Panda joint path q*(s) by IK (for 'gdmp plan --panda-joint-limits')")
    p.add_argument("-o", "--output", required=True, help="model file (.npz)")
    p.set_defaults(run=_cmd_fit, outputs=("output",), inputs=("demo",))

    p = sub.add_parser("plan", parents=[common], help="minimum-time phase under phase, task-space and Panda joint limits (eq. 23-26)")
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
    p.set_defaults(run=_cmd_plan, outputs=("output",), inputs=("model",), folders=(("figures", ("phase.png", "ratios.png")),))

    p = sub.add_parser("reproduce", parents=[common], help="roll a saved model out under its own clock (the GDMP: the original timing law)")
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
    p.add_argument("-o", "--output", required=True,
                   help="output CSV: t,x,y,z[,qw,qx,qy,qz,wx,wy,wz], velocities, accelerations")
    p.set_defaults(run=_cmd_reproduce, outputs=("output",), inputs=("model",))

    p = sub.add_parser("margin", parents=[common], help="phase margin, delay margin and crossover of the HIL loop (eq. 41)")
    p.add_argument("--m", type=float, required=True, help="admittance mass [kg]")
    p.add_argument("--b", type=float, required=True, help="admittance damping [N s/m]")
    p.add_argument("--t0", type=float, default=0.0, help="robot delay [s]")
    p.add_argument("--kh", type=float, default=300.0, help="human stiffness [N/m]")
    p.add_argument("--bh", type=float, default=10.0, help="human damping [N s/m]")
    p.set_defaults(run=_cmd_margin)

    p = sub.add_parser("sweep", parents=[common], help="batched closed loops over a parameter grid: maps (PNG) and metrics (CSV/NPZ)")
    axis = dict(type=float, nargs="+", metavar="V")
    p.add_argument("--m", default=[0.2, 4, 10], help="mass: a value or LO HI N (default 0.2 4 10)", **axis)
    p.add_argument("--b", default=[1.7, 34, 10], help="damping: a value or LO HI N (default 1.7 34 10)", **axis)
    p.add_argument("--t0", default=[0.0], help="delay [s]: a value or LO HI N", **axis)
    p.add_argument("--kh", default=[300.0], help="human stiffness [N/m]: a value or LO HI N", **axis)
    p.add_argument("--bh", default=[10.0], help="human damping [N s/m]: a value or LO HI N", **axis)
    p.add_argument("--robot", default="ideal", choices=["ideal", "panda"], help="pure-JAX tracking (delay t0) or the MJX Panda")
    p.add_argument("--mjx-impl", default="jax", choices=["jax", "warp"],
                   help="the Panda on MJX's JAX implementation or on MuJoCo Warp (needs warp-lang; float32)")
    p.add_argument("--joint-limits", action="store_true", help="keep the Panda's joint limits (constraint solver on)")
    p.add_argument("--engine", default="auto", choices=["auto", "scan", "fused"],
                   help="the ideal robot's loops as a vmapped scan or as one fused GPU kernel (auto: fused on a GPU)")
    p.add_argument("--task", default="guide", choices=["guide", "stop"], help="guide along the path, or stop at a point")
    p.add_argument("--stop-at", type=float, default=0.5, help="where the stop task stops, as a fraction of s_f")
    p.add_argument("--speed", type=float, default=0.15, help="speed of the human's intention [m/s]")
    p.add_argument("--tremor", type=float, default=0.0, help="peak tremor force [N]")
    p.add_argument("--duration", type=float, default=8.0, help="simulated time [s]")
    p.add_argument("--dt", type=float, default=1e-3, help="step [s]")
    p.add_argument("--model", help="model file (default: the embedded insertion demonstration)")
    p.add_argument("--out", default="gdmp_sweep", help="output folder")
    p.set_defaults(run=_cmd_sweep, inputs=("model",), folders=(("out", ("sweep.csv", "sweep.npz")),))

    p = sub.add_parser("tune", parents=[common], help="tune the admittance (m, b) by gradient through the closed loop")
    p.add_argument("--kh", type=float, nargs="+", default=[300.0, 800.0, 2000.0], help="human stiffnesses [N/m]")
    p.add_argument("--bh", type=float, nargs="+", default=[10.0, 20.0, 30.0], help="human dampings [N s/m], one per --kh")
    p.add_argument("--t0", type=float, nargs="+", default=[0.0, 0.01, 0.02], help="robot delays [s]")
    p.add_argument("--m0", type=float, default=2.0, help="initial mass (default the paper's 2)")
    p.add_argument("--b0", type=float, default=17.0, help="initial damping (default the paper's 17)")
    p.add_argument("--steps", type=int, default=40, help="optimiser steps")
    p.add_argument("--pm-floor", type=float, default=30.0, help="phase-margin floor [deg]")
    p.add_argument("--speed", type=float, default=0.15, help="speed of the human's intention [m/s]")
    p.add_argument("--stop-at", type=float, default=0.65, help="where the human stops, as a fraction of s_f")
    p.add_argument("--tremor", type=float, default=0.5, help="peak tremor force [N]")
    p.add_argument("--duration", type=float, default=4.0, help="simulated time per loop [s]")
    p.add_argument("--model", help="model file (default: the embedded insertion demonstration)")
    p.add_argument("-o", "--output", default="tuned.json", help="output JSON with the tuned (m, b)")
    p.set_defaults(run=_cmd_tune, outputs=("output",), inputs=("model",))
    return parser


def _summary(result, key: str = "") -> list[str]:
    """``key: value`` lines of a (nested) result; long lists are shown by their length."""
    if isinstance(result, dict):
        return [line for k, v in result.items() for line in _summary(v, f"{key}.{k}" if key else str(k))]
    if isinstance(result, (list, tuple)):
        if len(result) <= 4 and all(isinstance(v, (int, float, str, bool)) or v is None for v in result):
            return [f"{key}: {', '.join(_format(v) for v in result)}"]
        return [f"{key}: [{len(result)} items]"]
    return [f"{key}: {_format(result)}"]


def _format(value) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _check_paths(args) -> None:
    """Vet every output path of the command before any work (see :func:`gdmp_jax._files.check_output`)."""
    inputs = [getattr(args, name) for name in getattr(args, "inputs", ())]
    for name in getattr(args, "outputs", ()):
        check_output(getattr(args, name), inputs)
    for name, files in getattr(args, "folders", ()):
        folder = getattr(args, name)
        if folder is not None:
            check_output_folder(folder)
            if os.path.isdir(folder):
                for file in files:
                    check_output(os.path.join(folder, file), inputs)


def main(argv=None) -> int:
    """Entry point of the ``gdmp`` console script; returns the exit code.

    Turns on float64 in JAX (``jax_enable_x64``), as an entry point may.
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    with warnings.catch_warnings():
        warnings.showwarning = lambda message, *rest, **kw: print(f"gdmp: warning: {message}", file=sys.stderr)
        try:
            args = _parser().parse_args(argv)
            _check_paths(args)
            with np.errstate(all="ignore"):  # results are checked to be finite where they are written
                result = args.run(args)
        except (ValueError, OSError) as exc:
            print(f"gdmp: error: {exc}", file=sys.stderr)
            return 2
    if args.json:
        print(json_text(result))
    else:
        lines = _summary(result)
        if len(lines) > SUMMARY_LINES:
            lines = [*lines[: SUMMARY_LINES - 1], f"... {len(lines) - SUMMARY_LINES + 1} more (--json shows all)"]
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
