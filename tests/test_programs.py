"""Stored programs (``gdmp_jax.programs``): a program compiled in one process is loaded in the
next without tracing, gives the same values bit for bit, and is found only by everything its
trace depends on; anything that cannot be keyed takes the plain ``jax.jit``."""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax import programs


@pytest.fixture
def folder(tmp_path):
    programs.use_directory(str(tmp_path / "programs"))
    programs._PROGRAMS.clear()
    yield tmp_path / "programs"
    programs.use_directory(None)
    programs._PROGRAMS.clear()


def _counted(scale: float = 2.0):
    """A jitted function that counts its traces, and the count."""
    traces = []

    def f(x, y, n: int = 3):
        traces.append(1)
        return {"sum": jnp.sum(x * scale) + y, "power": x**n}

    return programs.jit(f, static_argnames="n"), traces


def test_a_new_process_loads_the_stored_program_without_tracing(folder):
    x, y = np.linspace(0.0, 1.0, 5), np.float64(0.5)
    first, traces = _counted()
    expected = first(x, y, n=2)
    assert len(traces) == 1 and len(list(folder.glob("*.program"))) == 1
    programs._PROGRAMS.clear()  # what a new process starts with
    again, traces_again = _counted()
    out = again(x, y, n=2)
    assert traces_again == []  # loaded, not traced
    for k in expected:
        np.testing.assert_array_equal(np.asarray(out[k]), np.asarray(expected[k]))
    plain = jax.jit(_counted()[0]._fun, static_argnames="n")(x, y, n=2)
    np.testing.assert_array_equal(np.asarray(out["power"]), np.asarray(plain["power"]))


def test_a_program_with_a_host_callback_runs_but_is_not_stored(folder):
    """A host callback's function lives in the process that traced it: such a program takes the
    plain ``jax.jit``; one with LAPACK's kernels (a custom call with a compatibility guarantee)
    is stored."""
    x = np.linspace(0.0, 1.0, 5)
    called = programs.jit(lambda v: 2 * jax.pure_callback(np.sin, jax.ShapeDtypeStruct(v.shape, v.dtype), v))
    np.testing.assert_allclose(np.asarray(called(x)), 2 * np.sin(x), rtol=1e-15)
    assert list(folder.glob("*.program")) == []
    targets = programs._custom_calls(jax.jit(called._fun).lower(x).as_text())
    assert targets and not targets & programs._stable_targets()  # refused before it is compiled
    lapack = programs._custom_calls(jax.jit(jnp.linalg.solve).lower(np.eye(3), x[:3]).as_text())
    assert any(t.startswith("lapack_") for t in lapack) and lapack <= programs._stable_targets()
    solved = programs.jit(jnp.linalg.solve)(np.eye(3) + np.diag(x[:3]), x[:3])
    np.testing.assert_allclose(np.asarray(solved), x[:3] / (1 + x[:3]), rtol=1e-15)
    assert len(list(folder.glob("*.program"))) == 1


@pytest.mark.parametrize("change", ["static", "shape", "dtype", "constant"])
def test_whatever_changes_the_trace_changes_the_key(folder, change):
    x, y = np.linspace(0.0, 1.0, 5), np.float64(0.5)
    f, _ = _counted()
    f(x, y)
    programs._PROGRAMS.clear()
    args = {"static": ((x, y), {"n": 4}), "shape": ((np.ones(6), y), {}), "dtype": ((x.astype(np.float32), y), {}),
            "constant": ((x, y), {})}[change]
    g, traces = _counted(scale=3.0 if change == "constant" else 2.0)
    out = g(*args[0], **args[1])
    assert traces == [1] and len(list(folder.glob("*.program"))) == 2  # a second program, traced anew
    expected = jax.jit(g._fun, static_argnames="n")(*args[0], **args[1])
    np.testing.assert_allclose(np.asarray(out["sum"]), np.asarray(expected["sum"]), rtol=0, atol=0)


