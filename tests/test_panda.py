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
    """``build("panda-position", path, dt=...)`` is the hand-made ``PandaRobot(dt, IK(path.start))`` of
    ``gdmp sweep --robot panda-position`` and the experiments (``"panda"``: the torque arm at the same joints); with an orientation field the IK holds the
    rotation of the field's point nearest the start (``hil_orientation``); ``start`` moves it."""
    from gdmp_jax import quaternion as quat
    from gdmp_jax import robot as robots
    from gdmp_jax.path import evaluate

    from gdmp_jax.robot.panda_torque import PandaTorqueRobot

    path = insertion_model.path
    q0, _ = inverse_kinematics(path.start[None])
    robot = robots.build("panda-position", path, dt=1e-3, impl="jax", joint_limits=True)
    assert isinstance(robot, PandaRobot) and robot.joint_limits and robot.impl == "jax" and not robot.differentiable
    np.testing.assert_array_equal(robot.q0, q0[0])
    assert float(robot.model.opt.timestep) == 1e-3
    torque = robots.build("panda", path, dt=1e-3, impl="jax", joint_limits=True)
    assert isinstance(torque, PandaTorqueRobot) and torque.joint_limits and not torque.differentiable
    np.testing.assert_array_equal(torque.q0, q0[0])
    assert float(torque.model.opt.timestep) == 1e-3 and torque.name == "panda" and robot.name == "panda-position"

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


# --- the torque-controlled Panda (registered as "panda"): one arm, one compiled scan for the
# hold, sine, step and hard-command cases (MJX compiles slowly on the CPU).

TORQUE_STEPS, TORQUE_DT = 600, 1e-3
TORQUE_Y0 = jnp.array([0.5, 0.0, 0.4])
SINE_W = (10.0, 40.0)  # rad/s
SINE_A = 0.005  # m


def _torque_arm(**options):
    """The torque Panda at :data:`TORQUE_Y0` holding the hand down (the 6-D differential IK)."""
    from gdmp_jax.robot.panda import DOWN
    from gdmp_jax.robot.panda_torque import PandaTorqueRobot

    q0, _ = inverse_kinematics(TORQUE_Y0[None])
    return PandaTorqueRobot(TORQUE_DT, q0[0], orientation=(np.asarray(TORQUE_Y0)[None], DOWN[None]), **options)


@pytest.fixture(scope="module")
def torque_arm():
    return _torque_arm()


def _torque_cases():
    """Commands ``(4, steps, 3)``, their rates and forces: hold (no change), a sine along x at each
    of :data:`SINE_W`, and a hard case (a 35 cm step and a 60 N push) that saturates the motors."""
    t = jnp.arange(TORQUE_STEPS) * TORQUE_DT
    ex = jnp.array([1.0, 0.0, 0.0])
    hold = jnp.broadcast_to(TORQUE_Y0, (TORQUE_STEPS, 3))
    sines = [TORQUE_Y0 + SINE_A * jnp.sin(w * t)[:, None] * ex for w in SINE_W]
    rates = [jnp.zeros_like(hold)] + [SINE_A * w * jnp.cos(w * t)[:, None] * ex for w in SINE_W] + [jnp.zeros_like(hold)]
    hard = hold + jnp.array([-0.2, 0.2, -0.2])
    forces = jnp.zeros((4, TORQUE_STEPS, 3)).at[3].set(jnp.array([0.0, 0.0, -60.0]))
    return jnp.stack([hold, *sines, hard]), jnp.stack(rates), forces


def _run(robot, commands, rates, forces):
    """The hand's position, the motor command and the joints of every step: ``(steps, 3)``,
    ``(steps, 7)``, ``(steps, 7)``."""

    def step(state, inputs):
        state = robot.step(state, None, *inputs)
        return state, (robot.output(state, None)[0], state.ctrl, state.qpos)

    return jax.lax.scan(step, robot.init(TORQUE_Y0, None), (commands, rates, forces))[1]


@pytest.fixture(scope="module")
def torque_runs(torque_arm):
    return jax.jit(jax.vmap(lambda *a: _run(torque_arm, *a)))(*_torque_cases())


def test_the_torque_panda_holds_its_pose_against_gravity(torque_arm, torque_runs):
    """Gravity on (21 N m on joint 4), zero command change for 0.6 s: with the compensation
    (qfrc_bias) the hand stays within 20 um of where it started (measured: 12 um without
    the orientation, the damped least squares' null-space pull toward the home pose; with
    it, less); the impedance alone would sag by its static deflection J K^-1 g(q0), > 0.2 mm."""
    positions, ctrl, _ = torque_runs
    assert float(torque_arm._mj_model.opt.gravity[2]) < -9.8 and float(jnp.max(jnp.abs(ctrl[0]))) > 20.0
    drift = float(jnp.max(jnp.linalg.norm(positions[0] - TORQUE_Y0, axis=-1)))
    sag = tcp_jacobian(torque_arm.q0) @ jnp.linalg.solve(torque_arm.stiffness, torque_arm._bias0)
    assert drift < 2e-5 and float(jnp.linalg.norm(sag)) > 10 * 2e-5, (drift, sag)


