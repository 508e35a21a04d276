"""The exact second-order minimum time (gdmp_jax.min_time.topp) against closed forms, TOPP-RA and
finite differences, and through min_time_phase(method=...)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import s_curve_duration

from gdmp_jax.basis import authors_basis
from gdmp_jax.min_time import limits, min_time_phase, phase_ratios
from gdmp_jax.path import GeometricPath
from gdmp_jax.robot.panda import QDDOT_MAX, QDOT_MAX
from gdmp_jax.min_time.topp import sample_uniform, topp


def straight_line(length, d=3):
    """A straight path of ``length`` with unit speed |y*'| = 1 (weights on a line: exact)."""
    basis = authors_basis(jnp.asarray(float(length)), 22)
    direction = jnp.ones(d) / np.sqrt(d)
    # the normalised basis reproduces linear functions only approximately: fit the weights to s
    s = jnp.linspace(0.0, length, 400)
    from gdmp_jax.basis import basis_functions

    (phi,) = basis_functions(basis, s)
    w = jnp.linalg.lstsq(phi, s)[0]
    return GeometricPath(weights=w[:, None] * direction, basis=basis, s_f=jnp.asarray(float(length)),
                         start=jnp.zeros(d), goal=direction * float(length))


@pytest.mark.parametrize("v, a", [(1.0, 2.0), (0.5, 10.0), (2.0, 0.5)])
def test_phase_limits_reach_the_closed_form(v, a):
    """Rest to rest on sdot <= v, |sddot| <= a: T* = L/v + v/a (or 2 sqrt(L/a)); the grid's
    switching points are off by at most one interval: relative error below 1e-3 at N = 4000."""
    path = straight_line(1.0)
    sol = topp(path, limits(sdot=v, sddot=a), n_intervals=4000, active=("sdot", "sddot"))
    assert abs(float(sol.T_f) / s_curve_duration(1.0, v, a) - 1) < 1e-3


def test_panda_joint_path_matches_toppra_on_8000_intervals(insertion_model, insertion_joint_path):
    pytest.importorskip("toppra")
    from gdmp_jax.peers import toppra_min_time

    lim = limits(joint_v=QDOT_MAX, joint_a=QDDOT_MAX)
    ours = topp(insertion_model.path, lim, joint_path=insertion_joint_path, n_intervals=8000, active=("joint_v", "joint_a"))
    reference = toppra_min_time(insertion_model.path.s_f, lim, joint_path=insertion_joint_path, n_grid=8000)
    assert abs(float(ours.T_f) / reference - 1) < 5e-4


def test_task_box_limits_match_toppra(insertion_model):
    """The task path as a 'joint' path with box limits: the same constraints TOPP-RA takes."""
    pytest.importorskip("toppra")
    from gdmp_jax.peers import toppra_min_time

    path = insertion_model.path
    lim = limits(sdot=0.4, sddot=3.0, joint_v=np.full(3, 0.25), joint_a=np.full(3, 1.0), n_joints=3)
    ours = topp(path, lim, joint_path=path, n_intervals=8000, active=("sdot", "sddot", "joint_v", "joint_a"))
    reference = toppra_min_time(path.s_f, lim, joint_path=path, n_grid=8000)
    assert abs(float(ours.T_f) / reference - 1) < 5e-4


def test_task_norms_match_the_gradient_solver_and_hold_on_a_finer_grid(insertion_model):
    """Task-space norms (25), the ellipse: the exact solution is at most the gradient solver's
    (which is 0.3-0.5 % above the optimum at 512 cells) and within 1 % of it; rebuilt on a grid
    16x finer than the output, the norms exceed the limits by at most 0.5 % (collocation holds
    them at the grid points; between them the excess is first order in the grid step)."""
    path = insertion_model.path
    lim = limits(task_v=0.3, task_a=1.0)
    exact = min_time_phase(path, lim, method="exact", n_intervals=4000)
    gradient = min_time_phase(path, lim, method="gradient")
    assert float(exact.T_f) <= float(gradient.T_f) * (1 + 1e-4)
    assert float(exact.T_f) > 0.99 * float(gradient.T_f)
    solution = topp(path, lim, n_intervals=4000, active=("task_v", "task_a"))
    t, s, _, _ = sample_uniform(solution, 16 * len(exact.t))  # s(t) is exactly quadratic per interval
    ratios = phase_ratios(t, s, path, lim)
    assert ratios[:, 3].max() < 1.005 and np.percentile(ratios[:, 4], 99) < 1.005


