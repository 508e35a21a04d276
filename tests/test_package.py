"""The package's namespace: its names imported on first use, so that ``import gdmp_jax`` (and the
``gdmp`` command's start) imports no JAX."""

import importlib
import subprocess
import sys

import gdmp_jax


def test_importing_the_package_and_the_command_line_imports_no_jax():
    code = ("import sys, gdmp_jax, gdmp_jax.cli, gdmp_jax.cli._figures, gdmp_jax.plots; "
            "print(sorted(m for m in sys.modules if m == 'jax' or m.startswith(('jax.', 'jaxlib._'))))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.strip() == "[]"


def test_every_name_of_all_is_the_object_of_its_module():
    for name in gdmp_jax.__all__:
        module = importlib.import_module(f"gdmp_jax.{gdmp_jax._EXPORTS[name]}")
        assert getattr(gdmp_jax, name) is getattr(module, name)
    assert set(gdmp_jax.__all__) <= set(dir(gdmp_jax))


def test_a_submodule_that_shares_an_exported_name_leaves_the_name_as_exported():
    import gdmp_jax.reference  # noqa: F401
    import gdmp_jax.scaling  # noqa: F401
    from gdmp_jax.primitives.gdmp import reference

    assert gdmp_jax.scaling is sys.modules["gdmp_jax.scaling"].scaling and gdmp_jax.reference is reference
    assert gdmp_jax.loop is sys.modules["gdmp_jax.loop"]  # a submodule not exported: the module


def test_an_unknown_name_is_an_attribute_error():
    import pytest

    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        gdmp_jax.no_such_name  # noqa: B018
