"""The jerk-limited interior point method (``method="jerk"``, :mod:`gdmp_jax.min_time.jerk`) against
the S-curve closed form (facts.md section 5), CasADi/IPOPT on the same formulation and grid, and
finite differences of its own ``T_f``.

Tolerances: on ``N`` time intervals the grid optimum lies above the continuous one by less than
one interval (``T* <= T_N <= T* (1 + 1/N)``: the S-curve's seven switching times fall between
knots); against IPOPT the issue's 0.1 % (both solve to a relative 1e-10); every limit at every
knot and on every interval to ``1 + 1e-9`` (the finish meets the binding row exactly); the
gradient to 1e-4 relative (central differences with a relative step of 1e-4: their truncation
is ~1e-8, their rounding ~1e-11 / 1e-4 from the solver's tolerance on ``T_f``, and the
multipliers hold the dual residual to 1e-4).
"""

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gdmp_jax import _validation
from gdmp_jax.min_time import Boundary, limits, min_time_phase
from gdmp_jax.path import evaluate, fit_path
from gdmp_jax.robot.panda import QDDOT_MAX, QDOT_MAX
from gdmp_jax.sampling import spatial_sampling

from conftest import s_curve_duration

N = 100  # time intervals of most tests: IPOPT takes a fraction of a second there
FEASIBLE = 1.0 + 1e-9
# the solver warns where it stops at its iteration limit before converging: here a failure
pytestmark = pytest.mark.filterwarnings("error:the jerk-limited solver:RuntimeWarning")
SCURVE = {"L=2.142": (2.142, 0.5, 10.0, 100.0), "L=1": (1.0, 1.0, 2.0, 100.0)}  # facts.md section 5
JOINT_LIMITS = {"sdot": 0.5, "sddot": 10.0, "sdddot": 100.0, "joint_v": QDOT_MAX, "joint_a": QDDOT_MAX}


def straight_path(length: float):
    t = np.linspace(0.0, 2.0, 2001)
    y = np.stack([t / 2 * length, 0 * t, 0 * t], 1)
    return fit_path(spatial_sampling(t, y, length / 300, append_last=True))


def jerk(path, lim, n=N, **kwargs):
    return min_time_phase(path, lim, n_cells=n, oversample=1, method="jerk", **kwargs)


@pytest.fixture(scope="module")
def lines():
    return {name: straight_path(L) for name, (L, *_) in SCURVE.items()}


@pytest.fixture(scope="module")
def ipopt():
    pytest.importorskip("casadi")
    from gdmp_jax.peers import ipopt_min_time

    return ipopt_min_time


