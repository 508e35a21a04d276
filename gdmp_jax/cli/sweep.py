"""``gdmp sweep``: batched closed loops over a parameter grid: maps (PNG) and metrics (CSV/NPZ)."""

from __future__ import annotations

import os
import sys

import numpy as np

from gdmp_jax import robot as robots
from gdmp_jax._files import atomic_write
from gdmp_jax.cli import _distributed
from gdmp_jax.cli._common import check_stop_at, subcommand, task_path
from gdmp_jax.cli._figures import Figures
from gdmp_jax.cli._flags import add_options, chosen_options
from gdmp_jax.loop import engines

#: The most closed loops one ``gdmp sweep`` may run (checked before the grid is built).
MAX_LOOPS = 10_000_000

#: The grid's axes: flag name and the keyword of :func:`gdmp_jax.loop.loop_params`.
_AXES = (("m", "m"), ("b", "b"), ("t0", "t0"), ("kh", "k_h"), ("bh", "b_h"))


def _robots() -> dict:
    """``{name: options}`` of every registered robot."""
    return {name: robots.get(name).options for name in robots.NAMES}


def add_parser(subparsers) -> None:
    """Add ``gdmp sweep`` to ``subparsers``."""
    p = subcommand(subparsers, "sweep", run, "batched closed loops over a parameter grid: maps (PNG) and metrics (CSV/NPZ)",
                   inputs=("model",), folders=(("out", ("sweep.csv", "sweep.npz")),), runs_long=True)
    axis = dict(type=float, nargs="+", metavar="V")
    p.add_argument("--m", default=[0.2, 4, 10], help="mass: a value or LO HI N (default 0.2 4 10)", **axis)
    p.add_argument("--b", default=[1.7, 34, 10], help="damping: a value or LO HI N (default 1.7 34 10)", **axis)
    p.add_argument("--t0", default=[0.0], help="delay [s]: a value or LO HI N", **axis)
    p.add_argument("--kh", default=[300.0], help="human stiffness [N/m]: a value or LO HI N", **axis)
    p.add_argument("--bh", default=[10.0], help="human damping [N s/m]: a value or LO HI N", **axis)
    p.add_argument("--robot", default="ideal", choices=robots.NAMES,
                   help="; ".join(f"{name}: {robots.get(name).summary}" for name in robots.NAMES) + " (default ideal)")
    add_options(p, _robots(), "--robot")
    p.add_argument("--engine", default="auto", choices=("auto", *engines.NAMES),
                   help="the ideal robot's loops as a vmapped scan or as one fused GPU kernel (auto: fused on a GPU)")
    p.add_argument("--task", default="guide", choices=["guide", "stop"], help="guide along the path, or stop at a point")
    p.add_argument("--stop-at", type=float, default=0.5, help="where the stop task stops, as a fraction of s_f")
    p.add_argument("--speed", type=float, default=0.15, help="speed of the human's intention [m/s]")
    p.add_argument("--tremor", type=float, default=0.0, help="peak tremor force [N]")
    p.add_argument("--duration", type=float, default=8.0, help="simulated time [s]")
    p.add_argument("--dt", type=float, default=1e-3, help="step [s]")
    p.add_argument("--model", help="model file (default: the embedded insertion demonstration)")
    p.add_argument("--out", default="gdmp_sweep", help="output folder")
    _distributed.add_flags(p)


def _axis_count(name: str, values) -> int:
    """The number of values of ``LO HI N`` (N) or of a single value (1); ``ValueError`` otherwise."""
    if len(values) == 1:
        return 1
    if len(values) == 3 and float(values[2]).is_integer() and 1 <= values[2] <= MAX_LOOPS:
        return int(values[2])
    raise ValueError(f"--{name} takes one value or LO HI N with 1 <= N <= {MAX_LOOPS:,}, got {values}")


