import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax.phase import Phase, clamp_phase, original_phase, phase_from_arrays


def test_original_phase_is_monotone_bounded_and_consistent(insertion_model):
    phase = original_phase(insertion_model.samples, dt=1e-3, smoothing=0.05)
    s_f = float(insertion_model.path.s_f)
    assert float(jnp.min(phase.sdot)) >= 0.0
    assert float(jnp.min(phase.s)) >= 0.0 and float(jnp.max(phase.s)) <= s_f
    np.testing.assert_allclose(phase.s[-1], s_f, atol=1e-9)
    assert abs(float(phase.sdot[-1])) < 1e-9
    # sdot and sddot are the derivatives of s (central differences, O(dt^2)).
    fd = np.gradient(np.asarray(phase.s), 1e-3)
    np.testing.assert_allclose(phase.sdot[1:-1], fd[1:-1], atol=1e-3 * float(jnp.max(phase.sdot)))
    fd2 = np.gradient(np.asarray(phase.sdot), 1e-3)
    np.testing.assert_allclose(phase.sddot[1:-1], fd2[1:-1], atol=1e-2 * float(jnp.max(jnp.abs(phase.sddot))))


def test_phase_from_arrays_quadratic_is_exact():
    t = jnp.linspace(0.0, 1.0, 101)
    p = phase_from_arrays(t, 0.5 * t**2)
    np.testing.assert_allclose(p.sdot[1:-1], t[1:-1], atol=1e-12)
    np.testing.assert_allclose(p.sddot[2:-2], 1.0, atol=1e-9)


def test_phase_from_arrays_rejects_bad_grid():
    with pytest.raises(ValueError, match="uniformly spaced"):
        phase_from_arrays(jnp.array([0.0, 0.1, 0.3, 0.4]), jnp.zeros(4))


def test_clamp_phase():
    t = jnp.linspace(0, 1, 5)
    p = clamp_phase(Phase(t, jnp.array([-1.0, 0.0, 0.5, 1.0, 2.0]), jnp.ones(5), jnp.ones(5)), 1.0)
    np.testing.assert_array_equal(p.s, [0.0, 0.0, 0.5, 1.0, 1.0])
    np.testing.assert_array_equal(p.sdot, [0.0, 1.0, 1.0, 1.0, 0.0])
