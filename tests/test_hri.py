import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax.loop import LoopConfig, loop_params, simulate
from gdmp_jax.stability import margins

N_RANDOM = 48


@pytest.fixture(scope="module")
def path(insertion_model):
    return insertion_model.path


def random_params(path, rng, n, t0=0.0):
    return loop_params(
        path,
        m=rng.uniform(0.2, 4, n),
        b=rng.uniform(1.7, 34, n),
        t0=t0,
        k_h=rng.uniform(100, 800, n),
        b_h=rng.uniform(5, 30, n),
        speed=rng.uniform(0.05, 0.3, n),
        s_stop=rng.uniform(0.2, 0.63, n),
        tremor=rng.uniform(0, 2, n),
        seed=np.arange(n),
    )


def run(path, params, config):
    return jax.jit(jax.vmap(lambda p: simulate(path, p, config)))(params)


def test_ideal_robot_is_passive_up_to_integration_error(path):
    """S(t) - S(0) <= int P_T (eq. 29) on random humans, admittances and tasks.

    The residual is an integration error: it must be tiny against the energy the human puts
    in, and shrink when dt is halved (semi-implicit Euler).
    """
    params = random_params(path, np.random.default_rng(0), N_RANDOM)
    residuals = []
    for dt in (1e-3, 5e-4):
        out = run(path, params, LoopConfig(duration=4.0, dt=dt, record=True))
        traj = out.trajectory
        velocity = jnp.gradient(traj.y_m, dt, axis=1)
        energy = jnp.sum(jnp.abs(jnp.einsum("bti,bti->bt", velocity, traj.force)), axis=1) * dt
        assert bool(jnp.all(out.finite))
        assert float(jnp.max(out.passivity_residual / energy)) < 1e-3
        residuals.append(float(jnp.max(out.passivity_residual)))
    assert residuals[1] < 0.6 * residuals[0]


def test_delay_can_break_passivity(path):
    params = loop_params(path, m=0.2, b=1.7, t0=0.02, k_h=500.0, b_h=10.0, speed=0.15, s_stop=0.3)
    out = simulate(path, params, LoopConfig(duration=6.0))
    assert float(out.passivity_residual) > 1.0  # J/kg: the delay injects energy


def test_stop_at_point_and_completion(path):
    stop = 0.5 * float(path.s_f)
    params = loop_params(path, m=2.0, b=17.0, k_h=300.0, b_h=10.0, speed=jnp.array([0.15, 0.3]), s_stop=jnp.array([stop, 10.0]))
    out = run(path, params, LoopConfig(duration=6.0))
    np.testing.assert_allclose(out.s_final[0], stop, atol=1e-3)
    np.testing.assert_allclose(out.s_final[1], path.s_f, atol=1e-9)  # the end stops the phase
    assert float(out.completion_time[0]) == 6.0 and float(out.completion_time[1]) < 4.0
    assert bool(jnp.all(out.cos_theta_rms > 0.5)) and bool(jnp.all(out.cos_theta_rms <= 1.0))


def test_phase_margin_predicts_time_domain_oscillation(path):
    """Delayed robot, human stopping at a point: PM < -2 deg oscillates, PM > 10 deg settles.

    Within a couple of degrees of 0 the real loop (TS compliance, path curvature, end stops)
    differs from the linear model of eq. (41): loops at PM = -0.2 and -1.2 deg were seen to settle.
    """
    rng = np.random.default_rng(3)
    m = np.exp(rng.uniform(np.log(0.2), np.log(4.0), 400))
    b = np.exp(rng.uniform(np.log(1.7), np.log(34.0), 400))
    t0, k_h, b_h = 0.02, 500.0, 10.0
    pm = np.asarray(margins(m, b, t0, k_h, b_h).phase_margin)
    pick = np.concatenate([np.flatnonzero(pm < -2)[:8], np.flatnonzero(pm > 10)[:24]])
    assert len(pick) >= 30
    params = loop_params(path, m=m[pick], b=b[pick], t0=t0, k_h=k_h, b_h=b_h, speed=0.15, s_stop=0.3)
    out = run(path, params, LoopConfig(duration=8.0))
    ratio = np.asarray(out.sdot_tail_rms / out.sdot_peak)
    unstable = pm[pick] < 0
    assert np.all(ratio[unstable] > 0.05), ratio[unstable]  # the oscillation grows or persists
    assert np.all(ratio[~unstable] < 1e-3), ratio[~unstable]  # the loop settles


