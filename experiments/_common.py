"""Shared helpers of the experiment scripts: the output folder, the machine, JSON output."""

from __future__ import annotations

import json
import os
import platform
import time

import gdmp_jax  # noqa: F401  (the XLA flags, before jax is used)
import jax

jax.config.update("jax_enable_x64", True)  # an entry point: the experiments compute in float64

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


def write_json(name: str, data: dict) -> str:
    """``data`` with the machine, as ``RESULTS/name`` (or at ``name`` when it is a path), whole or not at all."""
    from gdmp_jax._files import atomic_write

    path = name if os.path.isabs(name) else out_path(name)
    with atomic_write(path, "w", encoding="utf-8") as fh:
        json.dump({"machine": machine(), **data}, fh, indent=2)
    print(f"wrote {path}")
    return path


def demonstration(filename=None):
    """``(t, y)`` positions of a demonstration file, or of the embedded insertion demonstration."""
    from gdmp_jax.demos import make_demo
    from gdmp_jax.io import load_demo

    if filename:
        t, y = load_demo(filename)
        return t, y[:, :3]
    demo = make_demo("insertion")
    return demo.t, demo.y


def best_time(fn, repeat: int = 3) -> float:
    """Best wall time of ``fn()`` over ``repeat`` runs (``fn`` must block until done)."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best
