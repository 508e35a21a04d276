"""Methods from outside the package: an installed distribution with a ``gdmp_jax.primitives``
entry point (a throw-away one in a temporary folder) is fitted, saved, loaded, reproduced and
guides one HIL loop like a built-in method; :func:`gdmp_jax.primitives.register` in code."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from gdmp_jax import primitives as P

#: A straight-line primitive with its own parameters type (so the model file is generic).
PLUGIN = '''
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax.primitives import Guide, Primitive, Reference, Task, step_count
from gdmp_jax.primitives.timing import admittance, tabulated


class LineParams(NamedTuple):
    start: jax.Array
    goal: jax.Array
    duration: float


def fit(t, y):
    y = np.asarray(y, dtype=float)
    return LineParams(start=jnp.asarray(y[0]), goal=jnp.asarray(y[-1]), duration=float(t[-1] - t[0]))


def reference(p, phase, task):
    span = task.goal - task.start
    gain = jnp.ones_like(span)
    return Reference(y=task.start + phase.x * span, ydot=span * phase.xdot, yddot=span * phase.xddot,
                     stiffness=100.0 * gain, damping=20.0 * gain, tangent=span)


def clock(p, task, dt, duration=None, settle=0.0):
    T = p.duration if duration is None else float(duration)
    n = step_count(T + settle, dt)
    t = jnp.arange(n) * dt
    return tabulated(jnp.clip(t / T, 0.0, 1.0), jnp.where(t < T, 1.0 / T, 0.0), jnp.zeros(n)), n


def guide(p, task, settings):
    at = lambda phase: reference(p, phase, task)
    return lambda loop: Guide(reference=at, law=admittance(loop.admittance.m, loop.admittance.b, 1.0),
                              x_end=jnp.ones(()))


def factory():
    return Primitive(name="line", fit=fit, reference=reference, clock=clock,
                     demonstrated=lambda p: Task(start=p.start, goal=p.goal), check_task=lambda p, task: None,
                     reversible=True, params_type=LineParams, guide=guide)
'''

#: Run in a fresh process (entry points are read once per process), with the plugin installed.
SCRIPT = '''
import json, sys
import numpy as np
import jax
from gdmp_jax import primitives as P
from gdmp_jax.cli import main
from gdmp_jax.guides import guide, guiding
from gdmp_jax.io import load_primitive
from gdmp_jax.primitives.gdmp import fit_model
from gdmp_jax.loop import LoopConfig, loop_params, simulate

demo, model, traj = sys.argv[1:4]
out = {"names": list(P.names()), "guiding": list(guiding())}
out["fit_rc"] = main(["fit", demo, "--method", "linedmp", "-o", model, "--json"])
out["reproduce_rc"] = main(["reproduce", model, "-o", traj, "--json"])
method, params = load_primitive(model)
out["method"], out["params"] = method, [np.asarray(v).tolist() for v in params]
out["params_type"] = type(params).__name__
table = np.loadtxt(demo, delimiter=",", skiprows=1)
path = fit_model(table[:, 0], table[:, 1:], 0.006).path
g = guide(method, params, params.start, params.goal)
loop = jax.jit(lambda p: simulate(path, p, LoopConfig(duration=2.0), guide=g))(
    loop_params(path, m=2.0, b=17.0, k_h=800.0, b_h=20.0, speed=0.1))
out["loop_finite"], out["loop_s_final"] = bool(loop.finite), float(loop.s_final)
print("RESULT " + json.dumps(out))
'''


@pytest.fixture(scope="module")
def plugin_run(tmp_path_factory, insertion_demo):
    """The whole life of the plugin method ``linedmp``, in a subprocess: its JSON and the files."""
    root = tmp_path_factory.mktemp("site")
    (root / "linedmp_plugin.py").write_text(PLUGIN)
    info = root / "linedmp-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: linedmp\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[gdmp_jax.primitives]\nlinedmp = linedmp_plugin:factory\n")
    demo, model, traj = root / "demo.csv", root / "M.npz", root / "T.csv"
    np.savetxt(demo, np.column_stack([insertion_demo.t, insertion_demo.y]), delimiter=",", header="t,x,y,z",
               comments="", fmt="%.17g")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(SCRIPT), str(demo), str(model), str(traj)],
                          env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    line = next(line for line in done.stdout.splitlines() if line.startswith("RESULT "))
    return json.loads(line[len("RESULT "):]), model, traj


def test_an_installed_method_is_listed_after_the_built_in_ones(plugin_run):
    out, _, _ = plugin_run
    assert out["names"] == [*P.NAMES, "linedmp"]
    assert out["guiding"][-1] == "linedmp"


def test_an_installed_method_fits_saves_loads_reproduces_and_guides(plugin_run, insertion_demo):
    out, model, traj = plugin_run
    assert out["fit_rc"] == 0 and out["reproduce_rc"] == 0  # 'gdmp fit --method linedmp' (colleague E)
    assert out["method"] == "linedmp" and out["params_type"] == "LineParams"
    start, goal, duration = out["params"]
    np.testing.assert_array_equal(start, insertion_demo.y[0])
    np.testing.assert_array_equal(goal, insertion_demo.y[-1])
    assert duration == float(insertion_demo.t[-1] - insertion_demo.t[0])
    table = np.loadtxt(traj, delimiter=",", skiprows=1)
    assert open(traj).readline().strip().startswith("t,x,y,z,vx,vy,vz")
    np.testing.assert_allclose(table[0, 1:4], insertion_demo.y[0], atol=1e-9)
    assert np.linalg.norm(table[-1, 1:4] - insertion_demo.y[-1]) < 0.02
    assert out["loop_finite"] and 0.0 < out["loop_s_final"] <= 1.0


def test_register_in_code(tmp_path, monkeypatch, insertion_demo):
    """register() makes a method of a primitive: get, names, the model file and the guides see it."""
    from gdmp_jax.guides import guide, guiding
    from gdmp_jax.io import load_primitive, save_primitive

    monkeypatch.setattr(P, "_registered", {})
    prim = P.register("my_rdmp", P.get("rdmp"))
    assert prim.name == "my_rdmp" and P.get("my_rdmp") is prim
    assert P.names()[-1] == "my_rdmp" and "my_rdmp" in guiding()
    params = prim.fit(insertion_demo.t, insertion_demo.y)
    save_primitive(tmp_path / "m.npz", "my_rdmp", params)
    method, loaded = load_primitive(tmp_path / "m.npz")
    assert method == "my_rdmp"
    for a, b in zip(params.path.weights, loaded.path.weights):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert callable(guide("my_rdmp", loaded, loaded.path.start, loaded.path.goal))
    with pytest.raises(ValueError, match="is taken"):
        P.register("rdmp", prim)
    with pytest.raises(TypeError, match="needs a Primitive"):
        P.register("other", object())
    with pytest.raises(ValueError, match="unknown method 'nothing'"):
        P.get("nothing")
