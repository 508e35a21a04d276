"""Fig. 13: s(t) and P_r(t) for a stable (m = 2, b = 17) and an oscillating (m = 0.2, b = 1.7)
admittance, the human stopping at a point, robot delay 20 ms.

Usage: python experiments/fig13_stop_at_point.py
"""

import jax
from _common import out_path, write_json

from gdmp_jax.demos import make_demo
from gdmp_jax.loop import LoopConfig, loop_params, simulate
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.plots import plot_loop_traces
from gdmp_jax.stability import margins

CASES = {"stable m=2, b=17": (2.0, 17.0), "oscillating m=0.2, b=1.7": (0.2, 1.7)}
T0, K_H, B_H = 0.02, 500.0, 10.0


def main() -> None:
    demo = make_demo("insertion")
    path = fit_model(demo.t, demo.y, 0.006).path
    config = LoopConfig(duration=8.0, record=True)
    traces, summary = {}, {}
    for label, (m, b) in CASES.items():
        params = loop_params(path, m=m, b=b, t0=T0, k_h=K_H, b_h=B_H, speed=0.15, s_stop=0.3)
        out = jax.jit(lambda p: simulate(path, p, config))(params)
        traces[label] = out.trajectory
        summary[label] = {
            "phase_margin_deg": float(margins(m, b, T0, K_H, B_H).phase_margin),
            "sdot_tail_rms": float(out.sdot_tail_rms),
            "s_final": float(out.s_final),
            "passivity_residual": float(out.passivity_residual),
        }
    figure = plot_loop_traces(traces, out_path("fig13_stop_at_point.png"))
    write_json("fig13_stop_at_point.json", {"figure": figure, **summary})


if __name__ == "__main__":
    main()
