import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import null_space

from gdmp_jax.basis import authors_basis, basis_functions
from gdmp_jax.path import GeometricPath, evaluate, fit_path, fit_quality
from gdmp_jax.sampling import spatial_sampling


def random_path(rng, n_basis=22, s_f=1.3, d=3):
    basis = authors_basis(jnp.asarray(s_f), n_basis)
    w = jnp.asarray(rng.normal(size=(n_basis, d)) * 0.1)
    return GeometricPath(weights=w, basis=basis, s_f=jnp.asarray(s_f), start=w[0], goal=w[-1])


def test_authors_centres_and_widths():
    basis = authors_basis(2.142, 22)
    c = np.linspace(-1 / 19, 2.142 + 1 / 19, 22)
    np.testing.assert_allclose(basis.centres, c, rtol=1e-14)
    h = 0.5 * (1.3 * np.diff(c)) ** 2
    np.testing.assert_allclose(basis.widths, np.append(h, h[-1]), rtol=1e-14)


def test_basis_is_partition_of_unity_even_far_away():
    basis = authors_basis(1.0, 22)
    s = jnp.linspace(-5.0, 50.0, 1001)
    phi, dphi = basis_functions(basis, s, order=1)
    assert bool(jnp.all(jnp.isfinite(phi))) and bool(jnp.all(jnp.isfinite(dphi)))
    np.testing.assert_allclose(jnp.sum(phi, -1), 1.0, atol=1e-12)
    np.testing.assert_allclose(jnp.sum(dphi, -1), 0.0, atol=1e-8)


@pytest.mark.parametrize("seed", range(3))
def test_derivatives_closed_form_autodiff_and_finite_differences(seed):
    rng = np.random.default_rng(seed)
    path = random_path(rng)
    s = jnp.asarray(rng.uniform(-0.1, 1.4, size=300))
    closed = evaluate(path, s, order=3)
    auto = evaluate(path, s, order=3, method="autodiff")
    for a, b in zip(closed, auto):
        scale = float(jnp.max(jnp.abs(b)))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * scale)
    # Central differences of order k-1 give order k; error O(h^2) with h = 1e-5 (float64).
    h = 1e-5
    for k in range(1, 4):
        plus = evaluate(path, s + h, order=k - 1)[k - 1]
        minus = evaluate(path, s - h, order=k - 1)[k - 1]
        fd = (plus - minus) / (2 * h)
        scale = float(jnp.max(jnp.abs(closed[k])))
        np.testing.assert_allclose(closed[k], fd, rtol=0, atol=1e-6 * scale)


def test_fit_meets_endpoints_and_matches_independent_constrained_lstsq(insertion_demo):
    smp = spatial_sampling(insertion_demo.t, insertion_demo.y, 0.006)
    path = fit_path(smp)
    c = int(smp.count)
    s, y = np.asarray(smp.s)[:c], np.asarray(smp.y)[:c]
    ends = evaluate(path, jnp.array([0.0, s[-1]]), order=0)[0]
    np.testing.assert_allclose(ends, np.stack([y[0], y[-1]]), atol=1e-10)
    # Independent: eliminate the two equalities with a null-space basis, then NumPy lstsq.
    (phi,) = basis_functions(path.basis, jnp.asarray(s))
    phi = np.asarray(phi)
    cmat = phi[[0, -1]]
    w_p = np.linalg.lstsq(cmat, y[[0, -1]], rcond=None)[0]
    ns = null_space(cmat)
    z = np.linalg.lstsq(phi @ ns, y - phi @ w_p, rcond=None)[0]
    w_ref = w_p + ns @ z
    np.testing.assert_allclose(phi @ np.asarray(path.weights), phi @ w_ref, atol=1e-9)


def test_fit_quality_on_embedded_demo(insertion_model):
    q = fit_quality(insertion_model.path, insertion_model.samples._replace(y=insertion_model.samples.y[..., :3]))
    assert np.all(np.asarray(q.rms) < 1e-3)
    assert float(q.max) < 5e-3
    assert 0.9 < float(q.speed_min) <= float(q.speed_max) < 1.1


def test_batched_fit_equals_single_and_float32(insertion_demo):
    ys = np.stack([insertion_demo.y, insertion_demo.y * 1.1 + 0.01])
    ts = np.stack([insertion_demo.t, insertion_demo.t])
    smp = spatial_sampling(ts, ys, 0.006)
    batched = fit_path(smp)
    for k in range(2):
        single = fit_path(jax.tree.map(lambda x: x[k], smp))
        np.testing.assert_allclose(batched.weights[k], single.weights, atol=1e-10)
    smp32 = jax.tree.map(lambda x: x.astype(jnp.float32) if x.dtype == jnp.float64 else x, jax.tree.map(lambda x: x[0], smp))
    p32 = fit_path(smp32)
    assert p32.weights.dtype == jnp.float32
    grid = jnp.linspace(0.0, float(batched.s_f[0]), 200)
    y64 = evaluate(jax.tree.map(lambda x: x[0], batched), grid, order=0)[0]
    y32 = evaluate(p32, grid.astype(jnp.float32), order=0)[0]
    np.testing.assert_allclose(y32, y64, atol=2e-4)  # float32 KKT solve: ~1e-4 m on this fit


def test_n_basis_below_two_is_rejected(insertion_model):
    with pytest.raises(ValueError, match="n_basis must be an integer >= 2"):
        fit_path(insertion_model.samples, n_basis=1)


@pytest.mark.parametrize("seed", [0, 1])
def test_hermite_table_matches_the_path_and_its_next_derivative(seed):
    """Scaled-path table (values and autodiff slope) against closed-form evaluation at 20,000 phases.

    Tolerances, relative to each derivative's largest value: 1e-8 for the values (the error
    bound h^4 max|f^(4)| / 384 is ~2e-9 at 1,024 knots on 22 Gaussians), 1e-6 for the slope
    (the derivative of the interpolant is one order less accurate in h).
    """
    from gdmp_jax.scaling import scaled_path, scaled_path_table
    from gdmp_jax.hermite import hermite_table, interpolate

    rng = np.random.default_rng(seed)
    path = random_path(rng)
    eta, goal = jnp.asarray(rng.uniform(0.5, 2.0, 3)), jnp.asarray(rng.normal(size=3))
    table = scaled_path_table(path, eta, goal)
    s = jnp.asarray(rng.uniform(0.0, float(path.s_f), 20_000))
    exact = scaled_path(path, s, eta, goal, order=3)
    read = jnp.split(interpolate(table, s), 3, axis=-1)
    slope = jax.vmap(jax.jacfwd(lambda x: interpolate(table, x)))(s)
    for k in range(3):
        scale = float(jnp.max(jnp.abs(exact[k])))
        np.testing.assert_allclose(read[k], exact[k], rtol=0, atol=1e-8 * scale)
        np.testing.assert_allclose(slope[:, 3 * k: 3 * k + 3], exact[k + 1], rtol=0, atol=1e-6 * float(jnp.max(jnp.abs(exact[k + 1]))))
    with pytest.raises(ValueError, match="n_knots"):
        hermite_table(lambda x: (x, x), 1.0, 0)