def _grid(args) -> dict:
    """The grid of the axes' flags (each a value or ``LO HI N``, a linspace), at most :data:`MAX_LOOPS` loops."""
    loops = np.prod([_axis_count(flag, getattr(args, flag)) for flag, _ in _AXES], dtype=float)
    if loops > MAX_LOOPS:
        raise ValueError(f"the grid holds {loops:.3g} loops, more than {MAX_LOOPS:,}: sweep it in parts")
    grid = {}
    for flag, key in _AXES:
        values = getattr(args, flag)
        grid[key] = [values[0]] if len(values) == 1 else np.linspace(values[0], values[1], int(values[2])).tolist()
    return grid


def _robot(args, path):
    """The robot of ``--robot`` and its flags, for the task ``path``."""
    return robots.build(args.robot, path, dt=args.dt, **chosen_options(args, _robots(), args.robot, "--robot"))


def _write(out_dir: str, result: dict, grid: dict, figures) -> list:
    """``sweep.csv``, ``sweep.npz`` and the maps of a grid over (m, b) in ``out_dir`` (drawn by
    ``figures``, a :class:`~gdmp_jax.cli._figures.Figures`, while the tables are written); their names."""
    from gdmp_jax.sweep import write_csv

    if _has_maps(grid):
        for metric in ("cos_theta_rms", "sdot_rmsd", "phase_margin"):
            figures.draw("plot_maps", result, metric, os.path.join(out_dir, f"map_{metric}.png"))
    files = [write_csv(os.path.join(out_dir, "sweep.csv"), result)]
    with atomic_write(os.path.join(out_dir, "sweep.npz"), "wb") as fh:
        np.savez(fh, **{k: v for k, v in result.items() if k != "axes"},
                 **{f"axis_{k}": np.asarray(v) for k, v in result["axes"].items()})
    return [*files, os.path.join(out_dir, "sweep.npz"), *figures.files()]


def _has_maps(grid: dict) -> bool:
    """Whether the sweep of ``grid`` draws maps: over more than one ``m`` and one ``b``."""
    return len(grid["m"]) > 1 and len(grid["b"]) > 1


def run(args) -> dict:
    """Sweep the closed loops of ``args`` into ``args.out``; the summary."""
    check_stop_at(args.stop_at)
    grid = _grid(args)
    # forked first, before JAX starts: it imports matplotlib while the loops run (no worker without maps)
    with Figures(worker=_has_maps(grid)) as figures:
        return _run(args, grid, figures)


def _run(args, grid, figures) -> dict:
    from gdmp_jax.loop import LoopConfig
    from gdmp_jax.sweep import margin_map, sweep_loops

    process, processes = _distributed.join(args)  # before anything computes; each process sweeps its part
    if process == 0:
        os.makedirs(args.out, exist_ok=True)
    path = task_path(args.model)
    s_stop = args.stop_at * float(path.s_f) if args.task == "stop" else float(path.s_f)
    config = LoopConfig(duration=args.duration, dt=args.dt, max_delay=max(0.05, max(grid["t0"])))
    robot = _robot(args, path)
    with _distributed.stdout_to_stderr(processes > 1):  # the collectives' own lines (Gloo's) are no part of the summary
        result = sweep_loops(path, grid, config, fixed=dict(speed=args.speed, s_stop=s_stop, tremor=args.tremor),
                             robot=robot, engine=args.engine)
    result.update({k: v for k, v in margin_map(grid).items() if k != "axes"})
    files = _write(args.out, result, grid, figures) if process == 0 else []  # process 0 writes the files
    n = int(np.prod([len(v) for v in grid.values()]))
    if process == 0:
        print(f"wrote {len(files)} files to {os.path.abspath(args.out)}", file=sys.stderr)
    summary = {"loops": n, "robot": args.robot, "task": args.task, "files": files,
               "all_finite": bool(np.all(result["finite"]))}
    return {**summary, "process": process, "processes": processes} if processes > 1 else summary
