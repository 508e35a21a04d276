import jax
import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from gdmp_jax.loop import LoopConfig, loop_params, simulate  # noqa: E402
from gdmp_jax.robot.panda import MODEL_PATH, Q_MAX, Q_MIN, PandaRobot, inverse_kinematics, tcp_jacobian, tcp_pose  # noqa: E402


def test_model_loads_in_mujoco_and_mjx():
    from mujoco import mjx

    model = mujoco.MjModel.from_xml_path(MODEL_PATH)
    assert model.nq == 7 and model.nu == 7
    np.testing.assert_allclose(model.jnt_range, np.stack([Q_MIN, Q_MAX], axis=1))
    mjx.put_model(model)


def test_dh_kinematics_match_mujoco():
    model = mujoco.MjModel.from_xml_path(MODEL_PATH)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    qs = rng.uniform(Q_MIN, Q_MAX, size=(100, 7))
    pos, rot = jax.vmap(tcp_pose)(jnp.asarray(qs))
    jac = jax.vmap(tcp_jacobian)(jnp.asarray(qs))
    jacp = np.zeros((3, 7))
    for k, q in enumerate(qs):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jacp, None, 0)
        np.testing.assert_allclose(pos[k], data.site_xpos[0], atol=1e-9)
        np.testing.assert_allclose(rot[k], data.site_xmat[0].reshape(3, 3), atol=1e-9)
        np.testing.assert_allclose(jac[k], jacp, atol=1e-9)


def test_ik_along_demonstration_and_unreachable(insertion_model):
    c = int(insertion_model.samples.count)
    targets = insertion_model.samples.y[:c, :3]
    q, residual = inverse_kinematics(targets)
    assert float(jnp.max(residual)) < 1e-6
    assert bool(jnp.all((q >= Q_MIN - 1e-12) & (q <= Q_MAX + 1e-12)))
    pos, rot = jax.vmap(tcp_pose)(q)
    np.testing.assert_allclose(pos, targets, atol=1e-6)
    np.testing.assert_allclose(rot, np.broadcast_to(np.diag([1.0, -1.0, -1.0]), rot.shape), atol=1e-5)
    with pytest.raises(ValueError, match=r"IK target 1 .* out of reach: residual"):
        inverse_kinematics(np.array([[0.4, 0.0, 0.4], [2.0, 0.0, 0.4]]))


def test_mjx_panda_follows_the_guided_path(insertion_model):
    path = insertion_model.path
    q0, _ = inverse_kinematics(path.start[None])
    robot = PandaRobot(1e-3, q0[0])
    params = loop_params(path, m=2.0, b=17.0, k_h=300.0, b_h=10.0, speed=0.15, s_stop=0.3)
    out = jax.jit(lambda p: simulate(path, p, LoopConfig(duration=1.5), robot=robot))(params)
    ideal = simulate(path, params, LoopConfig(duration=1.5))
    assert bool(out.finite)
    assert float(out.tracking_error) < 0.02  # position control of a real arm: mm-level lag
    np.testing.assert_allclose(out.s_final, ideal.s_final, rtol=0.1)
    assert abs(float(out.cos_theta_rms) - float(ideal.cos_theta_rms)) < 0.05


def test_the_delay_reaches_the_mjx_panda_as_it_reaches_the_ideal_robot(insertion_model):
    """t0 = 30 ms on the command path: the Panda's metrics change, in the same direction and by
    a similar amount as those of the ideal robot behind the same delay line (measured: the mean
    tracking error grows by 4.5 mm on the Panda and 4.4 mm on the ideal robot)."""
    path = insertion_model.path
    q0, _ = inverse_kinematics(path.start[None])
    robot = PandaRobot(1e-3, q0[0])
    params = loop_params(path, m=2.0, b=17.0, t0=jnp.array([0.0, 0.03]), k_h=300.0, b_h=10.0, speed=0.15, s_stop=0.3)
    config = LoopConfig(duration=1.5)
    panda = jax.jit(jax.vmap(lambda p: simulate(path, p, config, robot=robot)._replace(trajectory=None)))(params)
    ideal = jax.vmap(lambda p: simulate(path, p, config)._replace(trajectory=None))(params)
    grow_panda = float(panda.tracking_error[1] - panda.tracking_error[0])
    grow_ideal = float(ideal.tracking_error[1] - ideal.tracking_error[0])
    assert 0.5 * grow_ideal < grow_panda < 2.0 * grow_ideal
    for out in (panda, ideal):
        assert float(out.passivity_residual[1]) > float(out.passivity_residual[0])
        assert float(out.sdot_rmsd[1]) > float(out.sdot_rmsd[0])


