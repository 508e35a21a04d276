"""Benchmark: closed-loop steps per second against batch size (pure-JAX robot and MJX Panda),
the raw ``mjx.step`` rate at the same batch as the reference, the Fig. 12 sweep, and the
phase-margin map.

Usage:
  python experiments/bench_closed_loop.py [--batches 1024 4096 65536] [--steps 2000] [--float32]
      [--mjx-batches 64 1024] [--mjx-impls jax warp] [--mjx-solver off on] [--fig12] [--host-devices N]
      [--fused-batches 65536 --block 128 --warps 4]

``--mjx-impls jax warp`` runs the Panda loop and the raw step on MJX's JAX implementation and
on MuJoCo Warp at each batch and solver setting, and compares the loops' metrics.

``--fig12`` times the sweep three ways: per human (8 calls of 4,800 loops, as before), as one
``sweep_loops`` call over a zipped human axis (the scan) and as one call of the fused kernel,
each with and after compilation, and compares their metrics with the per-human scan's.

``--fused-batches`` times the fused kernel (:mod:`gdmp_jax.loop.fused`) against the scan at the
same batch and steps, in the same process, compares every metric, and counts the kernel's
operations per loop step (the roofline's numerator).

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

from gdmp_jax.loop import fused as fused_loop
from gdmp_jax import robot as robots
from gdmp_jax.demos import make_demo
from gdmp_jax.loop import LoopConfig, loop_params, simulate
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.sharding import shard_batch
from gdmp_jax.stability import margins
from gdmp_jax.sweep import HUMANS, METRIC_NAMES, margin_map, sweep_loops



def random_params(path, n, seed=0):
    rng = np.random.default_rng(seed)
    humans = np.asarray(HUMANS)[rng.integers(0, len(HUMANS), n)]
    return loop_params(path, m=rng.uniform(0.2, 4, n), b=rng.uniform(1.7, 34, n), t0=rng.choice([0.0, 0.01, 0.02], n),
                       k_h=humans[:, 0], b_h=humans[:, 1], speed=0.1, tremor=0.5, seed=np.arange(n))


def batched_loops(path, config, robot=None):
    """``params -> LoopMetrics`` for a batch of loops: the vmapped scan, the reference."""
    return jax.vmap(lambda p: simulate(path, p, config, robot=robot)._replace(trajectory=None))


def loop_rate(path, batch, steps, robot=None, repeat=2, with_results=False):
    """Closed-loop steps per second at ``batch`` loops (and, ``with_results``, their metrics)."""
    config = LoopConfig(duration=steps * 1e-3, window=min(0.5, steps * 1e-3 / 2))
    params = random_params(path, batch)
    run = batched_loops(path, config, robot)
    go = lambda: jax.block_until_ready(shard_batch(run, params))  # noqa: E731
    results = go()
    rate = batch * steps / best_time(go, repeat)
    return (rate, results) if with_results else rate


def mjx_step_rate(batch, steps, robot, repeat=2):
    """The raw ``mjx.step`` rate of ``robot``'s own MuJoCo model (its implementation, options and
    timestep) from its state at rest (``robot.init``: the pose ``q0`` and the actuators' rest
    command, the servos' targets or the motors' gravity torques), batched by ``vmap``."""
    from mujoco import mjx

    def roll(_):
        return jax.lax.scan(lambda d_, _: (mjx.step(robot.model, d_), None), robot.init(None, None), None,
                            length=steps)[0].qpos

    rolls = jax.vmap(roll)
    go = lambda: jax.block_until_ready(shard_batch(rolls, jnp.arange(batch)))  # noqa: E731
    go()
    return batch * steps / best_time(go, repeat)


FIG12 = {"m": np.linspace(0.2, 4, 40), "b": np.linspace(1.7, 34, 40), "t0": [0.0, 0.01, 0.02]}


def fig12_per_human(path):
    """The Fig. 12 sweep as before: one ``sweep_loops`` call of 4,800 loops per human."""
    return [sweep_loops(path, FIG12, LoopConfig(duration=10.0), fixed=dict(k_h=k_h, b_h=b_h, speed=0.1, tremor=0.5),
                        chunk=40 * 40 * 3, progress=False) for k_h, b_h in HUMANS]


def fig12_one_call(path, engine="scan"):
    """The whole Fig. 12 sweep, the humans a zipped axis, in the chunks ``sweep_loops`` sizes."""
    return sweep_loops(path, {**FIG12, "k_h,b_h": HUMANS}, LoopConfig(duration=10.0),
                       fixed=dict(speed=0.1, tremor=0.5), progress=False, engine=engine)


def agreement(reference, other, mask=None, names=METRIC_NAMES, tol=1e-5) -> dict:
    """How far ``other``'s metrics are from ``reference``'s (dicts or LoopMetrics of equal
    shapes), over the loops of ``mask`` (default all): the share of loops whose ``finite`` flags
    agree, and per metric over the loops finite in both, the largest relative difference (to
    ``max(|reference|, 1e-6 max|reference|)``) and the share within ``tol``."""
    get = (lambda r, n: np.asarray(r[n]).ravel()) if isinstance(reference, dict) else (
        lambda r, n: np.asarray(getattr(r, n)).ravel())
    keep = np.ones_like(get(reference, "finite")) if mask is None else np.asarray(mask).ravel()
    finite_a, finite_b = get(reference, "finite")[keep], get(other, "finite")[keep]
    both = np.zeros_like(keep)
    both[keep] = finite_a & finite_b
    out = {"loops": int(finite_a.size), "finite_flags_agree": float(np.mean(finite_a == finite_b)),
           "finite_in_both": int(both.sum()), "metrics": {}}
    within_all = np.ones(int(both.sum()), bool)
    out["loops"] = int(keep.sum())
    for name in names:
        if name == "finite":
            continue
        a, b = (get(r, name)[both].astype(float) for r in (reference, other))
        scale = np.maximum(np.abs(a), 1e-6 * max(float(np.max(np.abs(a), initial=0.0)), 1e-30))
        relative = np.abs(a - b) / scale
        within_all &= relative <= tol
        out["metrics"][name] = {"max_relative": float(np.max(relative, initial=0.0)),
                                "share_within_tol": float(np.mean(relative <= tol)) if relative.size else 1.0}
    out["share_all_metrics_within_tol"] = float(np.mean(within_all)) if within_all.size else 1.0
    out["tol"] = tol
    return out


def fig12_times(path) -> dict:
    """Wall times of both ways, each with compilation (first call) and after it, and the largest
    relative difference of their metrics."""
    times = {}
    ways = [("per_human", fig12_per_human), ("one_call", fig12_one_call)]
    if fused_loop.fused_available():
        ways.append(("fused_one_call", lambda p: fig12_one_call(p, engine="fused")))
    for name, fn in ways:
        start = time.perf_counter()
        result = fn(path)
        first = time.perf_counter() - start
        start = time.perf_counter()
        fn(path)
        times[name] = {"first_call_s": first, "after_compilation_s": time.perf_counter() - start}
        times[name]["result"] = result
    per_human, one = times["per_human"].pop("result"), times["one_call"].pop("result")
    if "fused_one_call" in times:
        fused = times["fused_one_call"].pop("result")
        times["fused_vs_scan_agreement"] = agreement(one, fused)
        grid = {**FIG12, "k_h,b_h": HUMANS}
        pm = margin_map({"m": grid["m"], "b": grid["b"], "t0": grid["t0"], "k_h": np.asarray(HUMANS)[:, 0],
                         "b_h": np.asarray(HUMANS)[:, 1]})["phase_margin"]
        # margin_map spans k_h and b_h as two axes: the zipped humans are its diagonal
        pm = pm[..., np.arange(len(HUMANS)), np.arange(len(HUMANS))]
        times["fused_vs_scan_agreement_stable"] = agreement(one, fused, pm > 5.0)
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


def fused_comparison(path, batch, steps, block, warps, reference_path=None, repeat=2) -> dict:
    """The fused kernel against the vmapped scan at the same batch and steps: both rates (the
    fused one also through ``simulate_fused``, which checks the parameters on the host first),
    their ratio, the first-call times and the metrics' agreement. With a float64 ``reference_path``
    (``path`` being float32), both are also compared with the float64 scan of the same loops:
    how far float32 itself takes each from the exact loop."""
    config = LoopConfig(duration=steps * 1e-3)
    params = random_params(path, batch)
    scan = jax.jit(batched_loops(path, config))
    fused = fused_loop.fused_loops(path, config, block=block, num_warps=warps)
    ways = {"scan": lambda: jax.block_until_ready(scan(params)), "fused": lambda: jax.block_until_ready(fused(params)),
            "fused_with_checks": lambda: jax.block_until_ready(fused_loop.simulate_fused(path, params, config,
                                                                                         block=block, num_warps=warps))}
    row, results = {"batch": batch, "steps": steps, "block": block, "warps": warps}, {}
    for name, go in ways.items():
        start = time.perf_counter()
        results[name] = go()
        row[f"{name}_first_call_s"] = time.perf_counter() - start
        row[f"{name}_steps_per_s"] = batch * steps / best_time(go, repeat)
    row["ratio"] = row["fused_steps_per_s"] / row["scan_steps_per_s"]
    row["agreement"] = agreement(results["scan"], results["fused"])
    row["agreement_stable"] = agreement(results["scan"], results["fused"], stable(params))
    if reference_path is not None:
        exact_params = jax.tree.map(lambda x: x.astype(reference_path.weights.dtype) if x.dtype == path.weights.dtype
                                    else x, params)  # the float32 values, in float64
        exact = jax.jit(batched_loops(reference_path, config))(exact_params)
        for name in ("scan", "fused"):
            row[f"{name}_vs_float64_stable"] = agreement(exact, results[name], stable(params))
    return row


def stable(params, margin_deg=5.0):
    """The loops whose phase margin by eq. (41) exceeds ``margin_deg``. In a loop that the
    delay destabilises, rounding differences grow with the oscillation, so two float32
    implementations can agree to 1e-5 only on the others."""
    adm, rob, hum = params.admittance, params.robot, params.human
    return np.asarray(margins(adm.m, adm.b, rob.t0, hum.k_h, hum.b_h).phase_margin) > margin_deg


def kernel_step_ops(path, config=LoopConfig(duration=1.0)) -> dict:
    """The fused kernel's operations per loop per step, by primitive, from its jaxpr (each
    operation acts on one value per loop): the step is the largest loop body of the kernel."""
    from gdmp_jax.scaling import default_gains

    params = loop_params(path, m=np.ones(2))
    constants, table = fused_loop._path_arrays(path, config, default_gains(3), path.start, path.goal)
    jaxpr = jax.make_jaxpr(lambda c, t, q: fused_loop._run(c, t, q, config=config, block=2, num_warps=1,
                                                           interpret=True))(constants, table, params).jaxpr

    def subjaxprs(eqn):
        for value in eqn.params.values():
            for item in value if isinstance(value, (tuple, list)) else [value]:
                inner = getattr(item, "jaxpr", item)
                if hasattr(inner, "eqns"):
                    yield inner

    def walk(j, counts):
        for eqn in j.eqns:
            subs = list(subjaxprs(eqn))
            if subs:
                for sub in subs:
                    walk(sub, counts)
            else:
                counts[eqn.primitive.name] = counts.get(eqn.primitive.name, 0) + 1
        return counts

    def find(j, name):
        for eqn in j.eqns:
            if eqn.primitive.name == name:
                yield eqn
            for sub in subjaxprs(eqn):
                yield from find(sub, name)

    kernel = next(find(jaxpr, "pallas_call")).params["jaxpr"]
    loops = [e.params["body_jaxpr"].jaxpr for e in find(kernel, "while")]
    step = max(loops, key=lambda j: len(j.eqns))
    counts = walk(step, {})
    transcendental = sum(counts.get(n, 0) for n in ("sin", "cos", "sqrt", "exp", "expm1", "log"))
    arithmetic = sum(counts.get(n, 0) for n in ("add", "sub", "mul", "div", "max", "min", "neg", "abs", "integer_pow",
                                                 "floor", "clamp", "select_n", "lt", "gt", "le", "ge", "eq", "ne",
                                                 "and", "or", "not", "rem", "convert_element_type", "is_finite"))
    return {"by_primitive": dict(sorted(counts.items())), "arithmetic": arithmetic, "transcendental": transcendental,
            "loads": counts.get("get", 0), "stores": counts.get("swap", 0)}


def roofline(ops: dict, itemsize: int, batch: int, capacity: int) -> dict:
    """Bounds on the fused loop's rate on one H100 SXM (datasheet: 132 SMs x 128 FP32 lanes at
    1.98 GHz = 3.35e13 FP32 instructions/s, 3.35 TB/s HBM3, 50 MB L2). Each transcendental is
    costed at 20 instructions (libdevice's sin/cos/sqrt paths, an estimate); the delay line moves
    12 values per step (6 stores, 6 gathers), from HBM once the batch's lines outgrow the L2; the
    path table is read by vector loads of 4 values, from the L1 (the kernel's own measure:
    ncu's L1/TEX throughput)."""
    instructions = ops["arithmetic"] + 20 * ops["transcendental"]
    delay_bytes = 12 * itemsize
    line_bytes = batch * 6 * capacity * itemsize
    return {"instructions_per_step": instructions, "compute_bound_steps_per_s": 3.35e13 / instructions,
            "delay_line_bytes_per_step": delay_bytes, "delay_lines_total_bytes": line_bytes,
            "hbm_bound_steps_per_s": 3.35e12 / delay_bytes,
            "table_vector_loads_per_step": ops["loads"] - 6}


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
    ap.add_argument("--robot", default="panda", choices=["panda", "panda-position"],
                    help="the MJX arm of the MJX rows (panda: torque controlled; panda-position: position actuators)")
    ap.add_argument("--mjx-impls", nargs="+", default=["jax"], choices=["jax", "warp"],
                    help="MJX implementations of the Panda (warp: MuJoCo Warp, needs warp-lang)")
    ap.add_argument("--mjx-solver", nargs="+", default=["off"], choices=["off", "on"],
                    help="the constraint solver (joint limits) off (free space) and/or on")
    ap.add_argument("--float32", action="store_true")
    ap.add_argument("--fig12", action="store_true", help="time the full Fig. 12 sweep")
    ap.add_argument("--host-devices", type=int, default=1)
    ap.add_argument("--fused-batches", type=int, nargs="*", default=[])
    ap.add_argument("--block", type=int, default=128, help="loops per fused-kernel instance")
    ap.add_argument("--warps", type=int, default=4, help="warps per fused-kernel instance")
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    demo = make_demo("insertion")
    path = path64 = fit_model(demo.t, demo.y, 0.006).path
    if args.float32:
        path = jax.tree.map(lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x, path)
    rows = {"devices": len(jax.devices()), "dtype": str(path.weights.dtype), "robot": args.robot, "pure_jax": {},
            "mjx": {}}
    print(f"{'robot':<12}{'batch':>8}{'steps/s':>14}{'raw mjx.step/s':>16}{'ratio':>8}")
    for batch in args.batches:
        rate = loop_rate(path, batch, args.steps)
        rows["pure_jax"][batch] = rate
        print(f"{'pure JAX':<12}{batch:>8}{rate:>14.3e}")
    if args.mjx_batches:
        for solver in args.mjx_solver:
            for batch in args.mjx_batches:
                results = {}
                for impl in args.mjx_impls:
                    robot = robots.build(args.robot, path, dt=1e-3, impl=impl, joint_limits=solver == "on")
                    rate, results[impl] = loop_rate(path, batch, args.mjx_steps, robot=robot, with_results=True)
                    raw = mjx_step_rate(batch, args.mjx_steps, robot)
                    row = {"closed_loop_steps_per_s": rate, "raw_mjx_step_per_s": raw, "ratio": rate / raw}
                    if impl != args.mjx_impls[0]:  # against the first implementation, same loops, same run
                        base = rows["mjx"][f"{args.mjx_impls[0]}_solver_{solver}"][batch]
                        row["loop_speedup"] = rate / base["closed_loop_steps_per_s"]
                        row["raw_step_speedup"] = raw / base["raw_mjx_step_per_s"]
                        row["agreement_1e-3"] = agreement(results[args.mjx_impls[0]], results[impl], tol=1e-3)
                    rows["mjx"].setdefault(f"{impl}_solver_{solver}", {})[batch] = row
                    print(f"{'MJX ' + impl + ' ' + solver:<16}{batch:>8}{rate:>14.3e}{raw:>16.3e}{rate / raw:>8.2f}")
    if args.fused_batches:
        ops = kernel_step_ops(path)
        rows["fused"] = {"ops_per_step": ops, "batches": {}}
        print(f"fused kernel, per loop step: {ops['arithmetic']} arithmetic, {ops['transcendental']} transcendental, "
              f"{ops['loads']} loads, {ops['stores']} stores")
        from gdmp_jax.robot.tracking import CommandPath

        for batch in args.fused_batches:
            row = fused_comparison(path, batch, args.steps, args.block, args.warps,
                                   reference_path=path64 if args.float32 else None)
            row["roofline"] = roofline(ops, np.dtype(path.weights.dtype).itemsize, batch, CommandPath().capacity)
            rows["fused"]["batches"][batch] = row
            print(f"{'fused':<12}{batch:>8}{row['fused_steps_per_s']:>14.3e}  scan {row['scan_steps_per_s']:.3e}  "
                  f"ratio {row['ratio']:.2f}  all metrics within 1e-5: "
                  f"{row['agreement']['share_all_metrics_within_tol']:.4f} "
                  f"(stable loops: {row['agreement_stable']['share_all_metrics_within_tol']:.4f})")
    rows["margin_map_200x200x3x4_s"] = margin_map_time()
    print(f"phase-margin map 200x200x3x4: {rows['margin_map_200x200x3x4_s'] * 1e3:.2f} ms after compilation")
    if args.fig12:
        rows["fig12"] = fig12_times(path)
        print(f"Fig. 12 sweep (40x40x3x8 loops, 10 s at 1 kHz): {rows['fig12']}")
    write_json(f"bench_closed_loop_{jax.default_backend()}{args.tag}.json", rows)


if __name__ == "__main__":
    main()
