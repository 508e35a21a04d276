"""``gdmp tune``: tune the admittance (m, b) by gradient through the closed loop."""

from __future__ import annotations

import numpy as np

from gdmp_jax._files import write_json
from gdmp_jax.cli._common import check_stop_at, subcommand, task_path


def add_parser(subparsers) -> None:
    """Add ``gdmp tune`` to ``subparsers``."""
    p = subcommand(subparsers, "tune", run, "tune the admittance (m, b) by gradient through the closed loop",
                   inputs=("model",), outputs=("output",), runs_long=True)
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


def run(args) -> dict:
    """Tune (m, b) for the humans and delays of ``args``; write ``args.output``; the summary."""
    from gdmp_jax.loop import LoopConfig
    from gdmp_jax.tuning import Weights, humans_by_delays, tune_admittance

    path = task_path(args.model)
    check_stop_at(args.stop_at)
    if args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    if len(args.kh) != len(args.bh):
        raise ValueError(f"--kh and --bh must list the same number of humans, got {len(args.kh)} and {len(args.bh)}")
    humans = np.stack([args.kh, args.bh], axis=1)
    batch = humans_by_delays(path, humans, args.t0, speed=args.speed, s_stop=args.stop_at * float(path.s_f),
                             tremor=args.tremor)
    config = LoopConfig(duration=args.duration, window=0.25, max_delay=max(0.05, max(args.t0)))
    result = tune_admittance(path, batch, config, Weights(pm_floor=args.pm_floor), start=(args.m0, args.b0),
                             steps=args.steps, progress=True)
    out = {"m": result.m, "b": result.b, "objective": result.objective, "start": [args.m0, args.b0],
           "objective_at_start": float(result.history[0, 2]), "steps": args.steps,
           "humans": humans.tolist(), "delays": list(args.t0)}
    write_json(args.output, out)
    return {"output": args.output, **out}
