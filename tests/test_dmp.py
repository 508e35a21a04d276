import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax.primitives.gdmp import reference, rollout
from gdmp_jax.scaling import default_gains, scaling
from gdmp_jax.phase import Phase, original_phase
from gdmp_jax.scenarios import obstacle_on_path


def min_jerk_phase(s_f, duration, dt=1e-3, back=False):
    """s(t) = s_f m(t/T) with m the minimum-jerk polynomial; exact derivatives. ``back`` returns to 0."""
    t = jnp.arange(0.0, (2 if back else 1) * duration + dt / 2, dt)
    u = jnp.where(t <= duration, t / duration, 2.0 - t / duration) if back else t / duration
    sign = jnp.where(t <= duration, 1.0, -1.0) if back else 1.0
    m = u**3 * (10 - 15 * u + 6 * u**2)
    dm = 30 * u**2 * (1 - u) ** 2 * sign / duration
    ddm = 60 * u * (1 - u) * (1 - 2 * u) / duration**2
    return Phase(t=t, s=s_f * m, sdot=s_f * dm, sddot=s_f * ddm)


def max_dev(path, phase, traj, start, goal):
    y_ref = reference(path, phase.s, phase.sdot, phase.sddot, scaling(path, start, goal), goal)[0]
    return float(jnp.max(jnp.linalg.norm(traj.y - y_ref, axis=-1)))


@pytest.mark.parametrize("method, tol", [("rk4", 2e-7), ("euler", 2e-4)])
def test_follows_scaled_path_with_exact_phase(insertion_model, method, tol):
    # e'' + A e' + AB e = 0 from e(0) = 0: only the integration error remains.
    # RK4 at dt = 1 ms, the phase linearly interpolated at half steps (O(dt^2)): ~8e-8 m;
    # semi-implicit Euler: O(dt) -> ~1e-4 m.
    path = insertion_model.path
    phase = min_jerk_phase(path.s_f, 2.0)
    traj = rollout(path, phase, method=method)
    assert max_dev(path, phase, traj, path.start, path.goal) < tol


def test_original_timing_law_reproduces_demonstration(insertion_model, insertion_demo):
    path = insertion_model.path
    phase = original_phase(insertion_model.samples)
    traj = rollout(path, phase)
    # The smoothed timing law's discrete derivatives are consistent to ~1e-4 m of path.
    assert max_dev(path, phase, traj, path.start, path.goal) < 1e-4
    np.testing.assert_allclose(traj.y[-1], path.goal, atol=1e-5)
    # Every point of the reproduction lies within the fit error (+ 1e-4) of the raw demonstration.
    y_raw = insertion_demo.y[::20]
    gaps = np.min(np.linalg.norm(np.asarray(traj.y)[::10, None] - y_raw[None], axis=-1), axis=1)
    assert gaps.max() < 5e-3


def test_forward_then_backward_returns_to_start(insertion_model):
    path = insertion_model.path
    phase = min_jerk_phase(path.s_f, 1.5, back=True)
    traj = rollout(path, phase)
    np.testing.assert_allclose(traj.y[-1], path.start, atol=1e-8)
    mid = traj.y.shape[0] // 2
    np.testing.assert_allclose(traj.y[mid], path.goal, atol=1e-6)


def test_new_goals_and_starts_keep_the_shape(insertion_model):
    path = insertion_model.path
    phase = min_jerk_phase(path.s_f, 2.0)
    base = rollout(path, phase)
    rng = np.random.default_rng(0)
    offsets = jnp.asarray(rng.uniform(-0.1, 0.1, size=(64, 3)))

    def shape_error(start, goal):
        traj = rollout(path, phase, start, goal)
        eta = scaling(path, start, goal)
        # Shape kept: (y - g) / eta equals the original (y_orig - g_r) at every instant.
        return jnp.max(jnp.abs((traj.y - goal) / eta - (base.y - path.goal))), jnp.linalg.norm(traj.y[-1] - goal)

    err_goal, final_goal = jax.vmap(lambda o: shape_error(path.start, path.goal + o))(offsets)
    err_start, final_start = jax.vmap(lambda o: shape_error(path.start + o, path.goal))(offsets)
    assert float(jnp.max(err_goal)) < 1e-6 and float(jnp.max(err_start)) < 1e-6
    assert float(jnp.max(final_goal)) < 1e-6 and float(jnp.max(final_start)) < 1e-6


