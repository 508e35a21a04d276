"""Fig. 3: spatial adaptation of the GDMP to (a) a new goal, (b) a new start, (c) an obstacle.

Usage: python experiments/fig03_spatial_adaptation.py   (writes results/fig03_*.png and .json)
"""

from _common import out_path, write_json

from gdmp_jax.demos import make_demo
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.plots import plot_spatial_adaptation
from gdmp_jax.scenarios import spatial_adaptation


def main() -> None:
    demo = make_demo("curve")
    model = fit_model(demo.t, demo.y, 0.006)
    adaptation = spatial_adaptation(model)
    figure = plot_spatial_adaptation(adaptation, out_path("fig03_spatial_adaptation.png"))
    write_json("fig03_spatial_adaptation.json", {"figure": figure, **adaptation.metrics})


if __name__ == "__main__":
    main()