@pytest.mark.parametrize("name", SCURVE)
def test_s_curve_closed_form_from_above(name, lines, ipopt):
    path = lines[name]
    _, v, a, j = SCURVE[name]
    lim = limits(sdot=v, sddot=a, sdddot=j)
    closed = s_curve_duration(float(path.s_f), v, a, j)
    T = []
    for n in (N // 2, N, 2 * N):  # N / 2 = 50: the iterates drifted there before the centring floor
        out = jerk(path, lim, n)
        T.append(float(out.T_f))
        assert closed <= T[-1] <= closed * (1 + 1 / n), (n, T[-1], closed)
        assert float(out.max_ratio) <= FEASIBLE
    assert T[0] > T[1] > T[2], T  # converging from above
    reference = ipopt(path, lim, n_grid=N)
    assert abs(T[1] / reference - 1) < 1e-3, (T[1], reference)


@pytest.fixture(scope="module")
def joint_problem(insertion_model, insertion_joint_path):
    lim = limits(**JOINT_LIMITS)
    return insertion_model.path, insertion_joint_path, lim, jerk(insertion_model.path, lim, joint_path=insertion_joint_path)


def test_panda_joint_problem_matches_ipopt(joint_problem, ipopt):
    path, joints, lim, out = joint_problem
    reference = ipopt(path, lim, joint_path=joints, n_grid=N)
    assert abs(float(out.T_f) / reference - 1) < 1e-3, (float(out.T_f), reference)


def test_task_norms_match_ipopt(insertion_model, ipopt):
    path, lim = insertion_model.path, limits(task_v=0.5, task_a=2.0, sdddot=50.0)  # (24), (25) on the curved path
    out = jerk(path, lim)
    reference = ipopt(path, lim, n_grid=N)
    assert abs(float(out.T_f) / reference - 1) < 1e-3, (float(out.T_f), reference)
    assert float(out.max_ratio) <= FEASIBLE


def test_every_limit_met_at_every_knot(joint_problem):
    path, joints, lim, out = joint_problem
    ratios = np.asarray(out.ratios)
    assert ratios.shape == (N + 1, 8)
    assert ratios.max() <= FEASIBLE
    np.testing.assert_allclose(float(out.max_ratio), 1.0, rtol=1e-9)  # the finish makes a row bind
    # the phase starts and ends at rest, and its knot values are those of one C2 cubic spline
    t, s, sdot, sddot, sdddot = (np.asarray(x) for x in (out.t, out.s, out.sdot, out.sddot, out.sdddot))
    np.testing.assert_allclose([s[0], sdot[0], sdot[-1], sddot[0], sddot[-1]], 0.0, atol=1e-9)
    np.testing.assert_allclose(s[-1], float(path.s_f), rtol=1e-12)
    h = np.diff(t)
    np.testing.assert_allclose(sddot[1:], sddot[:-1] + sdddot[:-1] * h, atol=1e-9 * lim.sddot)
    np.testing.assert_allclose(sdot[1:], sdot[:-1] + sddot[:-1] * h + sdddot[:-1] * h**2 / 2, atol=1e-9)
    np.testing.assert_allclose(s[1:], s[:-1] + sdot[:-1] * h + sddot[:-1] * h**2 / 2 + sdddot[:-1] * h**3 / 6,
                               atol=1e-9)
    # a jerk limit is set: auto takes this method
    auto = min_time_phase(path, lim, joint_path=joints, n_cells=N, oversample=1)
    np.testing.assert_array_equal(np.asarray(auto.T_f), np.asarray(out.T_f))
    np.testing.assert_array_equal(np.asarray(auto.s), s)


def test_gradient_of_T_f_matches_finite_differences(joint_problem):
    path, joints, lim, _ = joint_problem

    def T_f(limits_):
        return min_time_phase(path, limits_, joint_path=joints, n_cells=N, oversample=1, method="jerk", degree=2).T_f

    grad = jax.grad(T_f)(lim)  # one compiled gradient for every limit
    step, scale = 1e-4, float(T_f(lim))
    for field in ("sdot", "sddot", "sdddot", "joint_v", "joint_a"):
        base = np.asarray(getattr(lim, field))
        fd = (float(T_f(lim._replace(**{field: base * (1 + step)}))) -
              float(T_f(lim._replace(**{field: base * (1 - step)})))) / (2 * step)
        ours = float(np.sum(np.asarray(getattr(grad, field)) * base))  # along the same scaling
        if field in ("sddot", "joint_v"):  # not binding on this path: T_f does not depend on them
            assert abs(fd) < 1e-6 * scale and abs(ours) < 1e-6 * scale, (field, fd, ours)
        else:
            assert abs(fd) > 1e-3 * scale, (field, fd)
            np.testing.assert_allclose(ours, fd, rtol=1e-4, err_msg=field)


def test_batch_equals_single_calls(lines):
    path = lines["L=1"]
    v, a, j = np.array([1.0, 0.6, 0.8]), np.array([2.0, 3.0, 1.5]), np.array([100.0, 20.0, 50.0])
    batch = jerk(path, limits(sdot=v, sddot=a, sdddot=j))
    assert batch.s.shape == (3, N + 1)
    for i in range(3):
        one = jerk(path, limits(sdot=v[i], sddot=a[i], sdddot=j[i]))
        np.testing.assert_allclose(float(batch.T_f[i]), float(one.T_f), rtol=1e-9)
        np.testing.assert_allclose(np.asarray(batch.s[i]), np.asarray(one.s), atol=1e-9 * float(path.s_f))
        closed = s_curve_duration(float(path.s_f), v[i], a[i], j[i])
        assert closed <= float(one.T_f) <= closed * (1 + 1 / N)


def test_bad_inputs(lines):
    path = lines["L=1"]
    lim = limits(sdot=1.0, sddot=2.0, sdddot=100.0)
    with pytest.raises(ValueError, match="n_cells \\* oversample = 3"):
        min_time_phase(path, lim, n_cells=3, oversample=1, method="jerk")
    with pytest.raises(ValueError, match="n_cells \\* oversample = 0"):
        min_time_phase(path, lim, n_cells=0, method="jerk")
    with pytest.raises(ValueError, match=f"must be an integer in \\[4, {_validation.MAX_STEPS:,}\\]"):
        min_time_phase(path, lim, n_cells=_validation.MAX_STEPS + 1, oversample=1, method="jerk")
    with pytest.raises(ValueError, match="joint torque limits need the exact method"):
        min_time_phase(path, limits(sdddot=100.0, joint_torque=np.ones(7)), joint_path=path, method="jerk",
                       dynamics=lambda q, qd, qdd: q)
    with pytest.raises(ValueError, match="boundary other than rest needs the jerk or the exact method"):
        min_time_phase(path, lim, method="gradient", boundary=(0.1, 0.0))
    with pytest.raises(ValueError, match="method='exact' takes no jerk limit"):
        min_time_phase(path, lim, method="exact")


# Moving ends (Boundary): sdot = v0, v1 and sddot = 0 at the ends. Tolerances: IPOPT on the same
# formulation within the 0.1 % above (measured 2e-8); the end speeds to 1e-9 relative (the finish
# holds the end control points at the last iterate's h: the speeds are v h_last / h).
MOVING = {"both": (0.3, 0.2), "start": (0.5, 0.0), "end": (0.0, 0.5)}


def test_rest_boundary_equals_the_default(lines):
    path = lines["L=2.142"]
    lim = limits(sdot=0.5, sddot=10.0, sdddot=100.0)
    default, rest = jerk(path, lim), jerk(path, lim, boundary=Boundary(0.0, 0.0))
    for field in ("T_f", "s", "sdot", "sddot", "sdddot"):
        np.testing.assert_array_equal(np.asarray(getattr(rest, field)), np.asarray(getattr(default, field)))
    # T_f of this problem before moving ends existed (the rest-only solver, same N): bit for bit
    assert float(default.T_f) == 4.432795123826212


@pytest.mark.parametrize("name", MOVING)
def test_moving_ends_match_ipopt(name, lines, ipopt):
    path = lines["L=2.142"]
    v0, v1 = MOVING[name]
    lim = limits(sdot=0.5, sddot=10.0, sdddot=100.0)
    out = jerk(path, lim, boundary=Boundary(v0, v1))
    reference = ipopt(path, lim, n_grid=N, sdot_start=v0, sdot_end=v1)
    assert abs(float(out.T_f) / reference - 1) < 1e-3, (float(out.T_f), reference)
    sdot, sddot = np.asarray(out.sdot), np.asarray(out.sddot)
    np.testing.assert_allclose([sdot[0], sdot[-1]], [v0, v1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([sddot[0], sddot[-1]], 0.0, atol=1e-9 * 10.0)
    np.testing.assert_allclose([float(out.s[0]), float(out.s[-1])], [0.0, float(path.s_f)], atol=1e-12)
    assert float(out.max_ratio) <= FEASIBLE
    assert float(out.T_f) < float(jerk(path, lim).T_f)  # moving ends are faster than rest


def test_gradient_in_the_end_speeds_matches_finite_differences(lines):
    path = lines["L=2.142"]
    lim = limits(sdot=0.5, sddot=10.0, sdddot=100.0)

    def T_f(v0, v1):
        return jerk(path, lim, degree=2, boundary=Boundary(v0, v1)).T_f

    grad = jax.grad(T_f, argnums=(0, 1))(0.3, 0.2)  # the envelope theorem through the end control points
    step = 1e-4
    fd = [(float(T_f(0.3 + step, 0.2)) - float(T_f(0.3 - step, 0.2))) / (2 * step),
          (float(T_f(0.3, 0.2 + step)) - float(T_f(0.3, 0.2 - step))) / (2 * step)]
    assert abs(fd[0]) > 1e-2, fd  # faster ends shorten the motion
    np.testing.assert_allclose([float(g) for g in grad], fd, rtol=1e-4)


def test_moving_ends_on_the_panda_joint_problem(insertion_model, insertion_joint_path, ipopt):
    lim = limits(**JOINT_LIMITS)
    out = jerk(insertion_model.path, lim, joint_path=insertion_joint_path, boundary=Boundary(0.05, 0.03))
    reference = ipopt(insertion_model.path, lim, joint_path=insertion_joint_path, n_grid=N, sdot_start=0.05,
                      sdot_end=0.03)
    assert abs(float(out.T_f) / reference - 1) < 1e-3, (float(out.T_f), reference)
    np.testing.assert_allclose(np.asarray(out.sdot)[[0, -1]], [0.05, 0.03], rtol=1e-9)
    np.testing.assert_allclose(np.asarray(out.sddot)[[0, -1]], 0.0, atol=1e-9 * 10.0)
    assert float(out.max_ratio) <= FEASIBLE


def test_moving_ends_with_task_norms_match_ipopt(insertion_model, ipopt):
    path, lim = insertion_model.path, limits(task_v=0.5, task_a=0.5, sdddot=50.0)
    out = jerk(path, lim, boundary=Boundary(0.2, 0.29))  # the end's task acceleration nearly binds (cap 0.3006)
    reference = ipopt(path, lim, n_grid=N, sdot_start=0.2, sdot_end=0.29)
    assert abs(float(out.T_f) / reference - 1) < 1e-3, (float(out.T_f), reference)
    np.testing.assert_allclose(np.asarray(out.sdot)[[0, -1]], [0.2, 0.29], rtol=1e-9)
    assert float(out.max_ratio) <= FEASIBLE


def test_end_speed_breaking_a_limit_with_zero_sddot(insertion_model):
    # |E y''(s_f)| v1^2 <= task_a with sddot = 0 at the end: a tighter cap than the exact method's
    # (which may take sddot != 0 there and admits sdot_end up to 0.3124)
    path, lim = insertion_model.path, limits(task_v=0.5, task_a=0.5, sdddot=50.0)
    _, _, ddy = evaluate(path, path.s_f, order=2)
    cap = np.sqrt(0.5 / np.linalg.norm(np.asarray(ddy)))
    with pytest.raises(ValueError, match=f"sdot_end=0.305 is infeasible.*largest feasible sdot_end is {cap:.6g}"):
        jerk(path, lim, boundary=Boundary(0.0, 0.305))


def test_moving_ends_approach_the_exact_method_as_the_jerk_limit_grows(lines):
    path = lines["L=2.142"]
    lim = limits(sdot=0.5, sddot=10.0)
    ends = Boundary(0.3, 0.2)
    exact = float(min_time_phase(path, lim, method="exact", boundary=ends).T_f)
    T = [float(jerk(path, lim._replace(sdddot=np.asarray(j)), n=400, boundary=ends).T_f) for j in (1e2, 1e3, 1e4)]
    assert T[0] > T[1] > T[2] > exact, (T, exact)
    assert T[2] < exact * 1.01, (T, exact)  # the grid of 400 intervals resolves a ramp of ~2 intervals


def test_infeasible_moving_ends(lines):
    path = lines["L=1"]
    lim = limits(sdot=1.0, sddot=2.0, sdddot=100.0)
    with pytest.raises(ValueError, match="boundary sdot_start=1.5 is infeasible.*largest feasible sdot_start is 1"):
        jerk(path, lim, boundary=Boundary(1.5, 0.0))
    with pytest.raises(ValueError, match="boundary sdot_end=1.2 is infeasible.*largest feasible sdot_end is 1"):
        jerk(path, lim, boundary=Boundary(0.0, 1.2))


def test_moving_ends_converge_on_fine_grids(insertion_model, ipopt):
    # docs/min-time.md's former limitation: the start broke the rows next to a moving end (its end
    # control points followed h, the shape next to them did not), and the jerk rows' weighted
    # third differences rounded at ~1e-8; at N = 1,024 the method stopped at its iteration limit
    # (the RuntimeWarning, an error here) with T_f = 1.6999 s, 3.3 % above IPOPT's 1.6450028 s
    path, lim, n = insertion_model.path, limits(sdot=0.5, sddot=2.0, sdddot=10.0), 1024
    out = jerk(path, lim, n, boundary=Boundary(0.0, 0.1))
    reference = ipopt(path, lim, n_grid=n, sdot_start=0.0, sdot_end=0.1)  # ~2 s
    assert abs(float(out.T_f) / reference - 1) < 1e-6, (float(out.T_f), reference)  # measured 1.2e-8
    np.testing.assert_allclose(np.asarray(out.sdot)[[0, -1]], [0.0, 0.1], rtol=1e-8, atol=1e-12)  # measured 2e-9
    np.testing.assert_allclose(np.asarray(out.sddot)[[0, -1]], 0.0, atol=1e-9 * 2.0)
    assert float(out.max_ratio) <= FEASIBLE
    # a batch of a rest and a moving end (one graph for both) equals the single calls
    batch = jerk(path, lim, n, boundary=Boundary(0.0, np.array([0.0, 0.1])))
    rest = jerk(path, lim, n)
    np.testing.assert_allclose(np.asarray(batch.T_f), [float(rest.T_f), float(out.T_f)], rtol=1e-9)


# End accelerations (Boundary.sddot_start / sddot_end, the jerk method only): the end control
# points c_0 = -a h^2 / 6, c_+-1 = +-h v + a h^2 / 3, quadratic in h. Tolerances: IPOPT on the
# same formulation and grid within 1e-6 relative (both solve to ~1e-10; measured ~2e-8); sdot and
# sddot at the ends to 1e-8 relative (the finish holds the end control points at the last
# iterate's h: the accelerations are a (h_last / h)^2); every limit to FEASIBLE.
ACCELERATING = {"both": (0.3, 0.2, 2.0, -3.0), "from rest": (0.0, 0.0, 1.0, -1.0), "start": (0.3, 0.0, -1.5, 0.0)}
LINE_LIMITS = {"sdot": 0.5, "sddot": 10.0, "sdddot": 100.0}


def check_ends(out, path, v0, v1, a0, a1, sddot_max):
    sdot, sddot = np.asarray(out.sdot), np.asarray(out.sddot)
    np.testing.assert_allclose([sdot[0], sdot[-1]], [v0, v1], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose([sddot[0], sddot[-1]], [a0, a1], rtol=1e-8, atol=1e-12 * sddot_max)
    np.testing.assert_allclose([float(out.s[0]), float(out.s[-1])], [0.0, float(path.s_f)], atol=1e-12)
    assert float(out.max_ratio) <= FEASIBLE


@pytest.mark.parametrize("name", ACCELERATING)
def test_end_accelerations_match_ipopt(name, lines, ipopt):
    path = lines["L=2.142"]
    v0, v1, a0, a1 = ACCELERATING[name]
    lim = limits(**LINE_LIMITS)
    out = jerk(path, lim, boundary=Boundary(v0, v1, a0, a1))
    reference = ipopt(path, lim, n_grid=N, sdot_start=v0, sdot_end=v1, sddot_start=a0, sddot_end=a1)
    assert abs(float(out.T_f) / reference - 1) < 1e-6, (float(out.T_f), reference)
    check_ends(out, path, v0, v1, a0, a1, LINE_LIMITS["sddot"])
    # the end accelerations change the optimum: not the phase with sddot = 0 at the ends
    assert abs(float(out.T_f) / float(jerk(path, lim, boundary=Boundary(v0, v1)).T_f) - 1) > 1e-4


def test_end_accelerations_on_the_insertion_path_match_ipopt(insertion_model, ipopt):
    path, lim = insertion_model.path, limits(task_v=0.5, task_a=2.0, sdddot=50.0)
    v0, v1, a0, a1 = 0.2, 0.1, 1.0, -0.5
    out = jerk(path, lim, boundary=Boundary(v0, v1, a0, a1))
    reference = ipopt(path, lim, n_grid=N, sdot_start=v0, sdot_end=v1, sddot_start=a0, sddot_end=a1)
    assert abs(float(out.T_f) / reference - 1) < 1e-6, (float(out.T_f), reference)
    check_ends(out, path, v0, v1, a0, a1, 2.0)


@pytest.mark.parametrize("name", ACCELERATING)
def test_the_start_with_end_accelerations_meets_every_row(name, lines):
    # the interior point method starts from a point that meets every row, those next to the ends
    # included (jerk._bump over a held stretch): its rows' largest value is below 0
    import jax.numpy as jnp

    from gdmp_jax.min_time import _jerk_rows as rows_
    from gdmp_jax.min_time import jerk as jerk_module

    path = lines["L=2.142"]
    v0, v1, a0, a1 = ACCELERATING[name]
    lim = limits(**LINE_LIMITS)
    active = ("sdot", "sddot", "sdddot")
    ends, accels = (jnp.asarray(v0), jnp.asarray(v1)), (jnp.asarray(a0), jnp.asarray(a1))
    problem = rows_.Problem(path=path, eta=jnp.ones(3), joint_path=None, lim=lim, ends=ends, accels=accels)
    c0, h0, _ = jerk_module._start(problem, active, N, 2 * N, moving=True)
    g, _ = rows_.rows(rows_.control_points(c0, path.s_f, h0, ends, accels), h0, problem, active, True)
    largest = max(float(np.max(x)) for x in g)
    assert largest < 0.0, largest


def test_zero_end_accelerations_are_the_solver_of_before(lines):
    path = lines["L=2.142"]
    lim = limits(**LINE_LIMITS)
    for speeds in ((0.0, 0.0), (0.3, 0.2)):
        before, zero = jerk(path, lim, boundary=Boundary(*speeds)), jerk(path, lim, boundary=Boundary(*speeds, 0.0, 0.0))
        for field in ("T_f", "s", "sdot", "sddot", "sdddot", "ratios"):
            np.testing.assert_array_equal(np.asarray(getattr(zero, field)), np.asarray(getattr(before, field)))
    assert float(jerk(path, lim, boundary=Boundary(0.0, 0.0, 0.0, 0.0)).T_f) == 4.432795123826212


def test_infeasible_end_accelerations(lines, insertion_model):
    path = lines["L=2.142"]
    lim = limits(**LINE_LIMITS)
    with pytest.raises(ValueError, match="sddot_start=12 is infeasible.*largest feasible sddot_start is 10"):
        jerk(path, lim, boundary=Boundary(0.3, 0.0, 12.0, 0.0))
    with pytest.raises(ValueError, match="sddot_end=-11 is infeasible.*smallest feasible sddot_end is -10"):
        jerk(path, lim, boundary=Boundary(0.3, 0.2, 0.0, -11.0))
    with pytest.raises(ValueError, match="sddot_start=-1 is infeasible.*backwards.*smallest feasible sddot_start is 0"):
        jerk(path, lim, boundary=Boundary(0.0, 0.2, -1.0, 0.0))
    with pytest.raises(ValueError, match="sddot_end=1 is infeasible.*backwards.*largest feasible sddot_end is 0"):
        jerk(path, lim, boundary=Boundary(0.3, 0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="sdot_end=0.6 is infeasible.*largest feasible sdot_end is 0.5"):
        jerk(path, lim, boundary=Boundary(0.3, 0.6, 1.0, 0.0))
    # the jerk's reach: the speed changes by a^2 / (2 sdddot_max) while the acceleration ramps to 0
    # (IPOPT reports (0.45, 0.4, 8, -8) infeasible; on the grid it was met only with long intervals)
    with pytest.raises(ValueError, match=f"sddot_start=8 is infeasible.*above sdot_max.*largest feasible sddot_start "
                                         f"is {np.sqrt(2 * 100.0 * 0.05):.6g}"):
        jerk(path, lim, boundary=Boundary(0.45, 0.4, 8.0, -8.0))
    with pytest.raises(ValueError, match=f"sddot_end=-8 is infeasible.*above sdot_max.*smallest feasible sddot_end "
                                         f"is {-np.sqrt(2 * 100.0 * 0.1):.6g}"):
        jerk(path, lim, boundary=Boundary(0.3, 0.4, 0.0, -8.0))
    with pytest.raises(ValueError, match=f"sddot_start=-8 is infeasible.*below 0.*smallest feasible sddot_start "
                                         f"is {-np.sqrt(2 * 100.0 * 0.1):.6g}"):
        jerk(path, lim, boundary=Boundary(0.1, 0.0, -8.0, 0.0))
    # on the curved path the task acceleration |E (y'' v^2 + y' a)| <= task_a caps a at the end:
    # the largest feasible value against the root of that quadratic, found here by bisection
    curved, task = insertion_model.path, limits(task_v=0.5, task_a=2.0, sdddot=50.0)
    _, dy, ddy = (np.asarray(x) for x in evaluate(curved, curved.s_f, order=2))
    lo, hi = 0.0, 100.0
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if np.linalg.norm(ddy * 0.1**2 + dy * mid) <= 2.0 else (lo, mid)
    with pytest.raises(ValueError, match=f"sddot_end=30 is infeasible.*largest feasible sddot_end is {lo:.6g}"):
        jerk(curved, task, boundary=Boundary(0.2, 0.1, 0.0, 30.0))
    # the other methods take no end accelerations
    with pytest.raises(ValueError, match="boundary sddot_start .*needs the jerk method"):
        min_time_phase(path, limits(sdot=0.5, sddot=10.0), method="exact", boundary=Boundary(0.3, 0.0, 1.0))
    with pytest.raises(ValueError, match="boundary sddot_end .*needs the jerk method"):
        min_time_phase(path, lim, method="gradient", boundary=Boundary(0.0, 0.0, None, -1.0))
    with pytest.raises(ValueError, match="boundary sddot_start must be finite"):
        jerk(path, lim, boundary=Boundary(0.3, 0.0, np.nan))


def test_gradient_in_the_end_accelerations_matches_finite_differences(lines):
    path = lines["L=2.142"]
    lim = limits(**LINE_LIMITS)

    def T_f(a0, a1):
        return jerk(path, lim, degree=2, boundary=Boundary(0.3, 0.2, a0, a1)).T_f

    grad = jax.grad(T_f, argnums=(0, 1))(2.0, -3.0)  # the envelope theorem through the end control points
    step = 1e-3
    fd = [(float(T_f(2.0 + step, -3.0)) - float(T_f(2.0 - step, -3.0))) / (2 * step),
          (float(T_f(2.0, -3.0 + step)) - float(T_f(2.0, -3.0 - step))) / (2 * step)]
    assert fd[0] < -1e-4 and fd[1] > 1e-4, fd  # accelerating out of the start and braking into the end help
    np.testing.assert_allclose([float(g) for g in grad], fd, rtol=1e-5)  # measured 4e-7


@settings(max_examples=15, deadline=None)
@given(n=st.integers(1, 23), seed=st.integers(0, 2**31))
def test_the_band_plus_arrow_solve_matches_a_dense_solve(n, seed):
    """:mod:`~gdmp_jax.min_time._banded` against NumPy's dense solve, on three SPD band-plus-arrow
    systems at once (``vmap``; sizes that are and are not multiples of the block). Tolerance 1e-9
    relative: the matrices' condition numbers stay below ~1e3, so the solves agree to ~1e-13."""
    from gdmp_jax.min_time import _banded

    rng = np.random.default_rng(seed)
    dense = []
    for _ in range(3):
        A = np.triu(np.tril(rng.normal(size=(n + 1, n + 1)), 3), -3)
        A[:, n] = A[n, :] = rng.normal(size=n + 1)
        dense.append(A @ A.T + (n + 1) * np.eye(n + 1))  # SPD; the product widens the band to 6 ...
    dense = np.stack(dense)
    dense[:, :n, :n] *= np.abs(np.subtract.outer(np.arange(n), np.arange(n))) <= 3  # ... cut back to 3
    dense += 4 * (n + 1) * np.eye(n + 1)  # still SPD: diagonally dominant enough after the cut
    band = np.array([[[M[i, i - d] if i >= d else 0.0 for d in range(4)] for i in range(n)] for M in dense])
    rhs = rng.normal(size=(3, n + 1))

    def solve(band_, arrow, corner, rhs_):
        return _banded.solve(_banded.factor(band_, arrow, corner), rhs_[:n], rhs_[n])

    x, last = jax.vmap(solve)(band, dense[:, :n, n], dense[:, n, n], rhs)
    want = np.linalg.solve(dense, rhs[..., None])[..., 0]
    np.testing.assert_allclose(np.concatenate([np.asarray(x), np.asarray(last)[:, None]], 1), want, rtol=1e-9,
                               atol=1e-12)