def test_obstacle_is_avoided(insertion_model):
    path = insertion_model.path
    phase = min_jerk_phase(path.s_f, 3.0)
    obstacles = obstacle_on_path(insertion_model)
    free = rollout(path, phase)
    avoid = rollout(path, phase, obstacles=obstacles)
    centre, radius = obstacles.centres[0], float(obstacles.radii[0])
    assert float(jnp.min(jnp.linalg.norm(free.y - centre, axis=-1))) < radius  # the path goes through it
    assert float(jnp.min(jnp.linalg.norm(avoid.y - centre, axis=-1))) > radius
    np.testing.assert_allclose(avoid.y[-1], path.goal, atol=1e-5)
    assert bool(jnp.all(jnp.isfinite(avoid.y)))


def test_external_force_enters_as_acceleration(insertion_model):
    path = insertion_model.path
    phase = min_jerk_phase(path.s_f, 1.0)
    n = phase.t.shape[0]
    push = jnp.zeros((n, 3)).at[:, 2].set(4.0)
    traj = rollout(path, phase, external=push)
    base = rollout(path, phase)
    # Constant F_h: steady offset F_h / (alpha beta) = 4 / 400 = 0.01 m.
    np.testing.assert_allclose(traj.y[-1, 2] - base.y[-1, 2], 0.01, atol=1e-5)


def test_degenerate_axis():
    from gdmp_jax.path import GeometricPath
    from gdmp_jax.basis import authors_basis

    basis = authors_basis(1.0, 5)
    path = GeometricPath(jnp.zeros((5, 3)), basis, jnp.asarray(1.0), jnp.array([0.0, 0.0, 0.2]), jnp.array([1.0, 1.0, 0.2]))
    eta = scaling(path, jnp.array([0.0, 0.0, 0.5]), jnp.array([2.0, 1.0, 0.5]))
    np.testing.assert_allclose(eta, [2.0, 1.0, 1.0])  # g_r = y_r(0) on z and g = y(0): fallback 1
    with pytest.raises(ValueError, match="axis 2"):
        scaling(path, jnp.array([0.0, 0.0, 0.5]), jnp.array([2.0, 1.0, 0.7]))


def test_batched_rollouts_equal_single_and_float32(insertion_model):
    path = insertion_model.path
    phase = min_jerk_phase(path.s_f, 1.0)
    goals = path.goal + jnp.linspace(-0.05, 0.05, 8)[:, None]
    batched = jax.jit(jax.vmap(lambda g: rollout(path, phase, path.start, g).y))(goals)
    for k in (0, 7):
        np.testing.assert_allclose(batched[k], rollout(path, phase, path.start, goals[k]).y, atol=1e-12)
    to32 = lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x  # noqa: E731
    traj32 = rollout(jax.tree.map(to32, path), jax.tree.map(to32, phase))
    assert traj32.y.dtype == jnp.float32
    np.testing.assert_allclose(traj32.y, rollout(path, phase).y, atol=1e-4)


def test_bad_gains():
    with pytest.raises(ValueError, match="alpha and beta"):
        default_gains(3, alpha=-1.0)


def test_gradient_through_rollout_matches_finite_differences(insertion_model):
    path = insertion_model.path
    phase = min_jerk_phase(path.s_f, 0.5)
    loss = lambda goal: jnp.sum(rollout(path, phase, path.start, goal).y ** 2)  # noqa: E731
    grad = jax.grad(loss)(path.goal)
    h = 1e-6
    fd = jnp.stack([(loss(path.goal + h * e) - loss(path.goal - h * e)) / (2 * h) for e in jnp.eye(3)])
    np.testing.assert_allclose(grad, fd, rtol=1e-6)  # central differences in float64: O(h^2) + rounding


def test_the_adaptation_scenarios_check_the_scaling_their_program_cannot(insertion_model):
    """``spatial_adaptation`` rolls out in one program, where eq. (9)'s check cannot raise: it
    checks first, so an axis with ``g_r = y_r(0)`` asked to move is still a ``ValueError``."""
    from gdmp_jax.scenarios import spatial_adaptation

    path = insertion_model.path
    flat = insertion_model._replace(path=path._replace(goal=path.goal.at[2].set(path.start[2])))
    with pytest.raises(ValueError, match="g_r = y_r\\(0\\) there"):
        spatial_adaptation(flat)
