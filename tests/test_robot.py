"""The contract every registered robot keeps (:mod:`gdmp_jax.robot`): the protocol, the registry,
at rest at the loop's start, following a constant command, and what it reads from LoopParams."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax import robot as robots
from gdmp_jax._options import Option
from gdmp_jax.path import fit_path
from gdmp_jax.sampling import spatial_sampling

DT = 1e-3
STEPS = 600  # 0.6 s
OFFSET = jnp.array([0.01, -0.01, 0.01])  # the constant command, 17 mm from the start


class _Only:
    """A LoopParams stand-in holding only the entries a robot declares in ``reads`` (zeros):
    reading anything else raises AttributeError."""

    def __init__(self, reads, prefix=""):
        self._reads, self._prefix = tuple(reads), prefix

    def __getattr__(self, name):
        key = self._prefix + name
        if key in self._reads or self._prefix.rstrip(".") in self._reads:
            return jnp.zeros(())
        if any(r.startswith(key + ".") for r in self._reads):
            return _Only(self._reads, key + ".")
        raise AttributeError(f"the robot reads LoopParams.{key}, not declared in its reads {self._reads}")


@pytest.fixture(scope="module")
def path():
    """A short curved task in the Panda's workspace: 5 cm along x, 3 cm down."""
    t = np.linspace(0.0, 1.0, 400)
    u = 3 * t**2 - 2 * t**3
    y = np.stack([0.45 + 0.05 * u, 0.02 * np.sin(np.pi * u), 0.35 - 0.03 * u], axis=1)
    return fit_path(spatial_sampling(jnp.asarray(t), jnp.asarray(y), 0.004), 10)


def _defaults(name):
    return {option.dest: option.default for option in robots.get(name).options}


@pytest.fixture(scope="module")
def built(path):
    """One robot of each registered name with its default options (one Panda build: MJX on the
    CPU compiles slowly)."""
    return {name: robots.build(name, path, dt=DT, **_defaults(name)) for name in robots.NAMES}


def test_the_registry_lists_specs_with_options():
    assert robots.NAMES == tuple(robots.REGISTRY) and {"ideal", "panda", "panda-position"} <= set(robots.NAMES)
    for name, spec in robots.REGISTRY.items():
        assert isinstance(spec, robots.RobotSpec) and spec.name == name and robots.get(name) is spec
        assert spec.summary and "\n" not in spec.summary
        for option in spec.options:
            assert isinstance(option, Option) and option.flag.startswith("--") and option.dest.isidentifier()
    flags = {o.flag: o for o in robots.get("panda").options}
    assert flags["--mjx-impl"].dest == "impl" and flags["--mjx-impl"].choices == ("jax", "warp")
    assert flags["--joint-limits"].dest == "joint_limits" and flags["--joint-limits"].type is None
    assert robots.get("panda-position").options == robots.get("panda").options  # the same flags on both arms


def test_an_unknown_robot_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown robot 'nope'.*ideal, panda"):
        robots.get("nope")
    with pytest.raises(ValueError, match="ideal, panda"):
        robots.build("nope", None, dt=DT)


@pytest.mark.parametrize("name", robots.NAMES)
def test_every_robot_keeps_the_protocol(built, name):
    robot = built[name]
    assert isinstance(robot, robots.Robot) and robot.name == name
    assert isinstance(robot.differentiable, bool)
    assert isinstance(robot.reads, tuple) and all(isinstance(r, str) for r in robot.reads)
    wrapped = robots.CommandPath(robot, dt=DT)
    assert isinstance(wrapped, robots.Robot) and wrapped.name == name
    assert wrapped.differentiable == robot.differentiable
    assert set(wrapped.reads) == {"robot.t0", "robot.tau", *robot.reads}


@pytest.mark.parametrize("name", robots.NAMES)
def test_every_robot_rests_at_the_start_and_follows_a_constant_command(path, built, name):
    """From rest at the start, zero force, a constant command 17 mm away: at rest the hand is at
    the start (1e-5 m: the IK's tolerance), and after 0.6 s it is within 2 mm of the command and
    slower than 5 mm/s (the position Panda, measured: 0.9 mm and 1.5 mm/s, its position actuators
    settling; the torque Panda, stiffer, settles sooner; the ideal robot: exact). It reads only its declared ``reads`` of LoopParams."""
    robot, params = built[name], _Only(built[name].reads)
    y0, zero = path.start, jnp.zeros(3)
    target = y0 + OFFSET

    def run(state):
        state = jax.lax.fori_loop(0, STEPS, lambda _, s: robot.step(s, params, target, zero, zero), state)
        return robot.output(state, params)

    state = robot.init(y0, params)
    y_m, ydot_m = robot.output(state, params)
    np.testing.assert_allclose(y_m, y0, atol=1e-5)
    np.testing.assert_allclose(ydot_m, zero, atol=1e-9)
    y_m, ydot_m = jax.jit(run)(state)
    assert float(jnp.linalg.norm(y_m - target)) < 2e-3
    assert float(jnp.linalg.norm(ydot_m)) < 5e-3


def test_the_ideal_robot_is_differentiable_as_it_says(built):
    """``jax.grad`` through a few steps of the ideal robot (behind the command path): the hand
    is the command, so d sum(y_m) / d y = (1, 1, 1)."""
    robot = robots.CommandPath(built["ideal"], dt=DT)
    params = _Only(robot.reads)
    assert robot.differentiable

    def hand(y):
        state = robot.init(jnp.zeros(3), params)
        for _ in range(3):
            state = robot.step(state, params, y, jnp.zeros(3), jnp.zeros(3))
        return jnp.sum(robot.output(state, params)[0])

    np.testing.assert_allclose(jax.grad(hand)(jnp.array([0.1, 0.2, 0.3])), np.ones(3))


@pytest.mark.parametrize("arm", ["panda", "panda-position"])
@pytest.mark.parametrize("impl, joint_limits, expected", [("jax", False, True), ("jax", True, False), ("warp", False, False)])
def test_the_panda_is_differentiable_only_on_jax_in_free_space(arm, impl, joint_limits, expected):
    pytest.importorskip("mujoco")
    if impl == "warp":
        pytest.importorskip("warp", reason="impl='warp' needs warp-lang")
    from gdmp_jax.robot.panda import HOME, PandaRobot
    from gdmp_jax.robot.panda_torque import PandaTorqueRobot

    cls = {"panda": PandaTorqueRobot, "panda-position": PandaRobot}[arm]
    assert cls(DT, HOME, impl=impl, joint_limits=joint_limits).differentiable is expected
