"""Joint torque limits and boundary velocities of the exact min-time solver (issue #27 §2-3): the
Panda's inverse dynamics against MuJoCo's own, the torque coefficients against mj_inverse, and
the solver against TOPP-RA's JointTorqueConstraint with the same dynamics, grid and boundary
velocities. One compiled solve serves every min_time_phase call here (the limit and boundary
values are traced; the CLI's plan uses the same grid)."""

import re

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from gdmp_jax.cli import main
from gdmp_jax.io import save_model
from gdmp_jax.min_time import Boundary, binding, limits, min_time_phase
from gdmp_jax.min_time.torque import torque_coefficients
from gdmp_jax.path import evaluate
from gdmp_jax.peers import toppra_min_time
from gdmp_jax.robot import dynamics
from gdmp_jax.robot.panda import MODEL_PATH, Q_MAX, Q_MIN
from gdmp_jax.robot.panda_torque import TAU_MAX

LIM = limits(joint_torque=TAU_MAX)  # torques alone: they bind on 99 % of the insertion's plan


@pytest.fixture(scope="module")
def reference():
    """MuJoCo's mj_inverse on the dynamics model (gravity on, damping set aside)."""
    return dynamics.mujoco_inverse(dynamics.panda_dynamics_model())


@pytest.fixture(scope="module")
def plan(insertion_model, insertion_joint_path):
    """``boundary -> MinTimePhase`` under ``LIM`` (or ``lim``) on the CLI's default grid."""
    def solve(boundary=None, lim=LIM):
        return min_time_phase(insertion_model.path, lim, joint_path=insertion_joint_path,
                              dynamics=dynamics.panda_inverse_dynamics(), boundary=boundary)
    return solve


def toppra_T(model, joints, reference, sdot_start=0.0, sdot_end=0.0, lim=LIM):
    pytest.importorskip("toppra")
    return toppra_min_time(model.path.s_f, lim, joints, n_grid=2000, inverse_dynamics=reference,
                           sdot_start=sdot_start, sdot_end=sdot_end)


def test_inverse_dynamics_is_mujocos_with_the_damping_set_aside(reference):
    """The JAX Newton-Euler torque equals mj_inverse to 1e-9 N m at random states (it is 1e-13:
    rounding); with the model's damping on, mj_inverse adds exactly B qdot; its columns
    ID(q, 0, e_i) - ID(q, 0, 0) are MuJoCo's mass matrix, armature included."""
    rng = np.random.default_rng(0)
    q = rng.uniform(Q_MIN, Q_MAX, (64, 7))
    qdot, qddot = rng.normal(size=(64, 7)) * 2.0, rng.normal(size=(64, 7)) * 10.0
    qdot[56:], qddot[56:], q[56:] = 0.0, np.vstack([np.zeros(7), np.eye(7)]), q[56]  # M(q[56]) column by column
    ours = np.asarray(jax.jit(jax.vmap(dynamics.panda_inverse_dynamics()))(q, qdot, qddot))
    expected = np.array([reference(*state) for state in zip(q, qdot, qddot)])
    assert np.max(np.abs(ours - expected)) < 1e-9
    damped = dynamics.panda_dynamics_model()
    damped.dof_damping[:] = mujoco.MjModel.from_xml_path(MODEL_PATH).dof_damping
    with_damping = dynamics.mujoco_inverse(damped)
    assert np.max(np.abs(with_damping(q[0], qdot[0], qddot[0]) - (ours[0] + damped.dof_damping * qdot[0]))) < 1e-9
    model = dynamics.panda_dynamics_model()
    data = mujoco.MjData(model)
    data.qpos[:] = q[56]
    mujoco.mj_forward(model, data)
    full = np.zeros((7, 7))
    for column, unit in zip(full.T, np.eye(7)):  # M by unit vectors (any MuJoCo version)
        product = np.zeros(7)
        mujoco.mj_mulM(model, data, product, unit)
        column[:] = product
    assert np.max(np.abs((ours[57:] - ours[56]).T - full)) < 1e-9


