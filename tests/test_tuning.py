import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax.loop import LoopConfig, loop_params
from gdmp_jax.tuning import admittance_objective, minimise_log, tune_admittance


@pytest.fixture(scope="module")
def setup(insertion_model):
    path = insertion_model.path
    batch = loop_params(path, k_h=jnp.array([300.0, 2000.0]), b_h=jnp.array([10.0, 30.0]), t0=jnp.array([0.0, 0.02]),
                        speed=0.15, s_stop=0.4, tremor=0.5, seed=jnp.arange(2))
    config = LoopConfig(duration=1.5, window=0.25)
    return path, batch, config, admittance_objective(path, batch, config)


def test_gradient_matches_central_differences(setup):
    *_, objective = setup
    theta = jnp.log(jnp.array([2.0, 17.0]))
    grad = jax.grad(objective)(theta)
    h = 1e-5
    fd = jnp.array([(objective(theta + h * e) - objective(theta - h * e)) / (2 * h) for e in jnp.eye(2)])
    np.testing.assert_allclose(grad, fd, rtol=1e-3)


def test_gradients_finite_across_the_box(setup):
    *_, objective = setup
    corners = jnp.log(jnp.array([[0.2, 1.7], [0.2, 34.0], [4.0, 1.7], [4.0, 34.0], [1.0, 8.0]]))
    grads = jax.jit(jax.vmap(jax.grad(objective)))(corners)
    assert bool(jnp.all(jnp.isfinite(grads)))


def test_tuning_improves_on_the_paper_choice(setup):
    path, batch, config, objective = setup
    result = tune_admittance(path, batch, config, steps=8)
    assert result.objective < float(objective(jnp.log(jnp.array([2.0, 17.0]))))
    assert 0.2 <= result.m <= 4.0 and 1.7 <= result.b <= 34.0


def test_recovers_closed_form_damping_of_a_linear_loop():
    """m x'' + b x' + k x = 0 from x(0) = 1: int x^2 dt = b/(2k) + m/(2b), minimal at b* = sqrt(m k)."""
    m, k, dt, n = 1.0, 400.0, 1e-4, 20_000

    def ise(theta):
        b = jnp.exp(theta[0])

        def step(state, _):
            x, v = state
            v = v + dt * (-(b * v + k * x) / m)
            x = x + dt * v
            return (x, v), x**2

        _, xs = jax.lax.scan(step, (jnp.asarray(1.0), jnp.asarray(0.0)), None, length=n)
        return jnp.sum(xs) * dt

    theta, history = minimise_log(ise, [5.0], steps=150, learning_rate=0.2)
    np.testing.assert_allclose(np.exp(theta[0]), np.sqrt(m * k), rtol=0.02)  # Euler at dt = 1e-4: ~1 %
    assert history[-1, 1] <= history[0, 1]


def test_start_outside_bounds(setup):
    path, batch, config, _ = setup
    with pytest.raises(ValueError, match="outside bounds"):
        tune_admittance(path, batch, config, start=(10.0, 17.0), steps=1)


def test_gradient_through_the_mjx_panda_matches_finite_differences(insertion_model):
    pytest.importorskip("mujoco")
    from gdmp_jax.robot.panda import PandaRobot, inverse_kinematics

    path = insertion_model.path
    q0, _ = inverse_kinematics(path.start[None])
    batch = loop_params(path, k_h=jnp.array([300.0]), b_h=jnp.array([10.0]), speed=0.15, s_stop=0.3)
    objective = admittance_objective(path, batch, LoopConfig(duration=0.2, window=0.05), robot=PandaRobot(1e-3, q0[0]))
    theta = jnp.log(jnp.array([2.0, 17.0]))
    grad = jax.jit(jax.grad(objective))(theta)
    h = 1e-5
    fd = jnp.array([(objective(theta + h * e) - objective(theta - h * e)) / (2 * h) for e in jnp.eye(2)])
    np.testing.assert_allclose(grad, fd, rtol=1e-3)