def test_joint_path_reproduces_the_task_path(insertion_model):
    from gdmp_jax.path import evaluate
    from gdmp_jax.robot.panda import fit_joint_path

    path, samples = insertion_model.path, insertion_model.samples
    goal = path.goal + jnp.array([0.03, -0.02, 0.05])
    joint_path = fit_joint_path(samples, path, goal=goal)
    s = jnp.linspace(0.0, float(path.s_f), 300)
    q, dq, ddq = evaluate(joint_path, s, order=2)
    tcp = jax.vmap(lambda x: tcp_pose(x)[0])(q)
    eta = (goal - path.start) / (path.goal - path.start)
    expected = goal + eta * (evaluate(path, s, order=0)[0] - path.goal)
    assert float(jnp.max(jnp.linalg.norm(tcp - expected, axis=-1))) < 5e-3  # two RBF fits of the same samples
    assert bool(jnp.all(jnp.isfinite(dq))) and bool(jnp.all(jnp.isfinite(ddq)))


def test_a_float32_loop_runs_on_the_mjx_panda_and_stays_float32(insertion_model):
    """MJX computes in float64 under x64; the loop reads the hand in its own dtype, so a float32
    path gives a float32 loop whose metrics match the float64 loop's to float32's resolution
    accumulated over 1,000 steps (1e-3 relative)."""
    path = insertion_model.path
    path32 = jax.tree.map(lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x, path)
    q0, _ = inverse_kinematics(path.start[None])
    robot = PandaRobot(1e-3, q0[0])
    config = LoopConfig(duration=1.0)
    out = {}
    for name, p in (("f64", path), ("f32", path32)):
        params = loop_params(p, m=2.0, b=17.0, k_h=300.0, b_h=10.0, speed=0.15, s_stop=0.3)
        out[name] = jax.jit(lambda q, p=p: simulate(p, q, config, robot=robot)._replace(trajectory=None))(params)
    assert out["f32"].tracking_error.dtype == jnp.float32 and bool(out["f32"].finite)
    for metric in ("tracking_error", "effort", "s_final", "cos_theta_rms"):
        np.testing.assert_allclose(getattr(out["f32"], metric), getattr(out["f64"], metric), rtol=1e-3)


@pytest.mark.parametrize("impl", ["jax", "warp"])
def test_an_orientation_field_turns_the_hand_as_the_task_asks(impl):
    """The 6-D differential IK: held at one point with a wanted rotation 34 deg away, the hand
    turns onto it (within 0.1 deg after 1.5 s) and keeps its position (within 0.1 mm), on MJX's
    JAX implementation and on MuJoCo Warp."""
    from gdmp_jax import quaternion as quat

    if impl == "warp":
        pytest.importorskip("warp", reason="impl='warp' needs warp-lang (pip install -e '.[test]' installs it)")
    y0 = jnp.array([0.5, 0.0, 0.4])
    q0, _ = inverse_kinematics(y0[None])
    wanted = np.asarray(quat.to_matrix(quat.multiply(quat.exp(jnp.array([0.3, 0.0, 0.5])), jnp.array([0.0, 1.0, 0.0, 0.0]))))
    robot = PandaRobot(1e-3, q0[0], orientation=(np.asarray(y0)[None], wanted[None]), impl=impl)
    step = jax.jit(lambda s: robot.step(s, None, y0, jnp.zeros(3), jnp.zeros(3)))
    state = robot.init(y0, None)
    for _ in range(1500):
        state = step(state)
    rotation = np.asarray(state.site_xmat[0]).reshape(3, 3)
    angle = np.degrees(np.arccos(np.clip((np.trace(rotation.T @ wanted) - 1) / 2, -1, 1)))
    assert angle < 0.1 and np.linalg.norm(np.asarray(state.site_xpos[0]) - np.asarray(y0)) < 1e-4