def test_auto_picks_the_exact_method_without_jerk(insertion_model):
    lim = limits(task_v=0.3, task_a=1.0)
    auto = min_time_phase(insertion_model.path, lim)
    exact = min_time_phase(insertion_model.path, lim, method="exact")
    np.testing.assert_allclose(auto.T_f, exact.T_f, rtol=1e-12)
    assert abs(float(auto.max_ratio) - 1) < 1e-2
    with pytest.raises(ValueError, match="method='exact' takes no jerk limit"):
        min_time_phase(insertion_model.path, limits(sdot=0.5, sddot=1.0, sdddot=10.0), method="exact")
    with pytest.raises(ValueError, match="method must be"):
        min_time_phase(insertion_model.path, lim, method="fast")
    with pytest.raises(ValueError, match="n_intervals=20 is too coarse for the curvature of path.*use n_intervals >= "):
        min_time_phase(insertion_model.path, lim, method="exact", n_intervals=20)


def test_batches_vmap_and_equal_single_solves(insertion_model):
    path = insertion_model.path
    scales = jnp.linspace(0.5, 1.5, 16)
    solve = lambda k: topp(path, limits(task_v=0.3, task_a=1.0)._replace(task_v=0.3 * k, task_a=1.0 * k),  # noqa: E731
                           n_intervals=1000, active=("task_v", "task_a")).T_f
    batch = jax.jit(jax.vmap(solve))(scales)
    singles = jnp.stack([solve(k) for k in scales[:3]])
    np.testing.assert_allclose(batch[:3], singles, rtol=1e-12)
    assert bool(jnp.all(jnp.diff(batch) < 0))  # looser limits, shorter time


def test_gradients_of_the_duration_match_finite_differences(insertion_model, insertion_joint_path):
    """dT_f / d(limits) and dT_f / d(path weights) through both scans, against central
    differences (h = 1e-4: smaller steps drown in the rounding of T_f; T_f is piecewise smooth in
    them, 1e-4 relative agreement). task_a = 4 m/s^2 so that both it and joint limits bind."""
    path, joints = insertion_model.path, insertion_joint_path
    base = limits(joint_v=QDOT_MAX, joint_a=QDDOT_MAX, task_a=4.0)

    def duration(joint_a, task_a, weights):
        lim = base._replace(joint_a=joint_a, task_a=task_a)
        return topp(path._replace(weights=weights), lim, joint_path=joints, n_intervals=1000,
                    active=("task_a", "joint_v", "joint_a")).T_f

    args = (jnp.asarray(QDDOT_MAX, float), jnp.asarray(4.0), path.weights)
    grads = jax.jit(jax.grad(duration, argnums=(0, 1, 2)))(*args)
    assert float(jnp.linalg.norm(grads[0])) > 0 and float(grads[1]) < 0
    directions = (jnp.asarray(np.random.default_rng(0).normal(size=7)), jnp.asarray(1.0),
                  jnp.asarray(np.random.default_rng(1).normal(size=path.weights.shape)) * 1e-3)
    for k, direction in enumerate(directions):
        h = 1e-4

        def shifted(sign):
            moved = list(args)
            moved[k] = args[k] + sign * h * direction
            return float(duration(*moved))

        fd = (shifted(1) - shifted(-1)) / (2 * h)
        analytic = float(jnp.sum(grads[k] * direction))
        assert np.isfinite(analytic) and abs(analytic - fd) <= 1e-4 * abs(fd) + 1e-9


def test_the_old_module_path_still_works_and_warns():
    """``gdmp_jax.topp`` serves the same objects as :mod:`gdmp_jax.min_time.topp` for one release."""
    import gdmp_jax.topp as old
    from gdmp_jax.min_time import topp as new

    for name in new.__all__:
        with pytest.warns(DeprecationWarning, match=f"gdmp_jax.min_time.topp.{name}"):
            assert getattr(old, name) is getattr(new, name)
    with pytest.raises(AttributeError):
        old.no_such_name  # noqa: B018