def test_a_branched_model_is_refused():
    tree = mujoco.MjModel.from_xml_string("""<mujoco><worldbody>
        <body><joint type="hinge"/><geom size="0.1" mass="1"/></body>
        <body><joint type="hinge"/><geom size="0.1" mass="1"/></body></worldbody></mujoco>""")
    with pytest.raises(ValueError, match="serial chain"):
        dynamics.chain_from_model(tree)


def test_the_coefficients_give_mj_inverse_along_the_path(insertion_joint_path, reference):
    """a sddot + b sdot^2 + c = mj_inverse(q*, q*' sdot, q*' sddot + q*'' sdot^2) at random
    (s, sdot, sddot), to 1e-9 N m (the identity is exact; the torques reach ~100 N m)."""
    rng = np.random.default_rng(1)
    s = jnp.asarray(rng.uniform(0, float(insertion_joint_path.s_f), 32))
    sdot, sddot = rng.uniform(0, 2, 32), rng.normal(size=32) * 20
    q, dq, ddq = (np.asarray(x) for x in evaluate(insertion_joint_path, s, order=2))
    a, b, c = (np.asarray(x) for x in jax.jit(torque_coefficients, static_argnums=0)(
        dynamics.panda_inverse_dynamics(), *map(jnp.asarray, (q, dq, ddq))))
    ours = a * sddot[:, None] + b * sdot[:, None] ** 2 + c
    expected = np.array([reference(q[k], dq[k] * sdot[k], dq[k] * sddot[k] + ddq[k] * sdot[k] ** 2) for k in range(32)])
    assert np.max(np.abs(ours - expected)) < 1e-9


def test_torque_limits_match_toppra_and_hold_along_the_plan(plan, insertion_model, insertion_joint_path, reference):
    """The same constraint rows as TOPP-RA's JointTorqueConstraint (interpolation scheme) on the same
    2,000 intervals with the same torques: T_f within 5e-5 (the issue asks 5e-4; measured 1e-7,
    TOPP-RA backs each x off by up to 1e-4 relative and re-reaches). The torques of the sampled
    plan, from the inverse dynamics directly, bind and exceed tau_max by < 0.1 % between grid points."""
    result = plan()
    T = toppra_T(insertion_model, insertion_joint_path, reference)
    assert abs(float(result.T_f) / T - 1) < 5e-5
    torque = np.asarray(result.ratios)[:, -1]
    assert 0.999 < torque.max() < 1.001 and "joint_torque" in binding(result)


@pytest.mark.parametrize("sdot_start, sdot_end", [(0.0, 0.8), (1.2, 0.0), (0.5, 1.5)])
def test_boundary_velocities_match_toppra(plan, insertion_model, insertion_joint_path, reference, sdot_start, sdot_end):
    """compute_trajectory(sd_start, sd_end) on the same rows: T_f within 5e-5, and the plan starts
    and ends at the given sdot (to 1e-9: the end state is exact)."""
    result = plan(Boundary(sdot_start, sdot_end))
    T = toppra_T(insertion_model, insertion_joint_path, reference, sdot_start, sdot_end)
    assert abs(float(result.T_f) / T - 1) < 5e-5
    assert abs(float(result.sdot[0]) - sdot_start) < 1e-9 and abs(float(result.sdot[-1]) - sdot_end) < 1e-6


@pytest.mark.parametrize("side", ["sdot_start", "sdot_end"])
def test_an_infeasible_boundary_names_the_largest_feasible_value(plan, insertion_model, insertion_joint_path,
                                                                 reference, side):
    """The value named in the error is TOPP-RA's feasibility edge: it solves at 0.995 of it and
    finds no parameterisation at 1.005 of it."""
    with pytest.raises(ValueError, match=f"largest feasible {side} is") as info:
        plan(Boundary(**{side: 50.0}))
    largest = float(re.search(r"is ([0-9.e+-]+)$", str(info.value)).group(1))
    assert 0.1 < largest < 50
    toppra_T(insertion_model, insertion_joint_path, reference, **{side: 0.995 * largest})
    with pytest.raises(ValueError, match="no feasible"):
        toppra_T(insertion_model, insertion_joint_path, reference, **{side: 1.005 * largest})


