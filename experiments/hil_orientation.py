"""Co-manipulation with a varying orientation (the paper's open question, Sect. 8): does the
force stay consistent with the path when the hand also turns along it?

The tremor-free insertion with a 0.94 rad turn of the hand (``demos.with_orientation``) is
fitted as a GDMP with ``R*(s)``. The same HIL loop (eq. 27, m = 2, b = 17, the human's
intention moving along the path at 0.1 m/s, two arms 300/10 and 800/20, three seeds with 0.5 N
tremor) runs on the MJX Panda twice: its 6-D differential IK turning the hand to ``R*(s)``
(the table point nearest the command), and holding the start orientation all along. Measured
per case: cos theta_RMS (the force's alignment with the path tangent), the effort ||F_h||, the
effort off the motion, the tracking error and the completion time.

Usage: python experiments/hil_orientation.py [--duration 9] [--out DIR]
"""

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import out_path, write_json

from gdmp_jax.demos import make_demo, with_orientation
from gdmp_jax.loop import LoopConfig, loop_params, simulate
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.orientation import evaluate_orientation
from gdmp_jax.path import evaluate
from gdmp_jax.quaternion import to_matrix
from gdmp_jax import robot as robots

HUMANS = ((300.0, 10.0), (800.0, 20.0))
SEEDS = (0, 1, 2)
METRICS = ("cos_theta_rms", "effort", "effort_lateral", "tracking_error", "completion_time")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=9.0, help="simulated time per loop [s]")
    ap.add_argument("--out", default=None, help="output folder (default results/)")
    args = ap.parse_args()
    demo = with_orientation(make_demo("insertion", tremor=0.0))
    model = fit_model(demo.t, demo.y, 0.006)
    path = model.path
    s = jnp.linspace(0.0, float(path.s_f), 400)
    positions = evaluate(path, s, order=0)[0]
    turning = to_matrix(evaluate_orientation(model.orientation, s)[0])
    cases = {"varying": turning, "fixed": jnp.broadcast_to(turning[0], turning.shape)}
    grid = np.array([(k, b, seed) for k, b in HUMANS for seed in SEEDS])
    params = loop_params(path, m=2.0, b=17.0, k_h=grid[:, 0], b_h=grid[:, 1], seed=grid[:, 2].astype(int),
                         speed=0.1, tremor=0.5)
    config = LoopConfig(duration=args.duration)
    result, walls = {}, {}
    for name, rotations in cases.items():
        robot = robots.build("panda", path, dt=1e-3, orientation=(positions, rotations))
        start = time.perf_counter()
        out = jax.block_until_ready(jax.jit(jax.vmap(lambda p, r=robot: simulate(path, p, config, robot=r)))(params))
        walls[name] = time.perf_counter() - start
        result[name] = {m: float(np.mean(getattr(out, m))) for m in METRICS}
        result[name]["finite"] = bool(np.all(out.finite))
        print(name, result[name], f"({walls[name]:.1f} s for {len(grid)} loops incl. compilation)")
    where = os.path.abspath(os.path.join(args.out, "hil_orientation.json")) if args.out else out_path("hil_orientation.json")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    write_json(where, {"cases": result, "turn_rad": float(np.linalg.norm(np.asarray(model.orientation.rotation.goal))),
                       "humans": HUMANS, "seeds": list(SEEDS), "duration_s": args.duration, "wall_s": walls})


if __name__ == "__main__":
    main()
