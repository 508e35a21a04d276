"""Benchmark: 4,096 GDMP rollouts of 5 s at 1 kHz, batched with vmap, vs a NumPy loop.

Usage: python experiments/bench_rollout.py [--batch 4096] [--duration 5] [--method rk4] [--unroll 8]

Each rollout has its own goal and its own phase speed. The NumPy reference integrates the same
system (eq. 15) with the same method in a Python loop for a few rollouts (its rate is per step).
"""

import argparse
import os
import sys

if "--host-devices" in sys.argv:  # must be set before jax is imported
    n_host = sys.argv[sys.argv.index("--host-devices") + 1]
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n_host}").strip()

import jax
import jax.numpy as jnp
import numpy as np
from _common import best_time, write_json

from gdmp_jax.demos import make_demo
from gdmp_jax.primitives.gdmp import reference, rollout
from gdmp_jax.scaling import default_gains, scaling
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.phase import Phase
from gdmp_jax.sharding import shard_batch


def batch_inputs(path, batch: int, duration: float, dt: float = 1e-3):
    t = jnp.arange(0.0, duration + dt / 2, dt)
    rng = np.random.default_rng(0)
    goals = path.goal + jnp.asarray(rng.uniform(-0.05, 0.05, (batch, 3)))
    travel = jnp.asarray(rng.uniform(0.6, 1.0, batch)) * duration  # each rollout its own speed
    u = jnp.clip(t[None] / travel[:, None], 0.0, 1.0)
    s = path.s_f * u**3 * (10 - 15 * u + 6 * u**2)
    sdot = path.s_f * 30 * u**2 * (1 - u) ** 2 / travel[:, None]
    sddot = path.s_f * 60 * u * (1 - u) * (1 - 2 * u) / travel[:, None] ** 2
    return t, goals, Phase(jnp.broadcast_to(t, s.shape), s, sdot, sddot)


def numpy_rollout(path, phase, goal, gains, method="rk4"):
    """Eq. (15) in a NumPy loop (RK4 or semi-implicit Euler), with the drive ``y_ref'' + A y_ref' + A B y_ref``."""
    eta = scaling(path, path.start, goal)
    a, ab = np.asarray(gains.alpha), np.asarray(gains.alpha * gains.beta)

    def driving(s, sdot, sddot):
        y_ref, ydot_ref, yddot_ref, _ = (np.asarray(v) for v in reference(path, s, sdot, sddot, eta, goal))
        return yddot_ref + a * ydot_ref + ab * y_ref

    drive = driving(phase.s, phase.sdot, phase.sddot)
    mid = driving(*(0.5 * (x[1:] + x[:-1]) for x in (phase.s, phase.sdot, phase.sddot)))
    dt = float(phase.t[1] - phase.t[0])
    y, v = np.asarray(path.start, dtype=float).copy(), np.zeros(3)
    acc = lambda y_, v_, u_: u_ - a * v_ - ab * y_  # noqa: E731
    for k in range(len(drive) - 1):
        if method == "euler":
            v = v + dt * acc(y, v, drive[k])
            y = y + dt * v
            continue
        k1v, k1a = v, acc(y, v, drive[k])
        k2v, k2a = v + 0.5 * dt * k1a, acc(y + 0.5 * dt * k1v, v + 0.5 * dt * k1a, mid[k])
        k3v, k3a = v + 0.5 * dt * k2a, acc(y + 0.5 * dt * k2v, v + 0.5 * dt * k2a, mid[k])
        k4v, k4a = v + dt * k3a, acc(y + dt * k3v, v + dt * k3a, drive[k + 1])
        y = y + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        v = v + dt / 6 * (k1a + 2 * k2a + 2 * k3a + k4a)
    return y


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--method", default="rk4", choices=["rk4", "euler"])
    ap.add_argument("--unroll", type=int, default=8)
    ap.add_argument("--float32", action="store_true", help="run the batch in float32")
    ap.add_argument("--reference-rollouts", type=int, default=2)
    ap.add_argument("--host-devices", type=int, default=1, help="split the CPU into N devices (one per core)")
    args = ap.parse_args()
    demo = make_demo("curve")
    path = fit_model(demo.t, demo.y, 0.006).path
    t, goals, phase = batch_inputs(path, args.batch, args.duration)
    if args.float32:
        to32 = lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x  # noqa: E731
        path, goals, phase = jax.tree.map(to32, (path, goals, phase))

    run = lambda g, p: rollout(path, p, path.start, g, method=args.method, final_only=True, unroll=args.unroll).y[-1]  # noqa: E731
    batched = jax.vmap(run)

    def final_positions(goals, phase):
        return shard_batch(batched, goals, phase)

    out = jax.block_until_ready(final_positions(goals, phase))
    ours = best_time(lambda: jax.block_until_ready(final_positions(goals, phase)))
    steps = args.batch * (t.shape[0] - 1)
    k = args.reference_rollouts
    gains = default_gains(3)
    ref = best_time(
        lambda: [numpy_rollout(path, jax.tree.map(lambda x: x[i], phase), goals[i], gains, args.method) for i in range(k)], repeat=1
    )
    ref_rate = k * (t.shape[0] - 1) / ref
    check = numpy_rollout(path, jax.tree.map(lambda x: x[0], phase), goals[0], gains, args.method)
    err = float(np.max(np.abs(np.asarray(out[0]) - check)))
    rows = {
        "batch": args.batch,
        "steps_per_rollout": int(t.shape[0] - 1),
        "method": args.method,
        "dtype": str(out.dtype),
        "devices": len(jax.devices()),
        "ours_s": ours,
        "ours_steps_per_s": steps / ours,
        "numpy_steps_per_s": ref_rate,
        "speedup": steps / ours / ref_rate,
        "final_position_difference_m": err,
    }
    print(f"{'method':<24}{'steps/s':>14}")
    print(f"{'gdmp_jax vmap+scan':<24}{steps / ours:>14.3e}")
    print(f"{'NumPy loop (same method)':<24}{ref_rate:>14.3e}")
    print(f"speed-up: {steps / ours / ref_rate:.0f}x; final positions agree to {err:.1e} m")
    suffix = f"_{args.method}_unroll{args.unroll}" + ("_f32" if args.float32 else "") + (f"_{len(jax.devices())}dev" if len(jax.devices()) > 1 else "")
    write_json(f"bench_rollout_{jax.default_backend()}{suffix}.json", rows)


if __name__ == "__main__":
    main()
