"""The package layout of the closed loop (gdmp_jax.loop): the old import paths, the engine registry."""

import warnings

import numpy as np
import pytest

import gdmp_jax.loop as loop
from gdmp_jax.loop import LoopConfig, choose, get_engine
from gdmp_jax.loop.vector import Vec3, all_finite, norm, where
from gdmp_jax.robot.tracking import IdealRobot


@pytest.mark.parametrize("old, name, new", [
    ("gdmp_jax.hri", "simulate", loop.simulate),
    ("gdmp_jax.hri", "LoopParams", loop.LoopParams),
    ("gdmp_jax.hri", "Guide", loop.Guide),
    ("gdmp_jax.hri", "_Sums", loop.Sums),
    ("gdmp_jax.hri", "_wander_phases", loop.wander_phases),
    ("gdmp_jax.fused_loop", "simulate_fused", loop.simulate_fused),
    ("gdmp_jax.fused_loop", "_run", loop.fused._run),
])
def test_the_old_paths_warn_and_give_the_moved_objects(old, name, new):
    import importlib

    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"{name} moved to gdmp_jax"):
        assert getattr(module, name) is new
    with pytest.raises(AttributeError):
        module.no_such_name  # noqa: B018


def test_the_engine_registry_chooses_and_refuses():
    assert loop.NAMES == ("fused", "scan")
    config = LoopConfig()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        auto = choose("auto", None, None, config)
    assert auto.name == ("fused" if loop.fused_available() else "scan")
    assert choose("auto", object(), None, config).name == "scan"
    assert choose("auto", None, lambda p: None, config).name == "scan"
    assert choose("auto", None, None, config._replace(record=True)).name == "scan"
    assert choose("fused", IdealRobot(), None, config).name == "fused"  # the ideal robot by name
    assert get_engine("scan").gradient and not get_engine("fused").gradient
    for request, match in ((dict(robot=object()), "ideal robot"), (dict(guide=lambda p: None), "own guide"),
                           (dict(config=config._replace(record=True)), "no trajectories"),
                           (dict(gradient=True), "no reverse mode")):
        with pytest.raises(ValueError, match=match):
            choose("fused", **request)
    with pytest.raises(ValueError, match="engine must be"):
        choose("warp")
    with pytest.raises(ValueError, match="unknown engine"):
        get_engine("warp")


def test_vec3_is_the_arithmetic_of_3_vectors():
    rng = np.random.default_rng(0)
    u, v, s = rng.normal(size=(3, 5)), rng.normal(size=(3, 5)), rng.normal(size=5)
    a, b = Vec3(*u), Vec3(*v)
    np.testing.assert_allclose(np.stack(list(s * (a - b) / 2.0 + 1.0 * b)), s * (u - v) / 2.0 + v, rtol=1e-15)
    np.testing.assert_allclose(a @ b, np.sum(u * v, 0), rtol=1e-14)
    np.testing.assert_allclose(norm(a), np.linalg.norm(u, axis=0), rtol=1e-14)
    np.testing.assert_array_equal(np.stack(list(where(s > 0, a, 0.0))), np.where(s > 0, u, 0.0))
    assert bool(np.all(all_finite(a))) and not bool(np.all(all_finite(a / 0.0 * 0.0)))


def test_sweep_chunks_the_ideal_robot_like_no_robot_on_an_accelerator(monkeypatch):
    """On an accelerator a grid of ideal-robot loops runs in one call whether the robot is given as
    None or as the registry's ``IdealRobot()`` (what ``gdmp sweep --robot ideal`` passes); a robot
    model (its state not estimated) is chunked by 4,096."""
    import gdmp_jax.sweep as sweep

    class Accelerator:
        platform = "gpu"

        def memory_stats(self):
            return {"bytes_limit": 2**34}

    monkeypatch.setattr(sweep.jax, "devices", lambda: [Accelerator()])
    monkeypatch.setattr(sweep.jax, "local_devices", lambda: [Accelerator()])
    model = type("Model", (), {"name": "panda"})()
    config = LoopConfig()
    assert sweep._chunk_size(38_400, config, None) == 38_400
    assert sweep._chunk_size(38_400, config, IdealRobot()) == 38_400
    assert sweep._chunk_size(38_400, config, model) == 4096
