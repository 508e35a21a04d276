"""Benchmark: closed-loop steps per second against batch size (pure-JAX robot and MJX Panda),
the raw ``mjx.step`` rate at the same batch as the reference, the Fig. 12 sweep, and the
phase-margin map.

Usage:
  python experiments/bench_closed_loop.py [--batches 1024 4096 65536] [--steps 2000] [--float32]
      [--mjx-batches 64 1024] [--fig12] [--host-devices N]

``--fig12`` times the sweep both ways: per human (8 calls of 4,800 loops, as before) and as one
``sweep_loops`` call over a zipped human axis, each with and after compilation, and checks that
their metrics agree.

The Fig. 12 sweep is 40 x 40 (m, b) x 3 t0 x 8 humans x 10 s at 1 kHz (38,400 loops,
3.8e8 steps); the margin map is 200 x 200 (m, b) x 3 t0 x 4 humans, timed after compilation.
"""

import argparse
import os
import sys
import time

if "--host-devices" in sys.argv:  # must be set before jax is imported
    n_host = sys.argv[sys.argv.index("--host-devices") + 1]
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n_host}").strip()

import jax
import jax.numpy as jnp
import numpy as np
from _common import best_time, write_json

from gdmp_jax.demos import make_demo
from gdmp_jax.hri import LoopConfig, loop_params, simulate
from gdmp_jax.io import fit_model
from gdmp_jax.sharding import shard_batch
from gdmp_jax.stability import margins
from gdmp_jax.sweep import HUMANS, sweep_loops



def random_params(path, n, seed=0):
    rng = np.random.default_rng(seed)
    humans = np.asarray(HUMANS)[rng.integers(0, len(HUMANS), n)]
    return loop_params(path, m=rng.uniform(0.2, 4, n), b=rng.uniform(1.7, 34, n), t0=rng.choice([0.0, 0.01, 0.02], n),
                       k_h=humans[:, 0], b_h=humans[:, 1], speed=0.1, tremor=0.5, seed=np.arange(n))


def loop_rate(path, batch, steps, robot=None, repeat=2):
    config = LoopConfig(duration=steps * 1e-3)
    params = random_params(path, batch)
    run = jax.vmap(lambda p: simulate(path, p, config, robot=robot)._replace(trajectory=None))
    go = lambda: jax.block_until_ready(shard_batch(run, params))  # noqa: E731
    go()
    return batch * steps / best_time(go, repeat)


def mjx_step_rate(batch, steps, repeat=2):
    import mujoco
    from mujoco import mjx

    from gdmp_jax.robot.panda import HOME, MODEL_PATH

    model = mujoco.MjModel.from_xml_path(MODEL_PATH)
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    mx = mjx.put_model(model)
    data = mjx.make_data(mx).replace(qpos=jnp.asarray(HOME), ctrl=jnp.asarray(HOME))
    batched = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), data)

    def roll(d):
        return jax.lax.scan(lambda d_, _: (mjx.step(mx, d_), None), d, None, length=steps)[0].qpos

    rolls = jax.vmap(roll)
    go = lambda: jax.block_until_ready(shard_batch(rolls, batched))  # noqa: E731
    go()
    return batch * steps / best_time(go, repeat)


FIG12 = {"m": np.linspace(0.2, 4, 40), "b": np.linspace(1.7, 34, 40), "t0": [0.0, 0.01, 0.02]}


def fig12_per_human(path):
    """The Fig. 12 sweep as before: one ``sweep_loops`` call of 4,800 loops per human."""
    return [sweep_loops(path, FIG12, LoopConfig(duration=10.0), fixed=dict(k_h=k_h, b_h=b_h, speed=0.1, tremor=0.5),
                        chunk=40 * 40 * 3, progress=False) for k_h, b_h in HUMANS]


def fig12_one_call(path):
    """The whole Fig. 12 sweep, the humans a zipped axis, in the chunks ``sweep_loops`` sizes."""
    return sweep_loops(path, {**FIG12, "k_h,b_h": HUMANS}, LoopConfig(duration=10.0),
                       fixed=dict(speed=0.1, tremor=0.5), progress=False)