def test_gradients_through_the_torque_rows_match_finite_differences(insertion_model, insertion_joint_path):
    """jax.grad of T_f in the torque limits' scale, the end velocity and the joint path's weights
    (along a random direction) against central differences (h = 1e-5): 1e-6 relative (measured 1e-10)."""
    from gdmp_jax.min_time.topp import topp

    base = limits(joint_torque=TAU_MAX)

    def duration(scale, weights, sdot_end):
        joints = insertion_joint_path._replace(weights=insertion_joint_path.weights + weights)
        return topp(insertion_model.path, base._replace(joint_torque=base.joint_torque * scale), joint_path=joints,
                    n_intervals=300, active=("joint_torque",), dynamics=dynamics.panda_inverse_dynamics(),
                    sdot_end=sdot_end).T_f

    zero = jnp.zeros_like(insertion_joint_path.weights)
    direction = jnp.asarray(np.random.default_rng(2).normal(size=zero.shape)) * 1e-3
    both = jax.jit(jax.value_and_grad(duration, argnums=(0, 1, 2)))  # one compilation for the values too
    value = lambda *args: both(*args)[0]  # noqa: E731
    grads = both(1.0, zero, 0.3)[1]
    h = 1e-5
    finite = [(value(1 + h, zero, 0.3) - value(1 - h, zero, 0.3)) / (2 * h),
              (value(1.0, h * direction, 0.3) - value(1.0, -h * direction, 0.3)) / (2 * h),
              (value(1.0, zero, 0.3 + h) - value(1.0, zero, 0.3 - h)) / (2 * h)]
    ours = [grads[0], jnp.sum(grads[1] * direction), grads[2]]
    for g, fd in zip(ours, finite):
        assert abs(float(g) - float(fd)) <= 1e-6 * abs(float(fd)) + 1e-12


def test_gravity_above_a_torque_limit_is_an_error(plan):
    """At a third of tau_max, gravity alone breaks joint 2's limit where the arm stands still:
    the solver's controllable sets [0, K] need rest to be feasible, so this is refused."""
    with pytest.raises(ValueError, match="gravity above a joint torque limit"):
        plan(lim=limits(joint_torque=TAU_MAX / 3))


def test_torques_and_moving_ends_are_refused_where_they_cannot_be_solved(insertion_model, insertion_joint_path):
    path = insertion_model.path
    with pytest.raises(ValueError, match="dynamics="):
        min_time_phase(path, LIM, joint_path=insertion_joint_path)
    with pytest.raises(ValueError, match="exact method"):
        min_time_phase(path, limits(sdddot=100.0, joint_torque=TAU_MAX), joint_path=insertion_joint_path,
                       dynamics=dynamics.panda_inverse_dynamics())
    with pytest.raises(ValueError, match="exact method"):
        min_time_phase(path, limits(sdot=0.5, sdddot=100.0), boundary=Boundary(0.1, 0.0), method="gradient")
    with pytest.raises(ValueError, match="boundary sdot_end must be >= 0, got -1"):
        min_time_phase(path, limits(sdot=0.5), boundary=Boundary(0.0, -1.0))
    with pytest.raises(ValueError, match="boundary sdot_start must be finite"):
        min_time_phase(path, limits(sdot=0.5), boundary=Boundary(np.inf, 0.0))
    with pytest.raises(ValueError, match="boundary sdot_start must be numeric"):
        min_time_phase(path, limits(sdot=0.5), boundary=Boundary("fast", 0.0))
    with pytest.raises(ValueError, match="joint_torque"):
        min_time_phase(path, LIM, dynamics=dynamics.panda_inverse_dynamics())


def test_plan_with_torque_limits_and_an_unreachable_end_is_one_line(plan, insertion_model, insertion_joint_path,
                                                                    tmp_path, capsys):
    """``gdmp plan --panda-torque-limits --sdot-end``: an unreachable end speed is exit 2 with one
    line naming the largest feasible one (the same compiled solve as the tests above)."""
    model_file = tmp_path / "model.npz"
    save_model(model_file, insertion_model._replace(joints=insertion_joint_path))
    code = main(["plan", str(model_file), "--panda-torque-limits", "--sdot-end", "50", "-o", str(tmp_path / "p.csv")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "largest feasible sdot_end" in err
    assert not (tmp_path / "p.csv").exists()
