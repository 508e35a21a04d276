"""Sharded batches equal unsharded ones (4 host devices, odd batch sizes), in a subprocess
because the device count must be fixed before jax is imported."""

import json
import os
import subprocess
import sys

import numpy as np

import gdmp_jax  # noqa: F401
from gdmp_jax.sharding import shard_batch

SCRIPT = r"""
import json
import gdmp_jax, jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from gdmp_jax.demos import make_demo
from gdmp_jax.primitives.gdmp import rollout
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.phase import Phase
from gdmp_jax.sharding import shard_batch

assert len(jax.devices()) == 4
demo = make_demo("curve")
path = fit_model(demo.t, demo.y, 0.006).path
t = jnp.arange(0.0, 0.5, 1e-3)
out = {}
for batch in (1, 7, 13):
    goals = path.goal + jnp.linspace(-0.05, 0.05, batch)[:, None]
    speed = jnp.linspace(0.5, 1.5, batch)
    phase = Phase(jnp.broadcast_to(t, (batch, t.size)), speed[:, None] * t * 0.5, jnp.broadcast_to(speed[:, None] * 0.5, (batch, t.size)), jnp.zeros((batch, t.size)))
    fn = jax.vmap(lambda g, p: rollout(path, p, path.start, g).y[-1])
    sharded = shard_batch(fn, goals, phase)
    plain = jax.jit(fn)(goals, phase)
    out[batch] = [np.asarray(sharded).tolist(), np.asarray(plain).tolist(), len(sharded.sharding.device_set)]
print("RESULT" + json.dumps(out))
"""


def test_sharded_equals_unsharded_on_four_host_devices():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.split("RESULT", 1)[1])
    for batch, (sharded, plain, n_devices) in result.items():
        assert np.shape(sharded) == (int(batch), 3)
        np.testing.assert_allclose(sharded, plain, rtol=0, atol=1e-12)
        assert n_devices == 4


def test_shard_batch_rejects_mismatched_batches():
    import pytest

    with pytest.raises(ValueError, match="leading batch size"):
        shard_batch(lambda a, b: a, np.zeros((3, 2)), np.zeros((4, 2)))


TUNING_SCRIPT = r"""
import json
import gdmp_jax, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from gdmp_jax.demos import make_demo
from gdmp_jax.loop import LoopConfig, loop_params
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.sweep import sweep_loops
from gdmp_jax.tuning import admittance_objective

demo = make_demo("insertion")
path = fit_model(demo.t, demo.y, 0.006).path
batch = loop_params(path, k_h=jnp.array([300.0, 800.0, 2000.0]), b_h=jnp.array([10.0, 20.0, 30.0]),
                    t0=jnp.array([0.0, 0.01, 0.02]), speed=0.15, s_stop=0.4, seed=jnp.arange(3))
objective = admittance_objective(path, batch, LoopConfig(duration=1.0, window=0.25))
value, grad = jax.jit(jax.value_and_grad(objective))(jnp.log(jnp.array([2.0, 17.0])))
sweep = sweep_loops(path, {"m": [0.5, 2.0, 3.0], "b": [5.0, 17.0, 30.0]}, LoopConfig(duration=1.0),
                    fixed=dict(t0=0.01, speed=0.15), progress=False)
print("RESULT" + json.dumps({"devices": len(jax.devices()), "value": float(value), "grad": [float(g) for g in grad],
                             "sdot_rmsd": sweep["sdot_rmsd"].tolist()}))
"""


def _run(script, devices):
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={devices}").strip()
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.split("RESULT", 1)[1])


def test_tuning_batches_and_sweeps_are_sharded_transparently():
    one, four = _run(TUNING_SCRIPT, 1), _run(TUNING_SCRIPT, 4)
    assert one["devices"] == 1 and four["devices"] == 4
    np.testing.assert_allclose(four["value"], one["value"], rtol=1e-10)
    np.testing.assert_allclose(four["grad"], one["grad"], rtol=1e-8)
    np.testing.assert_allclose(four["sdot_rmsd"], one["sdot_rmsd"], rtol=1e-10)
