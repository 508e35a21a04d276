import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax.stability import crossover_frequency, loop_gain, margins, nyquist

control = pytest.importorskip("control")


def random_cases(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.2, 4, n), rng.uniform(1.7, 34, n), rng.uniform(50, 4000, n), rng.uniform(0, 30, n)


def test_no_delay_margins_match_python_control():
    m, b, k_h, b_h = random_cases(60)
    ours = margins(m, b, 0.0, k_h, b_h)
    for i in range(len(m)):
        _, pm, _, wc = control.margin(control.tf([b_h[i], k_h[i]], [m[i], b[i], 0.0]))
        assert abs(float(ours.phase_margin[i]) - pm) < 0.1
        np.testing.assert_allclose(float(ours.crossover[i]), wc, rtol=1e-6)


def test_delay_margins_match_python_control_frequency_response():
    m, b, k_h, b_h = random_cases(20, seed=1)
    omega = np.logspace(-1, 4, 2_000)  # python-control interpolates between points (~1e-9 deg here)
    for t0 in (0.01, 0.02):
        ours = margins(m, b, t0, k_h, b_h)
        for i in range(len(m)):
            resp = np.asarray(loop_gain(omega, m[i], b[i], t0, k_h[i], b_h[i]))
            _, pm, _, _, wc, _ = control.stability_margins(control.frd(resp, omega))
            assert abs(float(ours.phase_margin[i]) - pm) < 0.1, (i, t0)


def test_delay_margin_is_where_the_margin_vanishes():
    m, b, k_h, b_h = random_cases(100, seed=2)
    base = margins(m, b, 0.0, k_h, b_h)
    at_limit = margins(m, b, base.delay_margin, k_h, b_h)
    np.testing.assert_allclose(at_limit.phase_margin, 0.0, atol=1e-9)


def test_no_delay_margin_positive_everywhere_and_unit_gain_at_crossover():
    m, b = np.meshgrid(np.linspace(0.2, 4, 200), np.linspace(1.7, 34, 200))
    r = margins(m[..., None], b[..., None], 0.0, jnp.array([100.0, 800.0, 4000.0]), jnp.array([5.0, 30.0, 0.0]))
    assert float(jnp.min(r.phase_margin)) > 0
    gain = jnp.abs(loop_gain(r.crossover, m[..., None], b[..., None], 0.0, jnp.array([100.0, 800.0, 4000.0]), jnp.array([5.0, 30.0, 0.0])))
    np.testing.assert_allclose(gain, 1.0, atol=1e-9)


def test_no_crossing_without_stiffness():
    assert not np.isfinite(float(crossover_frequency(1.0, 20.0, 0.0, 10.0)))
    assert float(margins(1.0, 20.0, 0.02, 0.0, 10.0).phase_margin) == np.inf
    assert np.isfinite(float(crossover_frequency(1.0, 5.0, 0.0, 10.0)))


def test_nyquist_shape():
    omega, curve = nyquist(jnp.array([1.0, 2.0]), 17.0, 0.01, 300.0, 10.0)
    assert curve.shape == (2, omega.shape[0])


@pytest.mark.parametrize("args, match", [((0.0, 1, 0, 1, 1), "m must be > 0"), ((1, 1, -1, 1, 1), "t0 must be >= 0")])
def test_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        margins(*args)
