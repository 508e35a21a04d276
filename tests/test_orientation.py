"""The unit-quaternion GDMP (gdmp_jax.orientation): unit norm, fit and reproduction accuracy,
new goals, derivatives against finite differences, jit/vmap/grad, files, IK and the peer."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax import quaternion as quat
from gdmp_jax.demos import make_demo, with_orientation
from gdmp_jax.io import load_model, save_model
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.orientation import adapt, check_quaternion, evaluate_orientation, orientation_rollout
from gdmp_jax.primitives import get, own_clock


@pytest.fixture(scope="module")
def oriented():
    """The tremor-free insertion with a 0.94 rad turn of the hand, its model and its own phase."""
    demo = with_orientation(make_demo("insertion", tremor=0.0))
    model = fit_model(demo.t, demo.y, 0.006)
    law, n = own_clock(get("gdmp"), model, dt=1e-3)
    return demo, model, jax.vmap(law.phase)(jnp.arange(n))


def random_quaternions(rng, n):
    return np.asarray(quat.unit(rng.normal(size=(n, 4))))


def test_exp_log_round_trip_and_unit_norm_over_random_rotations():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(500, 3)) * rng.uniform(0, 3.0, (500, 1)) / np.sqrt(3)
    r[:5] *= 1e-9  # the small-angle branches
    q = quat.exp(r)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat.log(q), r, atol=1e-12)
    # the rotation matrix of a product is the product of the matrices
    a, b = random_quaternions(rng, 200), random_quaternions(rng, 200)
    np.testing.assert_allclose(quat.to_matrix(quat.multiply(a, b)), quat.to_matrix(a) @ quat.to_matrix(b), atol=1e-12)


def test_fitted_orientation_is_unit_and_within_a_degree_of_the_demonstration(oriented):
    _, model, _ = oriented
    count = int(model.samples.count)
    fine = np.linspace(0.0, float(model.path.s_f), 3001)
    q_fine = evaluate_orientation(model.orientation, fine)[0]
    assert np.max(np.abs(np.linalg.norm(q_fine, axis=1) - 1)) < 1e-9
    q = evaluate_orientation(model.orientation, model.samples.s[:count])[0]
    error = np.degrees(np.asarray(quat.angle_between(q, model.samples.y[:count, 3:7])))
    assert error.max() < 1.0, error.max()
    np.testing.assert_allclose(quat.angle_between(q[0], model.samples.y[0, 3:7]), 0.0, atol=1e-7)


def test_the_fit_is_continuous_through_the_double_cover(oriented):
    demo, _, _ = oriented
    flipped = demo.y.copy()
    flipped[::2, 3:] *= -1  # the same rotations, every other sign flipped
    model = fit_model(demo.t, flipped, 0.006)
    count = int(model.samples.count)
    q = evaluate_orientation(model.orientation, model.samples.s[:count])[0]
    assert np.degrees(np.max(quat.angle_between(q, model.samples.y[:count, 3:7]))) < 1.0


def test_angular_velocity_and_its_derivative_match_finite_differences(oriented):
    _, model, _ = oriented
    s = np.linspace(0.05, 0.6, 23)
    h = 1e-5
    q, omega, domega = evaluate_orientation(model.orientation, s)
    qp, omega_p, _ = evaluate_orientation(model.orientation, s + h)
    qm, omega_m, _ = evaluate_orientation(model.orientation, s - h)
    fd = 2 * np.asarray(quat.multiply((qp - qm) / (2 * h), quat.conjugate(q)))
    np.testing.assert_allclose(fd[:, 1:], omega, atol=1e-6)  # central differences: O(h^2) ~ 1e-10 relative
    np.testing.assert_allclose(fd[:, 0], 0.0, atol=1e-6)  # the scalar part of q' q^* vanishes for unit q
    np.testing.assert_allclose((omega_p - omega_m) / (2 * h), domega, atol=1e-5)


def test_rollout_follows_the_reference_and_keeps_unit_norm(oriented):
    _, model, phase = oriented
    out = orientation_rollout(model.orientation, phase, 1e-3)
    reference = evaluate_orientation(model.orientation, phase.x)[0]
    assert np.max(np.abs(np.linalg.norm(out.q, axis=1) - 1)) < 1e-9
    assert np.degrees(np.max(quat.angle_between(out.q, reference))) < 0.05


def test_new_goals_and_starts_are_reached_in_one_vmapped_call(oriented):
    _, model, phase = oriented
    rng = np.random.default_rng(1)
    goal_d = np.asarray(evaluate_orientation(model.orientation, model.path.s_f[None])[0][0])
    goals = np.asarray(quat.multiply(quat.exp(rng.normal(size=(64, 3)) * 0.4), goal_d))
    starts = np.asarray(quat.multiply(quat.exp(rng.normal(size=(64, 3)) * 0.2), model.orientation.q0))
    run = jax.jit(jax.vmap(lambda a, b: orientation_rollout(model.orientation, phase, 1e-3, a, b).q[jnp.array([0, -1])]))
    ends = run(starts, goals)
    # the smoothed phase starts a hair above s = 0 (eq. 20 filtered), hence 1e-3 rad, not round-off
    np.testing.assert_allclose(quat.angle_between(ends[:, 0], starts), 0.0, atol=1e-3)
    assert np.degrees(np.max(quat.angle_between(ends[:, 1], goals))) < 0.01
    # the adapted reference itself starts and ends there exactly
    ref = adapt(model.orientation, starts[0], goals[0])
    ends_ref = evaluate_orientation(ref, jnp.array([0.0, float(model.path.s_f)]))[0]
    np.testing.assert_allclose(quat.angle_between(ends_ref, np.stack([starts[0], goals[0]])), 0.0, atol=1e-7)


def test_gradient_through_the_rollout_matches_finite_differences(oriented):
    _, model, phase = oriented
    short = jax.tree.map(lambda x: x[::10], phase)
    target = np.asarray(quat.multiply(quat.exp(np.array([0.0, 0.2, 0.1])), model.orientation.q0))

    def loss(rotation_vector):
        goal = quat.multiply(quat.exp(rotation_vector), target)
        out = orientation_rollout(model.orientation, short, 1e-2, goal=goal)
        return jnp.sum(out.omega**2) * 1e-2

    r = jnp.array([0.1, -0.05, 0.02])
    grad = jax.jit(jax.grad(loss))(r)
    eps = 1e-6
    fd = [(loss(r + eps * e) - loss(r - eps * e)) / (2 * eps) for e in np.eye(3)]
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-9)


def test_model_files_keep_the_orientation_bit_for_bit(tmp_path, oriented):
    _, model, _ = oriented
    save_model(tmp_path / "m.npz", model)
    loaded = load_model(tmp_path / "m.npz")
    for a, b in zip(jax.tree.leaves(model.orientation), jax.tree.leaves(loaded.orientation)):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()


def test_reproduce_writes_the_orientation_columns_and_reaches_a_new_goal(tmp_path, oriented, capsys):
    from gdmp_jax.cli import main

    demo, model, _ = oriented
    save_model(tmp_path / "m.npz", model)
    goal = np.asarray(quat.multiply(quat.exp(np.array([0.0, 0.0, 0.3])), demo.y[-1, 3:]))
    args = ["reproduce", str(tmp_path / "m.npz"), "--goal-quat", *map(str, goal), "-o", str(tmp_path / "t.csv")]
    assert main(args) == 0
    with open(tmp_path / "t.csv") as fh:
        assert fh.readline().strip().split(",")[:11] == ["t", "x", "y", "z", "qw", "qx", "qy", "qz", "wx", "wy", "wz"]
    table = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    assert np.degrees(float(quat.angle_between(table[-1, 4:8], goal))) < 0.01
    assert np.max(np.abs(np.linalg.norm(table[:, 4:8], axis=1) - 1)) < 1e-9
    capsys.readouterr()
    assert main([*args[:2], "--start-quat", "0", "0", "0", "0", "-o", str(tmp_path / "t.csv")]) == 2
    assert "unit quaternion" in capsys.readouterr().err


def test_bad_quaternions_are_refused():
    for value, match in (([0, 0, 0, 0], "norm 0"), ([1, 1, 0, 0], "norm 1.41"), ([1, 0, 0], "4 values"),
                         ([np.nan, 1, 0, 0], "finite")):
        with pytest.raises(ValueError, match=match):
            check_quaternion("goal", value)
    np.testing.assert_allclose(check_quaternion("goal", [1.0005, 0, 0, 0]), [1, 0, 0, 0])


def test_ik_follows_the_varying_orientation(oriented):
    from gdmp_jax.path import evaluate
    from gdmp_jax.robot.panda import Q_MAX, Q_MIN, fit_joint_path, tcp_pose

    _, model, _ = oriented
    joints = fit_joint_path(model.samples, model.path, orientation=model.orientation)
    s = np.linspace(0.0, float(model.path.s_f), 200)
    q = evaluate(joints, s, order=0)[0]
    position, rotation = jax.vmap(tcp_pose)(q)
    wanted = quat.to_matrix(evaluate_orientation(model.orientation, s)[0])
    angle = np.arccos(np.clip((np.trace(np.swapaxes(rotation, 1, 2) @ wanted, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert np.degrees(angle.max()) < 1.0
    assert np.all(q >= Q_MIN - 1e-6) and np.all(q <= Q_MAX + 1e-6)


def test_against_movement_primitives_cartesian_dmp(oriented):
    """The peer's Cartesian DMP (time-indexed, the compare extra) and ours both reproduce the
    demonstrated orientation within 1 deg at matched time: the peer exactly on its own clock,
    ours through the 50 ms smoothing of the original phase (eq. 20)."""
    dmp_module = pytest.importorskip("movement_primitives.dmp")
    demo, model, phase = oriented
    ours = orientation_rollout(model.orientation, phase, 1e-3)
    index = np.clip(np.round(float(model.samples.t[0]) / 1e-3).astype(int) + np.arange(ours.q.shape[0]), 0, len(demo.t) - 1)
    error_ours = np.degrees(np.asarray(quat.angle_between(ours.q, demo.y[index, 3:])))
    t, y = demo.t[::10], demo.y[::10]
    peer = dmp_module.CartesianDMP(execution_time=t[-1], dt=0.01, n_weights_per_dim=50)
    peer.imitate(t, y)
    peer.configure(start_y=y[0], goal_y=y[-1])
    _, y_peer = peer.open_loop()
    n = min(len(y_peer), len(y))
    error_peer = np.degrees(np.asarray(quat.angle_between(y_peer[:n, 3:], y[:n, 3:])))
    assert error_ours.max() < 1.0 and error_peer.max() < 1.0, (error_ours.max(), error_peer.max())


def test_its_own_goal_reproduces_a_turn_past_half_a_turn():
    """A demonstration that turns 4 rad: the shorter arc to its goal is the other way round, and
    adapting to the demonstrated goal must keep the demonstrated direction of turning."""
    demo = with_orientation(make_demo("insertion", tremor=0.0), turn=(0.0, 0.0, 4.0))
    model = fit_model(demo.t, demo.y, 0.006)
    s = np.linspace(0.0, float(model.path.s_f), 50)
    goal = evaluate_orientation(model.orientation, model.path.s_f[None])[0][0]
    same = adapt(model.orientation, goal=goal)
    np.testing.assert_allclose(quat.angle_between(evaluate_orientation(same, s)[0],
                                                  evaluate_orientation(model.orientation, s)[0]), 0.0, atol=1e-6)


def test_the_min_time_phase_takes_an_angular_velocity_limit(oriented, tmp_path, capsys):
    from gdmp_jax.cli import main
    from gdmp_jax.min_time import limits, min_time_phase

    _, model, _ = oriented
    lim = limits(sdot=0.5, sddot=2.0)
    free = min_time_phase(model.path, lim)
    limited = min_time_phase(model.path, lim, orientation=model.orientation, angular_v=0.5)
    omega = np.linalg.norm(evaluate_orientation(model.orientation, limited.s)[1], axis=1) * np.asarray(limited.sdot)
    # enforced at the 2,000 grid points; between them the excess is second order (measured 2e-6)
    assert omega.max() <= 0.5 * (1 + 1e-4) and omega.max() >= 0.5 * 0.999
    assert float(limited.T_f) > float(free.T_f)
    with pytest.raises(ValueError, match="exact method"):
        min_time_phase(model.path, limits(sdot=0.5, sddot=2.0, sdddot=50.0), orientation=model.orientation, angular_v=0.5)
    save_model(tmp_path / "m.npz", model)
    args = ["plan", str(tmp_path / "m.npz"), "--sdot-max", "0.5", "--sddot-max", "2", "--angular-vmax", "0.5",
            "-o", str(tmp_path / "p.csv"), "--json"]
    assert main(args) == 0
    import json

    assert abs(json.loads(capsys.readouterr().out)["T_f"] - float(limited.T_f)) < 1e-3
