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
from gdmp_jax.demos import make_demo
from gdmp_jax.dmp import rollout
from gdmp_jax.io import fit_model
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
