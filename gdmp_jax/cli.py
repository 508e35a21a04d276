"""The ``gdmp`` command line. Run ``gdmp --help`` or ``gdmp SUBCOMMAND --help``.

Every bad input ends in one line ``gdmp: error: ...`` on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

__all__ = ["main"]


def _write_csv(filename, header, columns) -> None:
    table = np.column_stack([np.asarray(c, dtype=float) for c in columns])
    np.savetxt(filename, table, delimiter=",", header=",".join(header), comments="", fmt="%.10g")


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


def _cmd_fit(args) -> dict:
    from gdmp_jax.io import fit_model, load_demo, save_model

    t, y = load_demo(args.demo)
    if args.n_basis < 2:
        raise ValueError(f"--n-basis must be >= 2, got {args.n_basis}")
    model = fit_model(t, y, args.delta, n_basis=args.n_basis, append_last=args.append_last)
    save_model(args.output, model)
    return {"model": args.output, "delta": args.delta, "n_basis": args.n_basis, **_quality_json(model.path, model.samples)}


def _cmd_reproduce(args) -> dict:
    from gdmp_jax.dmp import rollout
    from gdmp_jax.io import load_model
    from gdmp_jax.phase import original_phase

    model = load_model(args.model)
    path = model.path
    start = path.start if args.start is None else np.asarray(args.start, dtype=float)
    goal = path.goal if args.goal is None else np.asarray(args.goal, dtype=float)
    phase = original_phase(model.samples, dt=args.dt)
    traj = rollout(path, phase, start, goal)
    cols = [traj.t, *np.asarray(traj.y).T, *np.asarray(traj.ydot).T, *np.asarray(traj.yddot).T]
    header = ["t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az"]
    _write_csv(args.output, header, cols)
    return {"output": args.output, "steps": int(traj.t.shape[0]), "duration_s": float(traj.t[-1] - traj.t[0])}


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
    summary = {
        "demo": {"kind": args.kind, "samples": int(demo.t.shape[0]), "duration_s": float(demo.t[-1])},
        "fit": {"delta": args.delta, **_quality_json(model.path, model.samples)},
        "reproduction": adaptation.metrics,
        "figures": figures,
        "wall_time_s": round(time.perf_counter() - start_time, 2),
    }
    with open(os.path.join(args.out, "summary.json"), "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=2)
    print(f"wrote {len(figures)} figures, model.npz and summary.json to {os.path.abspath(args.out)}", file=sys.stderr)
    return summary


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gdmp", description="Geometric DMPs: spatial sampling, fitting, reproduction.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="the main job on an embedded demonstration: sample, fit, reproduce, adapt")
    p.add_argument("--out", default="gdmp_demo", help="output folder (default: gdmp_demo)")
    p.add_argument("--kind", default="insertion", choices=["insertion", "curve"], help="embedded demonstration")
    p.add_argument("--seed", type=int, default=0, help="tremor seed")
    p.add_argument("--delta", type=float, default=0.006, help="spatial period Delta [m] (default 0.006)")
    p.set_defaults(run=_cmd_demo)

    p = sub.add_parser("sample", help="spatially sample a demonstration file (Alg. 1)")
    p.add_argument("demo", help="demonstration file (.csv, .npy, .mat)")
    p.add_argument("--delta", type=float, required=True, help="spatial period Delta [m]")
    p.add_argument("--append-last", action="store_true", help="append the final raw point")
    p.add_argument("-o", "--output", required=True, help="output CSV: t,s, then the sample columns")
    p.set_defaults(run=_cmd_sample)

    p = sub.add_parser("fit", help="fit a GDMP to a demonstration file and save it")
    p.add_argument("demo", help="demonstration file (.csv, .npy, .mat)")
    p.add_argument("--delta", type=float, required=True, help="spatial period Delta [m]")
    p.add_argument("--n-basis", type=int, default=22, help="number of RBFs (default 22)")
    p.add_argument("--append-last", action="store_true", help="append the final raw point")
    p.add_argument("-o", "--output", required=True, help="model file (.npz)")
    p.set_defaults(run=_cmd_fit)

    p = sub.add_parser("reproduce", help="roll a saved GDMP out under the original timing law")
    p.add_argument("model", help="model file written by 'gdmp fit'")
    p.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "Z"), help="new start")
    p.add_argument("--goal", type=float, nargs=3, metavar=("X", "Y", "Z"), help="new goal")
    p.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 0.001)")
    p.add_argument("-o", "--output", required=True, help="output CSV: t,x,y,z, velocities, accelerations")
    p.set_defaults(run=_cmd_reproduce)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``gdmp`` console script; returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        result = args.run(args)
    except ValueError as exc:
        print(f"gdmp: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