@pytest.mark.parametrize("joint_limits", [False, True])
def test_mujoco_warp_runs_the_panda_loop_like_the_jax_implementation(insertion_model, joint_limits):
    """MuJoCo Warp (float32) against MJX's JAX implementation (float64 under x64) on the same
    loops, with the constraint solver off and on: equal to float32 integration (2e-3 relative;
    the loop's own float32 run differs from float64 by 1e-3, test above)."""
    pytest.importorskip("warp", reason="impl='warp' needs warp-lang (pip install -e '.[test]' installs it)")
    path = insertion_model.path
    q0, _ = inverse_kinematics(path.start[None])
    config = LoopConfig(duration=0.4, window=0.1)
    params = loop_params(path, m=np.array([1.0, 3.0]), b=17.0, t0=0.01, k_h=300.0, b_h=10.0, speed=0.15,
                         tremor=0.5, seed=np.arange(2))
    out = {}
    for impl in ("jax", "warp"):
        robot = PandaRobot(1e-3, q0[0], impl=impl, joint_limits=joint_limits)
        out[impl] = jax.jit(jax.vmap(lambda p, r=robot: simulate(path, p, config, robot=r)._replace(trajectory=None)))(params)
    assert np.all(np.asarray(out["warp"].finite))
    for metric in ("tracking_error", "effort", "s_final", "cos_theta_rms", "path_error_max"):
        np.testing.assert_allclose(getattr(out["warp"], metric), getattr(out["jax"], metric), rtol=2e-3, err_msg=metric)


def test_gradients_refuse_warp_and_the_constraint_solver(insertion_model):
    from gdmp_jax.tuning import admittance_objective, humans_by_delays

    path = insertion_model.path
    q0, _ = inverse_kinematics(path.start[None])
    batch = humans_by_delays(path, [(300.0, 10.0)], [0.0], speed=0.15)
    with pytest.raises(ValueError, match="gradients through the Panda"):
        admittance_objective(path, batch, LoopConfig(duration=0.2, window=0.05),
                             robot=PandaRobot(1e-3, q0[0], joint_limits=True))
    with pytest.raises(ValueError, match="impl must be"):
        PandaRobot(1e-3, q0[0], impl="cuda")


def test_the_registry_builds_the_panda_as_the_sweep_and_the_experiments_did(insertion_model):
    """``build("panda", path, dt=...)`` is the hand-made ``PandaRobot(dt, IK(path.start))`` of
    ``gdmp sweep --robot panda`` and the experiments; with an orientation field the IK holds the
    rotation of the field's point nearest the start (``hil_orientation``); ``start`` moves it."""
    from gdmp_jax import quaternion as quat
    from gdmp_jax import robot as robots
    from gdmp_jax.path import evaluate

    path = insertion_model.path
    q0, _ = inverse_kinematics(path.start[None])
    robot = robots.build("panda", path, dt=1e-3, impl="jax", joint_limits=True)
    assert isinstance(robot, PandaRobot) and robot.joint_limits and robot.impl == "jax" and not robot.differentiable
    np.testing.assert_array_equal(robot.q0, q0[0])
    assert float(robot.model.opt.timestep) == 1e-3

    positions = evaluate(path, jnp.linspace(0.0, float(path.s_f), 50), order=0)[0]
    turned = quat.to_matrix(quat.multiply(quat.exp(jnp.array([0.0, 0.0, 0.2])), jnp.array([0.0, 1.0, 0.0, 0.0])))
    rotations = jnp.broadcast_to(turned, (50, 3, 3))
    q0, _ = inverse_kinematics(path.start[None], rotation=rotations[0])
    robot = robots.build("panda", path, dt=1e-3, orientation=(positions, rotations))
    np.testing.assert_array_equal(robot.q0, q0[0])
    np.testing.assert_array_equal(robot.orientation[1], rotations)

    start = path.start + jnp.array([0.0, 0.02, 0.0])
    pos, _ = tcp_pose(robots.build("panda", path, dt=1e-3, start=start).q0)
    np.testing.assert_allclose(pos, start, atol=1e-6)
