"""Fig. 15: Nyquist curves of eq. (41) for a few admittances and delays.

Usage: python experiments/fig15_nyquist.py
"""

from _common import out_path, write_json

from gdmp_jax.plots import plot_nyquist
from gdmp_jax.stability import margins, nyquist

K_H, B_H = 500.0, 10.0
CASES = [(2.0, 17.0, 0.0), (2.0, 17.0, 0.02), (0.2, 1.7, 0.0), (0.2, 1.7, 0.02)]


def main() -> None:
    curves, summary = {}, {}
    for m, b, t0 in CASES:
        label = f"m={m:g}, b={b:g}, t0={t0:g}"
        _, curves[label] = nyquist(m, b, t0, K_H, B_H)
        r = margins(m, b, t0, K_H, B_H)
        summary[label] = {"phase_margin_deg": float(r.phase_margin), "crossover_rad_s": float(r.crossover), "delay_margin_s": float(r.delay_margin)}
    figure = plot_nyquist(curves, out_path("fig15_nyquist.png"))
    write_json("fig15_nyquist.json", {"figure": figure, "k_h": K_H, "b_h": B_H, **summary})


if __name__ == "__main__":
    main()
