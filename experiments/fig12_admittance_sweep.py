"""Fig. 12: cos(theta)_RMS and sdot_RMSD over m in [0.2, 4], b in [1.7, 34], for several humans
and delays, from batched closed loops (the human guides along the whole insertion path); also
the passivity residual, which is ~0 without delay and grows with it.

Usage: python experiments/fig12_admittance_sweep.py [--n 12] [--duration 8]
(the paper-sized sweep of the benchmark is --n 40 --humans 8 on the GPU)
"""

import argparse

import numpy as np
from _common import out_path, write_json

from gdmp_jax.demos import make_demo
from gdmp_jax.loop import LoopConfig
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.plots import plot_maps
from gdmp_jax.sweep import HUMANS, sweep_loops, write_csv



def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=12, help="grid points per admittance axis")
    ap.add_argument("--humans", type=int, default=2, help="how many of the 8 embedded humans")
    ap.add_argument("--duration", type=float, default=8.0)
    args = ap.parse_args()
    demo = make_demo("insertion")
    path = fit_model(demo.t, demo.y, 0.006).path
    grid = {"m": np.linspace(0.2, 4, args.n), "b": np.linspace(1.7, 34, args.n), "t0": [0.0, 0.01, 0.02]}
    files, summary = [], {}
    for k_h, b_h in HUMANS[: args.humans]:
        result = sweep_loops(path, grid, LoopConfig(duration=args.duration), fixed=dict(k_h=k_h, b_h=b_h, speed=0.1, tremor=0.5))
        tag = f"kh{k_h:g}_bh{b_h:g}"
        for metric in ("cos_theta_rms", "sdot_rmsd", "passivity_residual"):
            files.append(plot_maps(result, metric, out_path(f"fig12_{metric}_{tag}.png"), title=f"{metric}, K_h={k_h:g}, B_h={b_h:g}"))
        files.append(write_csv(out_path(f"fig12_{tag}.csv"), result))
        best = np.unravel_index(np.argmin(result["sdot_rmsd"][..., -1]), result["sdot_rmsd"].shape[:2])
        summary[tag] = {
            "cos_theta_rms_range": [float(result["cos_theta_rms"].min()), float(result["cos_theta_rms"].max())],
            "sdot_rmsd_range": [float(result["sdot_rmsd"].min()), float(result["sdot_rmsd"].max())],
            "smoothest_at_t0_0.02": {"m": float(grid["m"][best[0]]), "b": float(grid["b"][best[1]])},
            "all_finite": bool(np.all(result["finite"])),
            # Eq. (29) holds (residual ~ 0) without delay; the delay is where it breaks.
            "max_passivity_residual_by_t0": {f"{t0:g}": float(result["passivity_residual"][:, :, i].max()) for i, t0 in enumerate(grid["t0"])},
        }
    write_json("fig12_admittance_sweep.json", {"grid_n": args.n, "files": files, **summary})


if __name__ == "__main__":
    main()
