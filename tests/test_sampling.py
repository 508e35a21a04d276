import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import random_walk
from gdmp_jax.demos import make_demo
from gdmp_jax.reference import spatial_sampling_numpy
from gdmp_jax.sampling import spatial_sampling, valid_mask

DELTA = 0.006


def valid(smp):
    c = int(smp.count)
    return np.asarray(smp.s)[:c], np.asarray(smp.y)[:c], np.asarray(smp.t)[:c]


def polyline_distance(points, y):
    """Distance of each point (M, 3) to the polyline y (N, 3), by brute force in NumPy."""
    a, b = y[:-1], y[1:]
    d = b - a
    dd = np.maximum(np.sum(d * d, axis=-1), 1e-300)
    lam = np.clip(np.einsum("mnk,nk->mn", points[:, None] - a[None], d) / dd, 0, 1)
    closest = a[None] + lam[..., None] * d[None]
    return np.min(np.linalg.norm(points[:, None] - closest, axis=-1), axis=1)


def test_chords_arc_length_times_and_points_on_polyline(insertion_demo):
    smp = spatial_sampling(insertion_demo.t, insertion_demo.y, DELTA)
    s, y, t = valid(smp)
    chords = np.linalg.norm(np.diff(y, axis=0), axis=-1)
    np.testing.assert_allclose(chords, DELTA, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(s, DELTA * np.arange(len(s)))
    assert np.all(np.diff(t) > 0)
    assert np.max(polyline_distance(y, insertion_demo.y)) < 1e-12
    # Padding repeats the last valid entry.
    assert np.all(np.asarray(smp.y)[len(s):] == y[-1])


def test_pause_gives_same_samples_as_path_without_pause():
    demo = make_demo("curve", tremor=0.0)
    moving = np.concatenate([[True], np.any(np.diff(demo.y, axis=0) != 0, axis=1)])
    y_no_pause = demo.y[moving]
    t_no_pause = np.arange(len(y_no_pause)) * 1e-3
    with_pause = spatial_sampling(demo.t, demo.y, DELTA)
    without = spatial_sampling(t_no_pause, y_no_pause, DELTA)
    assert int(with_pause.count) == int(without.count)
    np.testing.assert_allclose(valid(with_pause)[1], valid(without)[1], rtol=0, atol=1e-12)


def test_rest_tremor_below_delta_gives_no_samples():
    demo = make_demo("insertion", tremor=0.4 * DELTA, seed=3)
    smp = spatial_sampling(demo.t, demo.y, DELTA)
    _, _, t = valid(smp)
    # The demonstration rests (with tremor) for 2 s; the first sample after the start comes later.
    assert t[1] > 2.0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), delta=st.floats(0.002, 0.02))
def test_agrees_with_numpy_reference(seed, delta):
    # One shape and one capacity for every example, so the JAX function compiles once.
    t, y = random_walk(np.random.default_rng(seed), 300, step=3e-3)
    assert np.sum(np.linalg.norm(np.diff(y, axis=0), axis=1)) / delta + 2 <= 1000
    s_ref, y_ref, t_ref = spatial_sampling_numpy(t, y, delta)
    if len(s_ref) < 2:
        with pytest.raises(ValueError, match="too large"):
            spatial_sampling(t, y, delta)
        return
    s, ys, ts = valid(spatial_sampling(t, y, delta, capacity=1000))
    assert len(s) == len(s_ref)
    np.testing.assert_allclose(ys, y_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ts, t_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s, s_ref, rtol=0, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), pause=st.integers(0, 400))
def test_every_window_gives_the_same_samples(seed, pause):
    """The window of Alg. 1's steps (``window_size``: 8 to 256) and the early exit are speed only:
    with pauses longer than any window and walks whose points nearly all become samples, every
    window, with and without the early exit, gives the samples of every other, bit for bit."""
    from gdmp_jax._chord import POSITION
    from gdmp_jax.sampling import _sample_indices, window_size

    t, y = random_walk(np.random.default_rng(seed), 300, step=3e-3)
    y = np.concatenate([y[:150], np.repeat(y[150:151], pause, axis=0), y[150:]])
    positions, capacity, delta = jnp.asarray(y)[None], 400, jnp.array([0.004])
    runs = [jax.jit(_sample_indices, static_argnums=(2, 3, 4, 5))(positions, delta, capacity, w, POSITION, early)
            for w in (1, 8, 64, 256) for early in (False, True)]
    for run in runs[1:]:
        for a, b in zip(runs[0], run):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert window_size(13_001, 128) == 256 and window_size(1_000, 384) == 8 and window_size(10, 1000) == 8