def test_calls_under_a_trace_and_unkeyable_values_take_the_plain_jit(folder):
    f, traces = _counted()
    x = jnp.linspace(0.0, 1.0, 4)
    batched = jax.vmap(lambda v: f(v, 1.0)["sum"])(jnp.stack([x, 2 * x]))
    np.testing.assert_allclose(np.asarray(batched), [2 * 2.0 + 1.0, 2 * 4.0 + 1.0])
    assert not folder.exists()  # a tracer is no key

    class Opaque:  # known by its address only
        __slots__ = ()

    handle = Opaque()
    g = programs.jit(lambda v: v + 1.0, constants=handle)
    np.testing.assert_array_equal(np.asarray(g(x)), np.asarray(x) + 1.0)
    assert not folder.exists()
    with pytest.raises(programs.Uncacheable):
        programs.describe(handle)


def test_a_damaged_file_is_exported_again(folder):
    f, _ = _counted()
    x = np.arange(3.0)
    expected = np.asarray(f(x, 1.0)["power"])
    (stored,) = folder.glob("*.program")
    stored.write_bytes(b"not a program")
    programs._PROGRAMS.clear()
    g, traces = _counted()
    np.testing.assert_array_equal(np.asarray(g(x, 1.0)["power"]), expected)
    assert traces == [1] and stored.read_bytes() != b"not a program"


_TRACES: list = []  # a global, not a closure cell: the functions' description stays fixed


def body(scale, x):
    _TRACES.append(1)
    return x * scale


def test_functions_built_anew_per_call_compile_once_in_a_process():
    """Without a folder, a program rebuilt for every call (a rollout's partial of its primitive and
    law) traces once for every call that describes it alike, and anew for other constants."""
    programs.use_directory(None)
    traces = _TRACES
    traces.clear()
    x = np.arange(3.0)
    outs = [programs.jit(functools.partial(body, np.array(2.0)))(x) for _ in range(3)]
    assert len(traces) == 1 and all(np.array_equal(np.asarray(o), 2 * x) for o in outs)
    np.testing.assert_array_equal(np.asarray(programs.jit(functools.partial(body, np.array(3.0)))(x)), 3 * x)
    assert len(traces) == 2


def test_describe_renders_values_not_identities():
    a, b = np.arange(4.0), np.arange(4.0)
    assert programs.describe({"x": a, "f": np.sin}) == programs.describe({"x": b, "f": np.sin})
    assert programs.describe(a) != programs.describe(a + 1e-12)
    make = lambda k: (lambda v: v * k)  # noqa: E731
    assert programs.describe(make(2.0)) == programs.describe(make(2.0)) != programs.describe(make(3.0))
    plus, times = (lambda v: v + 1.0), (lambda v: v * 2.0)  # one qualified name, two bodies
    assert programs.describe(plus) != programs.describe(times)
    assert programs.describe(lambda v: v + 1.0) != programs.describe(lambda v: v + 2.0)


def test_a_vmapped_function_is_stored_and_keyed_by_what_it_maps(folder):
    """``programs.jit(jax.vmap(f))`` (the closed-loop sweep's program) is stored: the function
    jax.vmap returns closes over a sentinel ``object()``, described by its type; two mapped bodies
    give two keys. (Unkeyable, every sweep traced its loop anew: 0.57 s of a second gdmp sweep.)"""
    make = lambda k: jax.vmap(lambda v: v * k)
    assert programs.describe(make(2.0)) == programs.describe(make(2.0)) != programs.describe(make(3.0))
    x = np.arange(6.0).reshape(3, 2)
    np.testing.assert_array_equal(np.asarray(programs.jit(make(2.0))(x)), 2 * x)
    np.testing.assert_array_equal(np.asarray(programs.jit(make(3.0))(x)), 3 * x)
    assert len(list(folder.glob("*.program"))) == 2


