"""Fig. 4: spatial sampling of a demonstration with pauses, at Delta and 4 Delta.

Usage: python experiments/fig04_spatial_sampling.py   (writes results/fig04_*.png and .json)
"""

import numpy as np
from _common import out_path, write_json

from gdmp_jax.demos import make_demo
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.plots import plot_spatial_sampling
from gdmp_jax.sampling import spatial_sampling

DELTA = 0.006


def main() -> None:
    demo = make_demo("insertion")
    model = fit_model(demo.t, demo.y, DELTA)
    coarse = spatial_sampling(demo.t, demo.y, 4 * DELTA)
    figure = plot_spatial_sampling(demo.t, demo.y, model.samples, model.path, out_path("fig04_spatial_sampling.png"), coarse)
    c = int(model.samples.count)
    chords = np.linalg.norm(np.diff(np.asarray(model.samples.y)[:c], axis=0), axis=1)
    write_json(
        "fig04_spatial_sampling.json",
        {
            "figure": figure,
            "raw_samples": int(demo.t.shape[0]),
            "polyline_length_m": float(np.sum(np.linalg.norm(np.diff(demo.y, axis=0), axis=1))),
            "spatial_samples": c,
            "spatial_samples_4delta": int(coarse.count),
            "s_f_m": float(model.path.s_f),
            "max_chord_error_m": float(np.max(np.abs(chords - DELTA))),
        },
    )


if __name__ == "__main__":
    main()