def test_reverse_mode_gradient_of_the_samples_matches_finite_differences():
    """Under ``jax.grad`` the inputs are traced, so the sampling runs its fixed number of steps
    (no early exit, which has no reverse-mode derivative); the samples move with the raw points
    (eq. 19-20), by central differences to 1e-6 relative (step 1e-7 m, well inside any chord)."""
    t, y = random_walk(np.random.default_rng(5), 200, step=3e-3)
    direction = np.random.default_rng(6).normal(size=y.shape)

    def loss(eps):
        samples = spatial_sampling(t, jnp.asarray(y) + eps * direction, DELTA, capacity=256)
        return jnp.sum(jnp.where(valid_mask(samples)[:, None], samples.y, 0.0) ** 2) + jnp.sum(samples.t)

    grad = float(jax.grad(loss)(0.0))
    h = 1e-7
    fd = (float(loss(h)) - float(loss(-h))) / (2 * h)
    assert np.isfinite(grad) and abs(grad - fd) <= 1e-6 * max(1.0, abs(fd))


def test_append_last_matches_reference():
    t, y = random_walk(np.random.default_rng(1), 300, step=3e-3)
    s_ref, y_ref, t_ref = spatial_sampling_numpy(t, y, DELTA, append_last=True)
    s, ys, ts = valid(spatial_sampling(t, y, DELTA, append_last=True))
    np.testing.assert_allclose(ys[-1], y[-1], atol=1e-15)
    np.testing.assert_allclose(s, s_ref, atol=1e-12)
    np.testing.assert_allclose(ts, t_ref, atol=1e-12)
    assert s[-1] - s[-2] <= DELTA


def test_batched_equals_per_demo_and_jit_vmap():
    rng = np.random.default_rng(2)
    demos = [random_walk(rng, 500, step=2e-3) for _ in range(16)]
    t = np.stack([d[0] for d in demos])
    y = np.stack([d[1] for d in demos])
    batched = spatial_sampling(t, y, DELTA)
    cap = batched.s.shape[-1]
    traced = jax.jit(jax.vmap(lambda t_, y_: spatial_sampling(t_, y_, DELTA, capacity=cap)))(t, y)
    for k, (tk, yk) in enumerate(demos):
        single = spatial_sampling(tk, yk, DELTA, capacity=cap)
        for a, b, c in zip(single, jax.tree.map(lambda x: x[k], batched), jax.tree.map(lambda x: x[k], traced)):
            # Batched kernels may round differently: equal to the last bit or two.
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-14)
            np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=0, atol=1e-14)


def test_float32_chords():
    demo = make_demo("curve")
    smp = spatial_sampling(demo.t.astype(np.float32), demo.y.astype(np.float32), np.float32(DELTA))
    assert smp.y.dtype == jnp.float32
    _, y, _ = valid(smp)
    np.testing.assert_allclose(np.linalg.norm(np.diff(y, axis=0), axis=-1), DELTA, atol=1e-6)


def test_quaternion_columns_are_slerped():
    t = np.linspace(0.0, 1.0, 201)
    pos = np.stack([t * 0.3, np.zeros_like(t), np.zeros_like(t)], axis=1)
    angle = t * np.pi / 2  # rotation about z, linear in time
    quat = np.stack([np.cos(angle / 2), 0 * t, 0 * t, np.sin(angle / 2)], axis=1)
    smp = spatial_sampling(t, np.concatenate([pos, quat], axis=1), 0.01, quaternion=True)
    _, y, ts = valid(smp)
    q = y[:, 3:]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(q[:, 3], np.sin(ts * np.pi / 4), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(np.diff(y[:, :3], axis=0), axis=1), 0.01, atol=1e-12)


def test_valid_mask(insertion_demo):
    smp = spatial_sampling(insertion_demo.t, insertion_demo.y, DELTA)
    assert int(jnp.sum(valid_mask(smp))) == int(smp.count)


@pytest.mark.parametrize(
    "t, y, delta, match",
    [
        (np.arange(5.0), np.full((5, 3), np.nan), DELTA, "y must be finite"),
        (np.arange(1.0), np.zeros((1, 3)), DELTA, "at least 2 samples"),
        (np.array([0.0, 1.0, 1.0, 2.0]), np.arange(12.0).reshape(4, 3), DELTA, "strictly increasing"),
        (np.arange(4.0), np.arange(15.0).reshape(5, 3), DELTA, "matching t"),
        (np.arange(4.0), np.arange(12.0).reshape(4, 3), 0.0, "delta must be > 0"),
        (np.arange(4.0), np.arange(12.0).reshape(4, 3), 100.0, "too large"),
        (np.arange(4.0), np.ones((4, 3)), DELTA, "no motion"),
    ],
)
def test_bad_input(t, y, delta, match):
    with pytest.raises(ValueError, match=match):
        spatial_sampling(t, y, delta)


def test_capacity_too_small_and_required_under_jit(insertion_demo):
    with pytest.raises(ValueError, match="capacity=5 is too small"):
        spatial_sampling(insertion_demo.t, insertion_demo.y, DELTA, capacity=5)
    with pytest.raises(ValueError, match="capacity must be given"):
        jax.jit(lambda t, y: spatial_sampling(t, y, DELTA))(insertion_demo.t, insertion_demo.y)