def test_numpy_and_computed_arguments_share_one_compilation(folder, monkeypatch):
    """A stored program called with NumPy arrays, computed arrays and mixes of both (JAX arrays
    committed to the device or not) compiles once: JAX keys its compilations on that difference too, so a rollout toward
    a goal given as a NumPy array compiled a second time (0.4 s in ``gdmp demo``)."""
    from jax._src import compiler

    compiled = []
    original = compiler.compile_or_get_cached
    monkeypatch.setattr(compiler, "compile_or_get_cached", lambda *a, **k: (compiled.append(1), original(*a, **k))[1])
    f = programs.jit(lambda x, goal: x * goal)
    device = jax.local_devices()[0]
    x, goal = np.arange(3.0), np.full(3, 2.0)
    first = np.asarray(f(x, goal))  # both NumPy
    count = len(compiled)
    committed = jax.device_put(x + 1.0, device)  # as the outputs of stored programs are
    mixed = np.asarray(f(committed, goal))
    both = np.asarray(f(committed, jax.device_put(goal, device)))
    assert len(compiled) == count  # neither call compiled the stored program again
    np.testing.assert_array_equal(first, 2 * x)
    np.testing.assert_array_equal(mixed, 2 * (x + 1))
    np.testing.assert_array_equal(both, 2 * (x + 1))


def test_the_library_stores_nothing_until_an_entry_point_names_a_folder(tmp_path):
    """Off by default: a library call writes no program, in a fresh interpreter."""
    script = textwrap.dedent(f"""
        import os, numpy as np
        os.chdir({str(tmp_path)!r})
        from gdmp_jax import programs
        from gdmp_jax.sampling import spatial_sampling
        t = np.linspace(0, 1, 200); y = np.stack([t, t**2, 0 * t], axis=1)
        spatial_sampling(t, y, 0.05)
        assert programs.directory() is None
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert not any(name.endswith(".program") for _, _, files in os.walk(tmp_path) for name in files)


#: Stores (or loads) a program that calls LAPACK (a linear solve) and prints its value, its traces
#: and whether ``scipy.linalg``'s package was imported; ``argv[2]``: ``alone`` (as ``gdmp`` runs),
#: ``imported`` (the package imported before) or ``missing`` (SciPy's modules not found alone).
_LAPACK = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    from gdmp_jax import programs
    if sys.argv[2] == "imported":
        import scipy.linalg
    if sys.argv[2] == "missing":
        from gdmp_jax import _lapack_routines
        _lapack_routines.ROUTINES = ("scipy.linalg.cython_blas", "scipy.linalg.no_such_module")
    programs.use_directory(sys.argv[1])
    traces = []
    def solve(a, b):
        traces.append(1)
        return jnp.linalg.solve(a, b)
    a = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
    x = programs.jit(solve)(a, np.array([1.0, 2.0, 3.0]))
    package = "scipy.linalg" in sys.modules
    seeded = [name for name in ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack") if name in sys.modules]
    import scipy.linalg, scipy.linalg.cython_lapack  # as a later import would: the package whole
    later = scipy.linalg.solve(a, [1.0, 2.0, 3.0]).tolist() + [len(scipy.linalg.cython_lapack.__pyx_capi__) > 0]
    print(json.dumps({"x": np.asarray(x).tolist(), "traces": len(traces), "package": package,
                      "seeded": seeded, "later": later}))
""")


@pytest.mark.parametrize("mode", ["alone", "imported", "missing"])
def test_a_loaded_program_that_calls_lapack_runs_in_a_new_process(tmp_path, mode):
    """A loaded executable is not lowered, and lowering is what gives XLA's LAPACK kernels their
    routines: without :func:`gdmp_jax._lapack_routines.initialize` the second process crashed. It loads
    SciPy's two routine modules without ``scipy.linalg``'s package, which stays unimported and
    imports whole afterwards; where the package is imported already, or a module is not found
    alone, jaxlib's own import gives the same values."""
    runs = [subprocess.run([sys.executable, "-c", _LAPACK, str(tmp_path), mode], capture_output=True, text=True,
                           timeout=300) for _ in range(2)]
    assert [r.returncode for r in runs] == [0, 0], runs[-1].stderr[-2000:]
    first, second = (json.loads(r.stdout.strip().splitlines()[-1]) for r in runs)
    assert (first["traces"], second["traces"]) == (1, 0)  # the second process loaded it
    assert second["x"] == first["x"] and second["later"][3] is True
    np.testing.assert_allclose(second["later"][:3], first["x"], rtol=1e-14)  # SciPy's solve, to rounding
    assert second["package"] is (mode != "alone")
    assert mode != "alone" or second["seeded"] == []  # loaded alone, then taken out of sys.modules
    np.testing.assert_allclose(first["x"], np.linalg.solve([[4.0, 1, 0], [1, 3, 1], [0, 1, 2]], [1.0, 2, 3]), rtol=1e-14)