def test_extreme_valid_parameters_never_nan(path):
    params = loop_params(
        path,
        m=jnp.array([1e-3, 1e3, 0.2, 4.0]),
        b=jnp.array([1e-3, 1e3, 1e3, 1e-3]),
        t0=jnp.array([0.0, 0.05, 0.05, 0.0]),
        tau=jnp.array([0.0, 0.0, 0.05, 0.001]),
        k_h=jnp.array([0.0, 4000.0, 4000.0, 0.0]),
        b_h=jnp.array([0.0, 30.0, 0.0, 30.0]),
        speed=0.3,
        tremor=5.0,
    )
    out = run(path, params, LoopConfig(duration=2.0))
    for leaf in jax.tree.leaves(out._replace(trajectory=None)):
        assert not bool(jnp.any(jnp.isnan(leaf)))


@pytest.mark.parametrize(
    "kwargs, config, match",
    [
        (dict(m=0.0), LoopConfig(), "m must be > 0"),
        (dict(b=-1.0), LoopConfig(), "b must be > 0"),
        (dict(t0=-0.01), LoopConfig(), "t0 must be >= 0"),
        (dict(k_h=-5.0), LoopConfig(), "k_h must be >= 0"),
        (dict(t0=0.01), LoopConfig(dt=0.02), "too coarse"),
        (dict(t0=0.1), LoopConfig(), "exceeds max_delay"),
        (dict(), LoopConfig(window=20.0), "window"),
    ],
)
def test_bad_input(path, kwargs, config, match):
    with pytest.raises(ValueError, match=match):
        simulate(path, loop_params(path, **kwargs), config)


def test_wander_is_bounded_by_its_amplitude_and_its_rate_is_its_derivative(insertion_model):
    from gdmp_jax.loop import wander_phases, wander_wave

    params = loop_params(insertion_model.path, wander=0.01, seed=3)
    phases = wander_phases(params.human, jnp.float64)
    t = jnp.arange(0.0, 10.0, 1e-3)
    drift, rate = (0.01 * v for v in jax.vmap(lambda tk: wander_wave(phases, tk))(t))
    # two unit-peak sinusoids averaged per axis: |drift| <= wander, and it comes near it
    assert np.max(np.abs(drift)) <= 0.01 + 1e-12 and np.max(np.abs(drift)) > 0.006
    np.testing.assert_allclose(np.gradient(np.asarray(drift), 1e-3, axis=0)[1:-1], rate[1:-1], atol=1e-7)
    # and it moves the hand of a gravity-compensation-like loop off the path
    run = jax.vmap(lambda p: simulate(insertion_model.path, p, LoopConfig(duration=3.0)))
    out = run(loop_params(insertion_model.path, k_h=300.0, b_h=10.0, speed=0.1, wander=np.array([0.0, 0.01])))
    assert float(out.effort[1]) > float(out.effort[0])


def test_a_zipped_human_axis_equals_one_sweep_per_human(insertion_model, tmp_path):
    from gdmp_jax.sweep import sweep_loops, write_csv

    path, humans = insertion_model.path, [(300.0, 10.0), (2000.0, 30.0)]
    grid, config, fixed = {"m": [0.5, 2.0], "b": [5.0, 17.0]}, LoopConfig(duration=1.0), dict(speed=0.1, tremor=0.5)
    together = sweep_loops(path, {**grid, "k_h,b_h": humans}, config, fixed=fixed, chunk=3, progress=False)
    for k, (k_h, b_h) in enumerate(humans):
        alone = sweep_loops(path, grid, config, fixed={**fixed, "k_h": k_h, "b_h": b_h}, progress=False)
        for metric in ("cos_theta_rms", "effort", "sdot_rmsd", "passivity_residual"):
            np.testing.assert_allclose(together[metric][..., k], alone[metric], rtol=1e-12, atol=1e-15)
    write_csv(tmp_path / "s.csv", together)
    header = (tmp_path / "s.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["m", "b", "k_h", "b_h"]
    rows = np.loadtxt(tmp_path / "s.csv", delimiter=",", skiprows=1)
    assert rows.shape[0] == 8 and set(map(tuple, rows[:, 2:4])) == set(humans)
    with pytest.raises(ValueError, match="2-value rows"):
        sweep_loops(path, {"k_h,b_h": [1.0, 2.0, 3.0]}, config)
