"""``gdmp demo``: the main job on an embedded demonstration: sample, fit, reproduce, adapt,
co-manipulate and plan the minimum-time phase, with figures and a ``summary.json``."""

from __future__ import annotations

import os
import sys
import threading
import time
from concurrent.futures import Future

import numpy as np

from gdmp_jax._files import write_json
from gdmp_jax.cli._common import subcommand
from gdmp_jax.cli._figures import Figures
from gdmp_jax.cli.plan import plan_json, plan_phase
from gdmp_jax.demos import DEMO_KINDS


def add_parser(subparsers) -> None:
    """Add ``gdmp demo`` to ``subparsers``."""
    p = subcommand(subparsers, "demo", run, "the main job on an embedded demonstration: sample, fit, reproduce, adapt",
                   folders=(("out", ("model.npz", "summary.json")),))
    p.add_argument("--out", default="gdmp_demo", help="output folder (default: gdmp_demo)")
    p.add_argument("--kind", default="insertion", choices=DEMO_KINDS,
                   help=f"embedded demonstration: {', '.join(DEMO_KINDS)} (default insertion)")
    p.add_argument("--seed", type=int, default=0, help="tremor seed")
    p.add_argument("--delta", type=float, default=0.006, help="spatial period Delta [m] (default 0.006)")


def _plan(model):
    """The min-time phase (eq. 23-26) under the phase limits and the Panda joint limits, and its replay."""
    from gdmp_jax.primitives.gdmp import rollout, with_joint_path

    model = with_joint_path(model)
    result = plan_phase(model, sdot_max=0.5, sddot_max=10.0, sdddot_max=100.0, joint_limits=True, n_cells=512)
    return result, rollout(model.path, result.phase, model.path.start, model.path.goal)


def _min_time(model, planned, out_dir, figures) -> dict:
    """The figures (to ``figures``, a :class:`~gdmp_jax.cli._figures.Figures`) and numbers of the
    min-time replay ``planned`` (:func:`_plan`)."""
    from gdmp_jax.phase import original_phase

    result, replay = planned
    original = original_phase(model.samples)
    figures.draw("plot_phase_profiles", {"demonstration": (original.t, original.s), "min-time (24) + (26)": (result.t, result.s)},
                 os.path.join(out_dir, "min_time_phase.png"))
    figures.draw("plot_constraint_ratios", result, os.path.join(out_dir, "min_time_ratios.png"))
    t = np.asarray(original.t)
    T_demo = float(t[-1] - t[0])
    return {**plan_json(result), "T_demonstration": T_demo, "reduction": 1 - float(result.T_f) / T_demo,
            "replay_goal_error_m": float(np.linalg.norm(np.asarray(replay.y)[-1] - np.asarray(model.path.goal)))}


def _in_background(fn, *args) -> Future:
    """``fn(*args)`` in a daemon thread (compilation and XLA release the GIL: the two cores
    compile and run the min-time solver and the rest of the demo side by side); its Future. A
    daemon, so that Ctrl-C or SIGTERM end the command at once."""
    future: Future = Future()

    def work():
        try:
            future.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001  (re-raised by future.result() in the main thread)
            future.set_exception(exc)

    threading.Thread(target=work, daemon=True).start()
    return future


def _comanipulation(path, out_dir, figures) -> dict:
    """A margin map and a stable and an oscillating co-manipulation loop (delay 20 ms); the map
    first, so that its figure (the costlier of the two) is drawn while the loops run."""
    from gdmp_jax import programs
    from gdmp_jax.loop import LoopConfig, loop_params, simulate
    from gdmp_jax.stability import margins
    from gdmp_jax.sweep import margin_map

    grid = {"m": np.linspace(0.2, 4, 100), "b": np.linspace(1.7, 34, 100), "t0": [0.0, 0.01, 0.02], "k_h": [500.0], "b_h": [10.0]}
    pm = margin_map(grid)
    figures.draw("plot_maps", pm, "phase_margin", os.path.join(out_dir, "phase_margin.png"),
                 overlay={"values": pm["phase_margin"], "level": 0.0, "label": "PM = 0"})
    config = LoopConfig(duration=6.0, record=True)
    run = programs.jit(lambda p: simulate(path, p, config))
    traces, result = {}, {}
    for label, (m, b) in {"m=2, b=17": (2.0, 17.0), "m=0.2, b=1.7": (0.2, 1.7)}.items():
        out = run(loop_params(path, m=m, b=b, t0=0.02, k_h=500.0, b_h=10.0, speed=0.15, s_stop=0.3))
        traces[label] = out.trajectory
        result[label] = {"phase_margin_deg": float(margins(m, b, 0.02, 500.0, 10.0).phase_margin),
                         "sdot_tail_rms": float(out.sdot_tail_rms), "effort_N": float(out.effort)}
    figures.draw("plot_loop_traces", traces, os.path.join(out_dir, "comanipulation.png"))
    return result


def run(args) -> dict:
    """Run the demo of ``args.kind`` into ``args.out``; the summary (also ``summary.json`` there)."""
    with Figures() as figures:  # forked first, before JAX starts: it draws while this process computes
        return _run(args, figures)


def _run(args, figures) -> dict:
    from gdmp_jax.demos import make_demo
    from gdmp_jax.io import save_model
    from gdmp_jax.path import curve
    from gdmp_jax.primitives.gdmp import fit_model, quality_summary
    from gdmp_jax.sampling import spatial_sampling
    from gdmp_jax.scenarios import spatial_adaptation

    start_time = time.perf_counter()
    os.makedirs(args.out, exist_ok=True)
    demo = make_demo(args.kind, seed=args.seed)
    model = fit_model(demo.t, demo.y, args.delta)
    save_model(os.path.join(args.out, "model.npz"), model)
    planned = _in_background(_plan, model)
    # at the capacity of the fine samples (enough for 4 delta): the fine sampling's program, not a second one
    coarse = spatial_sampling(demo.t, demo.y, 4 * args.delta, capacity=int(model.samples.s.shape[-1]))
    figures.draw("plot_spatial_sampling", demo.t, demo.y, model.samples, curve(model.path),
                 os.path.join(args.out, "spatial_sampling.png"), coarse)
    adaptation = spatial_adaptation(model)  # the costliest figure (three 3-D panels), queued first
    figures.draw("plot_spatial_adaptation", adaptation, os.path.join(args.out, "spatial_adaptation.png"))
    comanipulation = _comanipulation(model.path, args.out, figures)
    min_time = _min_time(model, planned.result(), args.out, figures)
    summary = {
        "demo": {"kind": args.kind, "samples": int(demo.t.shape[0]), "duration_s": float(demo.t[-1])},
        "comanipulation": comanipulation,
        "fit": {"delta": args.delta, **quality_summary(model.path, model.samples)},
        "min_time": min_time,
        "reproduction": adaptation.metrics,
        "figures": figures.files(),
        "wall_time_s": round(time.perf_counter() - start_time, 2),
    }
    write_json(os.path.join(args.out, "summary.json"), summary)
    print(f"wrote {len(summary['figures'])} figures, model.npz and summary.json to {os.path.abspath(args.out)}", file=sys.stderr)
    return summary