#: Stores (or loads) a program with JAX's persistent cache on, as ``gdmp`` runs, and prints its value and traces.
_CACHED = textwrap.dedent("""
    import json, os, sys
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_compilation_cache_dir", sys.argv[1])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    from gdmp_jax import programs
    programs.use_directory(os.path.join(sys.argv[1], "programs"))
    traces = []
    def f(x):
        traces.append(1)
        return jnp.cumsum(jnp.sin(x) * 2.0) / 3.0
    y = programs.jit(f)(np.linspace(0.0, 1.0, 7))
    print(json.dumps({"y": np.asarray(y).tolist(), "traces": len(traces)}))
""")


def test_a_program_exported_again_beside_the_persistent_cache_runs_in_the_next_process(tmp_path):
    """An executable loaded from JAX's persistent cache serialises without its machine code: when
    a program was exported again (its file gone, or a key changed by an edit of the package) and its
    compilation came from the cache, the next process failed with ``NOT_FOUND: Function ... not
    found``. Exports are compiled afresh (:func:`programs._compile_afresh`)."""
    def run():
        done = subprocess.run([sys.executable, "-c", _CACHED, str(tmp_path)], capture_output=True, text=True, timeout=300,
                              check=False)
        assert done.returncode == 0, done.stderr[-2000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    first = run()
    for stored in (tmp_path / "programs").glob("*.program"):
        stored.unlink()
    again, loaded = run(), run()
    assert (first["traces"], again["traces"], loaded["traces"]) == (1, 1, 0)
    assert first["y"] == again["y"] == loaded["y"]
    np.testing.assert_allclose(loaded["y"], np.cumsum(np.sin(np.linspace(0.0, 1.0, 7)) * 2.0) / 3.0, rtol=1e-14)


def test_cpu_options_key_the_program_hold_for_plain_calls_and_come_back(folder):
    """:func:`programs.cpu_options` compiles the stored and the plain program alike (the same bits,
    which the command line's ``--no-cache`` comparison relies on), keys the stored one apart, is
    left out under a trace (JAX refuses options on a nested ``jit``) and ends with its block."""
    x, y = np.linspace(0.0, 1.0, 5), np.float64(0.5)
    f, _ = _counted()
    plain_default = f(x, y)
    with programs.cpu_options({"xla_backend_optimization_level": 1}):
        assert programs._options() == {"xla_backend_optimization_level": 1}
        stored = f(x, y)
        nested = jax.jit(lambda a: f(a, y)["sum"])(x)  # f under a trace: no options on its jit
        programs.use_directory(None)
        plain = f(x, y)
        programs.use_directory(str(folder))
    assert programs._options() == {}
    assert len(list(folder.glob("*.program"))) == 2  # one key per options
    for k in stored:
        np.testing.assert_array_equal(np.asarray(stored[k]), np.asarray(plain[k]))
        np.testing.assert_allclose(np.asarray(stored[k]), np.asarray(plain_default[k]), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(nested), np.asarray(stored["sum"]), rtol=1e-15)


def test_an_export_compiled_from_the_cache_is_used_but_not_stored(folder, monkeypatch):
    """Where a compilation came from the persistent cache after all (:func:`programs._compile_afresh`
    says so), the program serves this process and no file is written (it would not run in the next)."""
    compile_afresh = programs._compile_afresh
    monkeypatch.setattr(programs, "_compile_afresh", lambda lowered, options: (compile_afresh(lowered, options)[0], False))
    f, traces = _counted()
    x, y = np.linspace(0.0, 1.0, 5), np.float64(0.5)
    first, again = f(x, y), f(x, y)
    assert list(folder.glob("*.program")) == [] and len(traces) == 1  # kept in the process, not traced again
    np.testing.assert_array_equal(np.asarray(first["power"]), np.asarray(again["power"]))
    np.testing.assert_array_equal(np.asarray(first["power"]), np.asarray(x) ** 3)