def fig12_times(path) -> dict:
    """Wall times of both ways, each with compilation (first call) and after it, and the largest
    relative difference of their metrics."""
    times = {}
    for name, fn in (("per_human", fig12_per_human), ("one_call", fig12_one_call)):
        start = time.perf_counter()
        result = fn(path)
        first = time.perf_counter() - start
        start = time.perf_counter()
        fn(path)
        times[name] = {"first_call_s": first, "after_compilation_s": time.perf_counter() - start}
        times[name]["result"] = result
    per_human, one = times["per_human"].pop("result"), times["one_call"].pop("result")
    worst = 0.0
    for k, part in enumerate(per_human):
        for metric in ("cos_theta_rms", "sdot_rmsd", "effort", "tracking_error", "completion_time"):
            a, b = np.asarray(one[metric])[..., k], np.asarray(part[metric])
            same = (a == b) | (np.isnan(a) & np.isnan(b))  # a diverged loop is NaN both ways
            with np.errstate(invalid="ignore"):
                relative = np.where(same, 0.0, np.abs(a - b) / np.maximum(np.abs(b), 1e-12))
            worst = max(worst, float(np.max(np.where(np.isnan(relative), np.inf, relative))))
    times["max_relative_metric_difference"] = worst
    return times


def margin_map_time():
    m, b = np.meshgrid(np.linspace(0.2, 4, 200), np.linspace(1.7, 34, 200), indexing="ij")
    t0 = jnp.array([0.0, 0.01, 0.02])[:, None]
    k_h, b_h = jnp.array([100.0, 300.0, 800.0, 2000.0]), jnp.array([5.0, 10.0, 20.0, 30.0])
    fn = jax.jit(lambda m_, b_: margins(m_[..., None, None], b_[..., None, None], t0, k_h, b_h).phase_margin)
    args = (jnp.asarray(m), jnp.asarray(b))
    jax.block_until_ready(fn(*args))
    return best_time(lambda: jax.block_until_ready(fn(*args)), repeat=5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="*", default=[256, 1024, 4096])
    ap.add_argument("--mjx-batches", type=int, nargs="*", default=[64])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--mjx-steps", type=int, default=200)
    ap.add_argument("--float32", action="store_true")
    ap.add_argument("--fig12", action="store_true", help="time the full Fig. 12 sweep")
    ap.add_argument("--host-devices", type=int, default=1)
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    demo = make_demo("insertion")
    path = fit_model(demo.t, demo.y, 0.006).path
    if args.float32:
        path = jax.tree.map(lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x, path)
    rows = {"devices": len(jax.devices()), "dtype": str(path.weights.dtype), "pure_jax": {}, "mjx": {}}
    print(f"{'robot':<12}{'batch':>8}{'steps/s':>14}{'raw mjx.step/s':>16}{'ratio':>8}")
    for batch in args.batches:
        rate = loop_rate(path, batch, args.steps)
        rows["pure_jax"][batch] = rate
        print(f"{'pure JAX':<12}{batch:>8}{rate:>14.3e}")
    if args.mjx_batches:
        from gdmp_jax.robot.panda import PandaRobot, inverse_kinematics

        q0, _ = inverse_kinematics(np.asarray(path.start, dtype=float)[None])
        robot = PandaRobot(1e-3, q0[0])
        for batch in args.mjx_batches:
            rate = loop_rate(path, batch, args.mjx_steps, robot=robot)
            raw = mjx_step_rate(batch, args.mjx_steps)
            rows["mjx"][batch] = {"closed_loop_steps_per_s": rate, "raw_mjx_step_per_s": raw, "ratio": rate / raw}
            print(f"{'MJX Panda':<12}{batch:>8}{rate:>14.3e}{raw:>16.3e}{rate / raw:>8.2f}")
    rows["margin_map_200x200x3x4_s"] = margin_map_time()
    print(f"phase-margin map 200x200x3x4: {rows['margin_map_200x200x3x4_s'] * 1e3:.2f} ms after compilation")
    if args.fig12:
        rows["fig12"] = fig12_times(path)
        print(f"Fig. 12 sweep (40x40x3x8 loops, 10 s at 1 kHz): {rows['fig12']}")
    write_json(f"bench_closed_loop_{jax.default_backend()}{args.tag}.json", rows)


if __name__ == "__main__":
    main()
