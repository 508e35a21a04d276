"""Shared helpers of the experiment scripts: the output folder, the machine, JSON output."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time

import gdmp_jax  # noqa: F401  (the XLA flags, before jax is used)
import jax

# An entry point: the experiments compute in float64, unless GDMP_X64=0 (a float32-only process,
# e.g. to time MJX's JAX implementation in float32 against MuJoCo Warp, which is float32).
jax.config.update("jax_enable_x64", os.environ.get("GDMP_X64", "1") != "0")

RESULTS = os.environ.get("GDMP_RESULTS", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "results"))


def out_path(name: str) -> str:
    os.makedirs(RESULTS, exist_ok=True)
    return os.path.abspath(os.path.join(RESULTS, name))


def machine() -> dict:
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    dev = jax.devices()[0]
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "device": getattr(dev, "device_kind", str(dev)),
    }


def provenance() -> dict:
    """The git commit of the code (``-dirty`` with uncommitted changes) and the command that ran.

    ``GDMP_GIT_COMMIT``, where set, names the commit (a copy of the tree on another machine, whose
    own git state may be stale); else git is asked, and without a checkout it is ``null``.
    """
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    def git(*args):
        return subprocess.run(["git", "-C", root, *args], capture_output=True, text=True, timeout=10, check=True).stdout

    commit = os.environ.get("GDMP_GIT_COMMIT")
    try:
        commit = commit or git("rev-parse", "HEAD").strip() + ("-dirty" if git("status", "--porcelain", "--untracked-files=no").strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return {"git_commit": commit, "command": " ".join(["python", *sys.argv])}


def write_json(name: str, data: dict) -> str:
    """``data`` with the machine, the commit and the command, as ``RESULTS/name`` (or at ``name``
    when it is a path), whole or not at all, with non-finite numbers as ``null`` (see
    :func:`gdmp_jax._files.write_json`)."""
    from gdmp_jax._files import write_json as write

    path = write(name if os.path.isabs(name) else out_path(name), {"machine": machine(), **provenance(), **data})
    print(f"wrote {path}")
    return path


def demonstration(source=None, default="insertion", **options):
    """``(t, y)`` positions of a demonstration: a file, an embedded kind by name
    (:data:`gdmp_jax.demos.DEMO_KINDS`, where no file of that name exists), or ``default``
    (``options`` go to :func:`gdmp_jax.demos.make_demo` for a kind)."""
    from gdmp_jax.demos import DEMO_KINDS, make_demo
    from gdmp_jax.io import load_demo

    if source and not (source in DEMO_KINDS and not os.path.exists(source)):
        t, y = load_demo(source)
        return t, y[:, :3]
    demo = make_demo(source or default, **options)
    return demo.t, demo.y


def one_task(y):
    """The task of every method of a comparison: the demonstration's first and last points.

    Parameters
    ----------
    y : (N, 3) the raw demonstration.

    Returns
    -------
    :class:`gdmp_jax.primitives.Task` with ``start = y[0]``, ``goal = y[-1]``.
    """
    import jax.numpy as jnp

    from gdmp_jax.primitives import Task

    return Task(start=jnp.asarray(y[0]), goal=jnp.asarray(y[-1]))


def fit_for_task(names, t, y, delta):
    """Every method of ``names`` fitted to ``(t, y)`` so that its path can end at :func:`one_task`'s goal.

    The GDMP is fitted with ``append_last=True``: spatial sampling appends the final raw point
    (a last chord shorter than ``delta``), so its path ends exactly at ``y[-1]`` and the goal
    scaling of eq. (9) to :func:`one_task` is the identity on every axis. Without it the path
    ends up to ``delta`` before ``y[-1]``, and the alternative, scaling it to ``y[-1]`` by eq.
    (9), stretches the whole path by that shortfall over each axis's span: a path error that
    is not the method's, and an arbitrary ``eta`` on an axis where the demonstration ends
    almost where it starts (the ``curve`` demonstration's x, the welding seam's z). The other
    methods reach the goal they are given by their own goal terms (:func:`one_task`).

    Parameters
    ----------
    names : methods of :mod:`gdmp_jax.primitives`. t : (N,) [s]. y : (N, 3) [m].
    delta : the GDMP's spatial period [m] (every method reads the options it declares).

    Returns
    -------
    dict name -> fitted parameters.
    """
    from gdmp_jax import primitives as P

    return {name: P.fit(name, t, y, delta=delta, append_last=True) for name in names}


def best_time(fn, repeat: int = 3) -> float:
    """Best wall time of ``fn()`` over ``repeat`` runs (``fn`` must block until done)."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best