def test_the_torque_panda_tracks_a_sine_with_a_5_to_15_ms_delay(torque_runs):
    """The identified tracking at 10 and 40 rad/s (least-squares sine fit after 0.1 s): equivalent
    delay -phase/w in 5-15 ms, gain within [0.9, 1.05] (fig16_mjx measures 10.1 and 10.0 ms, gains
    0.997 and 0.961)."""
    positions, _, _ = torque_runs
    t = np.arange(TORQUE_STEPS) * TORQUE_DT
    settled = t >= 0.1
    for k, w in enumerate(SINE_W, start=1):
        basis = np.stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)], 1)[settled]
        (a, b, _), *_ = np.linalg.lstsq(basis, np.asarray(positions[k, :, 0])[settled], rcond=None)
        delay, gain = -np.arctan2(b, a) / w, np.hypot(a, b) / SINE_A
        assert 0.005 < delay < 0.015 and 0.9 < gain < 1.05, (w, delay, gain)


def test_the_torque_panda_never_commands_beyond_its_torque_limits(torque_runs):
    """A 35 cm step and a 60 N push: the impedance saturates (some joint at its limit) and every
    motor command stays within tau_max = [87, 87, 87, 87, 12, 12, 12] N m."""
    from gdmp_jax.robot.panda_torque import TAU_MAX

    positions, ctrl, _ = torque_runs
    assert bool(jnp.all(jnp.isfinite(positions)))
    assert bool(jnp.all(jnp.abs(ctrl) <= TAU_MAX + 1e-12))
    assert bool(jnp.any(jnp.abs(ctrl[3]) >= TAU_MAX - 1e-9))


def test_gradients_flow_through_the_torque_panda_and_its_command_path(torque_arm):
    """``jax.grad`` through 5 steps behind the delay/low-pass (JAX, no joint limits, float64):
    finite and equal to central differences (1e-4 relative)."""
    from types import SimpleNamespace

    from gdmp_jax.robot import CommandPath

    assert torque_arm.differentiable
    robot = CommandPath(torque_arm, dt=TORQUE_DT)
    params = SimpleNamespace(robot=SimpleNamespace(t0=jnp.asarray(0.002), tau=jnp.asarray(0.003)))

    def hand(offset):
        step = lambda _, s: robot.step(s, params, TORQUE_Y0 + offset, jnp.zeros(3), jnp.zeros(3))  # noqa: E731
        state = jax.lax.fori_loop(0, 5, step, robot.init(TORQUE_Y0, params))
        return robot.output(state, params)[1] @ jnp.array([1.0, 2.0, 3.0])

    value_and_grad = jax.jit(jax.value_and_grad(hand))  # one compile for the gradient and the differences
    x, eps = jnp.full(3, 1e-3), 1e-6
    grad = value_and_grad(x)[1]
    fd = [(value_and_grad(x.at[i].add(eps))[0] - value_and_grad(x.at[i].add(-eps))[0]) / (2 * eps) for i in range(3)]
    assert bool(jnp.all(jnp.isfinite(grad))) and float(jnp.linalg.norm(grad)) > 0
    np.testing.assert_allclose(grad, fd, rtol=1e-4)


def test_mujoco_warp_runs_the_torque_panda_like_the_jax_implementation(torque_runs):
    """The same four cases on MuJoCo Warp (float32) with the joint limits on (the constraint
    solver) against MJX's JAX implementation (float64, limits off): the hold and the sines, which
    stay far from the limits, agree to 0.1 mm over 600 steps; in the hard case the Warp arm keeps
    its joints within their ranges and its torques within tau_max."""
    pytest.importorskip("warp", reason="impl='warp' needs warp-lang (pip install -e '.[test]' installs it)")
    from gdmp_jax.robot.panda_torque import TAU_MAX

    arm = _torque_arm(impl="warp", joint_limits=True)
    cases = jax.tree.map(lambda a: a.astype(jnp.float32), _torque_cases())

    positions, ctrl, q = jax.jit(jax.vmap(lambda *a: _run(arm, *a)))(*cases)
    np.testing.assert_allclose(positions[:3], torque_runs[0][:3], atol=1e-4)
    assert bool(jnp.all(jnp.isfinite(positions))) and bool(jnp.all(jnp.abs(ctrl) <= TAU_MAX + 1e-5))
    assert bool(jnp.all((q[3] >= Q_MIN - 0.01) & (q[3] <= Q_MAX + 0.01)))
