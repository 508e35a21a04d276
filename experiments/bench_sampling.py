"""Benchmark: spatial sampling of 256 demos x 20,000 samples, jit/vmap vs the NumPy Alg. 1 loop.

Usage: python experiments/bench_sampling.py [--batch 256] [--samples 20000] [--reference-demos 8]

The NumPy reference is timed on ``--reference-demos`` demos and scaled linearly to the batch
(it is a per-demo Python loop, so its cost is linear in the number of demos).
"""

import argparse

import jax
import numpy as np
from _common import best_time, write_json

from gdmp_jax.reference import spatial_sampling_numpy
from gdmp_jax.sampling import default_capacity, spatial_sampling

DELTA = 0.006


def make_batch(batch: int, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.broadcast_to(np.arange(n) * 1e-3, (batch, n)).copy()
    speed = np.abs(rng.normal(0.1, 0.05, size=(batch, n, 1)))  # ~0.1 m/s, 1 kHz
    steps = rng.normal(size=(batch, n, 3))
    steps /= np.linalg.norm(steps, axis=-1, keepdims=True)
    steps = np.cumsum(steps * 0.02, axis=1)  # a slowly turning direction
    steps /= np.linalg.norm(steps, axis=-1, keepdims=True)
    y = np.cumsum(steps * speed * 1e-3, axis=1)
    y[:, n // 3 : n // 2] = y[:, n // 3 : n // 3 + 1]  # a pause
    return t, y


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--samples", type=int, default=20_000)
    ap.add_argument("--reference-demos", type=int, default=8)
    args = ap.parse_args()
    t, y = make_batch(args.batch, args.samples)
    capacity = default_capacity(y, DELTA)
    fn = jax.jit(jax.vmap(lambda t_, y_: spatial_sampling(t_, y_, DELTA, capacity=capacity)))
    t_dev, y_dev = jax.device_put(t), jax.device_put(y)  # inputs already in JAX's memory, as the loop's are in NumPy's
    out = jax.block_until_ready(fn(t_dev, y_dev))
    ours = best_time(lambda: jax.block_until_ready(fn(t_dev, y_dev)))
    k = args.reference_demos
    ref = best_time(lambda: [spatial_sampling_numpy(t[i], y[i], DELTA) for i in range(k)], repeat=1) * args.batch / k
    s_ref, y_ref, _ = spatial_sampling_numpy(t[0], y[0], DELTA)
    c = int(out.count[0])
    agree = c == len(s_ref) and float(np.max(np.abs(np.asarray(out.y[0, :c]) - y_ref))) < 1e-12
    rows = {
        "batch": args.batch,
        "samples_per_demo": args.samples,
        "ours_s": ours,
        "numpy_reference_s": ref,
        "speedup": ref / ours,
        "raw_samples_per_s": args.batch * args.samples / ours,
        "agrees_with_reference": bool(agree),
    }
    print(f"{'method':<22}{'time [s]':>12}")
    print(f"{'gdmp_jax jit+vmap':<22}{ours:>12.4f}")
    print(f"{'NumPy Alg. 1 loop':<22}{ref:>12.4f}")
    print(f"speed-up: {ref / ours:.1f}x, agrees with reference: {agree}")
    write_json("bench_sampling.json", rows)


if __name__ == "__main__":
    main()
