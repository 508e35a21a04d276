"""The fused closed-loop kernel (gdmp_jax.loop.fused) against the lax.scan loop (gdmp_jax.loop.simulate).

On the CPU the kernel runs in Pallas' interpreter: the same kernel body, the same arithmetic,
so float64 results must equal the scan's to rounding (rtol 1e-10: both evaluate the same
expressions in the same order; only the compiler's fusion may reassociate). On the GPU the
benchmark (experiments/bench_closed_loop.py --fused-batches) makes the same comparison.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax.loop import simulate_fused
from gdmp_jax.loop import LoopConfig, loop_params, simulate
from gdmp_jax.sweep import METRIC_NAMES, sweep_loops

CONFIG = LoopConfig(duration=0.8, window=0.2)


def _random_loops(path, n, seed):
    """Every feature of the loop at once: delays (0 to max), filters, tremor, wander, moving and
    fixed intentions, late starts, early stops and turns."""
    rng = np.random.default_rng(seed)
    s_f = float(path.s_f)
    moving = rng.random(n) < 0.75
    target = np.asarray(path.goal) + rng.normal(scale=0.02, size=(n, 3))
    return loop_params(
        path, m=rng.uniform(0.3, 4.0, n), b=rng.uniform(2.0, 34.0, n), t0=rng.integers(0, 51, n) * 1e-3,
        tau=np.where(rng.random(n) < 0.5, 0.0, rng.uniform(1e-3, 0.05, n)), k_h=rng.uniform(50.0, 2000.0, n),
        b_h=rng.uniform(1.0, 30.0, n), target=target, speed=np.where(moving, rng.uniform(0.05, 0.3, n), 0.0),
        s_start=rng.uniform(0.0, 0.3, n) * s_f, s_stop=rng.uniform(0.3, 1.2, n) * s_f,
        s_turn=np.where(rng.random(n) < 0.3, rng.uniform(0.1, 0.5, n) * s_f, np.inf),
        tremor=rng.uniform(0.0, 1.0, n), wander=np.where(rng.random(n) < 0.5, 0.0, 0.01), seed=np.arange(n) + seed,
    )


def _scan(path, params, config):
    return jax.vmap(lambda p: simulate(path, p, config)._replace(trajectory=None))(params)


def test_the_fused_kernel_equals_the_scan_in_float64_over_random_loops(insertion_model):
    path = insertion_model.path
    params = _random_loops(path, 64, seed=1)
    reference, fused = _scan(path, params, CONFIG), simulate_fused(path, params, CONFIG, block=64)
    np.testing.assert_array_equal(np.asarray(fused.finite), np.asarray(reference.finite))
    assert np.all(np.asarray(reference.finite))
    for name in METRIC_NAMES:
        if name != "finite":
            np.testing.assert_allclose(getattr(fused, name), getattr(reference, name), rtol=1e-10, atol=1e-13,
                                       err_msg=name)
    # the loops are not trivial: they move, push and lag
    assert np.ptp(np.asarray(reference.s_final)) > 0.05 * float(path.s_f)
    assert float(np.max(reference.tracking_error)) > 1e-3


def test_blocks_padding_and_a_batch_without_tremor_or_wander(insertion_model):
    """A batch that is not a multiple of the block (padded), spread over several blocks, and the
    kernel variant that skips the sinusoids."""
    path = insertion_model.path
    params = loop_params(path, m=np.linspace(0.5, 3.0, 11), b=17.0, t0=0.02, k_h=300.0, b_h=10.0, speed=0.1)
    reference, fused = _scan(path, params, CONFIG), simulate_fused(path, params, CONFIG, block=4)
    for name in ("cos_theta_rms", "effort", "sdot_rmsd", "passivity_residual", "s_final", "completion_time"):
        np.testing.assert_allclose(getattr(fused, name), getattr(reference, name), rtol=1e-10, atol=1e-13,
                                   err_msg=name)


def test_float32_kernel_is_as_close_to_float64_as_the_float32_scan(insertion_model):
    """float32 arithmetic differs between the two implementations (the compilers fuse
    differently), so the check is against the exact (float64) loop: on stable loops the fused
    kernel's float32 error is of the size of the scan's own."""
    path64 = insertion_model.path
    path32 = jax.tree.map(lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x, path64)
    params32 = loop_params(path32, m=np.linspace(0.5, 3.0, 8), b=np.linspace(8.0, 30.0, 8), t0=0.01, k_h=300.0,
                           b_h=10.0, speed=0.1, tremor=0.5, seed=np.arange(8))
    params64 = jax.tree.map(lambda x: x.astype(jnp.float64) if x.dtype == jnp.float32 else x, params32)
    exact = _scan(path64, params64, CONFIG)
    scan32, fused32 = _scan(path32, params32, CONFIG), simulate_fused(path32, params32, CONFIG, block=8)
    for name in ("cos_theta_rms", "effort", "sdot_rmsd", "tracking_error", "s_final"):
        e = np.asarray(getattr(exact, name))
        scan_error = np.max(np.abs(np.asarray(getattr(scan32, name)) - e) / np.abs(e))
        fused_error = np.max(np.abs(np.asarray(getattr(fused32, name)) - e) / np.abs(e))
        assert fused_error <= max(4 * scan_error, 1e-5), (name, fused_error, scan_error)
        assert getattr(fused32, name).dtype == jnp.float32


def test_sweep_engines_agree_and_bad_requests_are_refused(insertion_model):
    path = insertion_model.path
    grid = {"m": [0.5, 2.0], "b": [5.0, 17.0], "k_h,b_h": [(300.0, 10.0), (2000.0, 30.0)]}
    fixed = dict(speed=0.1, tremor=0.5)
    scan = sweep_loops(path, grid, CONFIG, fixed=fixed, progress=False, engine="scan", chunk=3)
    fused = sweep_loops(path, grid, CONFIG, fixed=fixed, progress=False, engine="fused", chunk=3)
    for name in METRIC_NAMES:
        assert fused[name].shape == (2, 2, 2)
        np.testing.assert_allclose(fused[name], scan[name], rtol=1e-10, atol=1e-13, err_msg=name)
    with pytest.raises(ValueError, match="engine must be"):
        sweep_loops(path, grid, CONFIG, progress=False, engine="warp")
    with pytest.raises(ValueError, match="ideal robot"):
        sweep_loops(path, grid, CONFIG, progress=False, engine="fused", robot=object())
    one = loop_params(path, m=np.ones(2))
    with pytest.raises(ValueError, match="record"):
        simulate_fused(path, one, CONFIG._replace(record=True))
    with pytest.raises(ValueError, match="power of 2"):
        simulate_fused(path, one, CONFIG, block=6)
    with pytest.raises(ValueError, match="m must be"):
        simulate_fused(path, loop_params(path, m=np.array([1.0, -1.0])), CONFIG)
