"""Canaries for the known traps of facts.md §7."""

import importlib.metadata
import os

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _xla_flags


def test_jax_version_is_not_the_miscompiling_one():
    assert jax.__version__ != "0.10.2"


def test_large_vmapped_matvec_reduction_is_correct():
    # jax 0.10.2 returns wrong values here at batch >= 16,385 (float64), jax-ml/jax#39103.
    rng = np.random.default_rng(0)
    a = rng.normal(size=(20_000, 7, 7))
    x = rng.normal(size=(20_000, 7))
    got = jax.jit(jax.vmap(lambda m, v: jnp.sum(m @ v)))(a, x)
    np.testing.assert_allclose(got, np.einsum("bij,bj->b", a, x), rtol=1e-10, atol=1e-10)


def test_fusion_flag_set_only_for_old_jaxlib():
    assert _xla_flags.needs_fusion_flag((0, 10))
    assert not _xla_flags.needs_fusion_flag((0, 11))
    major, minor = (int(v) for v in importlib.metadata.version("jaxlib").split(".")[:2])
    flags = os.environ.get("XLA_FLAGS", "")
    if (major, minor) < (0, 11):
        assert "xla_cpu_use_fusion_emitters" in flags
    else:
        assert _xla_flags.FUSION_FLAG not in flags
