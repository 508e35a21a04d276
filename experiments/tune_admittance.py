"""Gradient tuning of (m, b) against the paper's robust choice (2, 17) and a brute-force grid.

The batch: 3 humans x 3 delays, guiding along the insertion path and stopping at 2/3 of it,
with tremor. Writes the optimisation path over the objective map and the margin map (PNG)
and the costs of both searches (JSON).

Usage: python experiments/tune_admittance.py [--grid 16] [--steps 40] [--duration 4]
"""

import argparse
import time

import jax.numpy as jnp
import numpy as np
from _common import out_path, write_json

from gdmp_jax.demos import make_demo
from gdmp_jax.loop import LoopConfig
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.plots import save_figure, subplots
from gdmp_jax.stability import margins
from gdmp_jax.tuning import admittance_objective, grid_search, humans_by_delays, tune_admittance

HUMANS = np.array([(300.0, 10.0), (800.0, 20.0), (2000.0, 30.0)])
DELAYS = np.array([0.0, 0.01, 0.02])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=16)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--duration", type=float, default=4.0)
    args = ap.parse_args()
    demo = make_demo("insertion")
    path = fit_model(demo.t, demo.y, 0.006).path
    batch = humans_by_delays(path, HUMANS, DELAYS, speed=0.15, s_stop=0.4, tremor=0.5)
    config = LoopConfig(duration=args.duration, window=0.25)
    objective = admittance_objective(path, batch, config)
    start = time.perf_counter()
    tuned = tune_admittance(path, batch, config, steps=args.steps, progress=True)
    gradient_s = time.perf_counter() - start
    m_grid, b_grid = np.linspace(0.2, 4, args.grid), np.linspace(1.7, 34, args.grid)
    start = time.perf_counter()
    values, best = grid_search(objective, m_grid, b_grid, progress=True)
    grid_s = time.perf_counter() - start
    paper = float(objective(jnp.log(jnp.array([2.0, 17.0]))))
    pm_tuned = np.asarray(margins(tuned.m, tuned.b, batch.robot.t0, batch.human.k_h, batch.human.b_h).phase_margin)
    step_m, step_b = m_grid[1] - m_grid[0], b_grid[1] - b_grid[0]

    fig, axes = subplots(1, 2, figsize=(12, 5))
    mesh = axes[0].pcolormesh(m_grid, b_grid, values.T, shading="auto")
    fig.colorbar(mesh, ax=axes[0], label="J(m, b)")
    pm_min = np.min(np.asarray(margins(m_grid[:, None, None], b_grid[None, :, None], batch.robot.t0, batch.human.k_h, batch.human.b_h).phase_margin), axis=-1)
    mesh = axes[1].pcolormesh(m_grid, b_grid, pm_min.T, shading="auto", cmap="magma")
    fig.colorbar(mesh, ax=axes[1], label="min PM over the batch [deg]")
    for ax in axes:
        ax.plot(tuned.history[:, 0], tuned.history[:, 1], "w.-", lw=1, label="gradient path")
        ax.plot([2.0], [17.0], "c^", label="paper (2, 17)")
        ax.plot([best[0]], [best[1]], "rx", ms=10, label="best grid point")
        ax.set(xlabel="m [kg]", ylabel="b [N s/m]")
    axes[0].legend(fontsize=8)
    axes[0].set_title("objective (Fig. 12-like)")
    axes[1].set_title("phase margin (Fig. 16-like)")
    figure = save_figure(fig, out_path("tune_admittance.png"), dpi=100)
    write_json("tune_admittance.json", {
        "figure": figure,
        "tuned": {"m": tuned.m, "b": tuned.b, "objective": tuned.objective, "min_phase_margin_deg": float(pm_tuned.min())},
        "paper_2_17_objective": paper,
        "grid_best": {"m": best[0], "b": best[1], "objective": float(values.min())},
        "within_one_grid_step": bool(abs(tuned.m - best[0]) <= step_m + 1e-9 and abs(tuned.b - best[1]) <= step_b + 1e-9),
        "gradient": {"evaluations": tuned.evaluations, "wall_s": gradient_s},
        "grid": {"evaluations": int(values.size), "wall_s": grid_s},
    })


if __name__ == "__main__":
    main()
