"""Benchmark: the latency a person feels, every ``gdmp`` subcommand timed as a fresh process.

Usage: python experiments/bench_cli.py [--samples 16000] [--commands sample fit ...] [--repeat 1] [--no-compile]

Each subcommand runs (``demo`` and ``margin``, which read no file, once) on the embedded insertion demonstration (13,001 samples at 1 kHz) and on the
same demonstration sampled to ``--samples`` points, as ``python -m gdmp_jax.cli ...`` in a new
process, twice: the first call with an empty persistent compilation cache (``GDMP_CACHE_DIR`` a
new folder: everything compiles), the second with the cache the first call filled. The wall time
of each call includes the interpreter, the imports (timed alone as ``import``: the subcommands'
modules, and with them JAX and the package), the compilation
or the cache's loading, the run and the writing; its CPU time (user and system, the figure
workers included) over the cores is the least wall time any overlap of its work could give.
The reference in the same process is the ``--no-cache`` call, which compiles every time (what every call cost before the cache):
``second_over_no_cache`` is the ratio. Last, the warm in-process fit of the ``--samples``-point
demonstration (``warm_fit``: best and median of 20, the issue's target 50 ms). Writes ``bench_cli.json``.

First the package's modules are compiled to bytecode (``compileall``), as installing it from a
wheel does: an editable install under ``PYTHONDONTWRITEBYTECODE=1`` (this project's sandbox sets
it) never writes ``__pycache__``, and every call then compiled the package's 64 modules from
source, 0.08-0.11 s a call (docs/cli.md). ``--no-compile`` leaves the package's ``__pycache__`` as it is found (an
earlier run's bytecode stays: delete it to time compiling from source); ``bytecode_compiled`` in
the JSON says whether this run compiled it.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np
from _common import write_json

from gdmp_jax.demos import make_demo

#: Each subcommand's arguments; ``DEMO`` and ``MODEL`` are filled per demonstration, ``OUT`` is a
#: fresh folder per call.
COMMANDS = {
    "demo": ["demo", "--out", "OUT/demo"],
    "sample": ["sample", "DEMO", "--delta", "0.006", "-o", "OUT/samples.csv"],
    "fit": ["fit", "DEMO", "--delta", "0.006", "-o", "OUT/model.npz"],
    "reproduce": ["reproduce", "MODEL", "-o", "OUT/traj.csv"],
    "plan": ["plan", "MODEL", "--sdot-max", "0.5", "--sddot-max", "2", "-o", "OUT/phase.csv"],
    "margin": ["margin", "--m", "2", "--b", "17"],
    "sweep": ["sweep", "--model", "MODEL", "--m", "0.5", "4", "4", "--b", "5", "30", "4", "--duration", "4",
              "--out", "OUT/sweep"],
    "tune": ["tune", "--model", "MODEL", "--steps", "3", "--duration", "4", "-o", "OUT/tuned.json"],
}


def _call(args, cache, workdir):
    """Wall and CPU time [s] of one ``gdmp`` process and the processes it waited for
    (``cache``: the cache folder, or None: ``--no-cache``)."""
    env = {**os.environ, "GDMP_CACHE_DIR": cache or ""}
    env.pop("GDMP_NO_CACHE", None)
    command = [sys.executable, "-m", "gdmp_jax.cli", *args, *([] if cache else ["--no-cache"])]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(command, cwd=workdir, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed: {done.stderr.strip()}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _import_time() -> float:
    """Wall time [s] of a new interpreter importing what every call imports: the subcommands'
    modules (``gdmp_jax.cli.COMMANDS``; ``import gdmp_jax.cli`` alone imports no JAX)."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import gdmp_jax.cli; gdmp_jax.cli.COMMANDS"], check=True)
    return time.perf_counter() - start


def _compile_bytecode() -> bool:
    """Compile the package's modules to ``__pycache__`` as a wheel's install does; whether all were."""
    import compileall

    import gdmp_jax

    return bool(compileall.compile_dir(os.path.dirname(gdmp_jax.__file__), quiet=2))


def _warm_fit(path: str, repeat: int = 20) -> dict:
    """Best and median [ms] of ``repeat`` warm fits of the demonstration file ``path`` in this
    process (``fit_model``: spatial sampling, path fit, quality; the first call compiles)."""
    import jax

    from gdmp_jax.primitives.gdmp import fit_model

    jax.config.update("jax_enable_x64", True)
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    t, y = table[:, 0], table[:, 1:]
    jax.block_until_ready(fit_model(t, y, 0.006))
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        jax.block_until_ready(fit_model(t, y, 0.006))
        times.append(1e3 * (time.perf_counter() - start))
    return {"best_ms": min(times), "median_ms": float(np.median(times)), "samples": len(t)}


def _demo_files(folder, samples: int) -> dict:
    """The embedded demonstration and its ``samples``-point version as CSV files, and their models."""
    demo = make_demo("insertion")
    fine = np.linspace(demo.t[0], demo.t[-1], samples)
    long = np.column_stack([fine, *(np.interp(fine, demo.t, demo.y[:, i]) for i in range(3))])
    files = {}
    for name, table in (("embedded", np.column_stack([demo.t, demo.y])), (f"{samples}_samples", long)):
        path = os.path.join(folder, f"{name}.csv")
        np.savetxt(path, table, delimiter=",", header="t,x,y,z", comments="")
        model = os.path.join(folder, f"{name}.npz")
        subprocess.run([sys.executable, "-m", "gdmp_jax.cli", "fit", path, "--delta", "0.006", "-o", model,
                        "--no-cache"], check=True, capture_output=True)
        files[name] = {"DEMO": path, "MODEL": model, "samples": len(table)}
    return files


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=16_000)
    ap.add_argument("--commands", nargs="+", default=list(COMMANDS), choices=list(COMMANDS))
    ap.add_argument("--repeat", type=int, default=1, help="second calls to time (the best is kept)")
    ap.add_argument("--no-compile", action="store_true", help="do not compile the package's bytecode first")
    args = ap.parse_args()
    compiled = False if args.no_compile else _compile_bytecode()
    rows = {}
    with tempfile.TemporaryDirectory() as root:
        files = _demo_files(root, args.samples)
        for demo, names in files.items():
            for command in args.commands:
                if "DEMO" not in COMMANDS[command] and "MODEL" not in COMMANDS[command] and demo != "embedded":
                    continue  # the same call on either demonstration: timed once
                cache = tempfile.mkdtemp(dir=root)

                def run(use_cache):
                    out = tempfile.mkdtemp(dir=root)
                    filled = [a.replace("OUT", out) for a in COMMANDS[command]]
                    return _call([names.get(a, a) for a in filled], cache if use_cache else None, root)

                first, first_cpu = run(True)
                second, second_cpu = min(run(True) for _ in range(args.repeat))
                no_cache, _ = run(False)
                rows[f"{command} ({demo})"] = {"first_s": first, "first_cpu_s": first_cpu, "second_s": second,
                                               "second_cpu_s": second_cpu, "no_cache_s": no_cache,
                                               "second_over_no_cache": second / no_cache}
                print(f"{command:>9} {demo:>14}: first {first:6.2f} s (CPU {first_cpu:6.2f} s)  second {second:6.2f} s "
                      f"(CPU {second_cpu:5.2f} s)  no cache {no_cache:6.2f} s  ({no_cache / second:.1f}x)", flush=True)
        imports = min(_import_time() for _ in range(3))
        warm = _warm_fit(files[f"{args.samples}_samples"]["DEMO"])
    print(f"import of the subcommands' modules: {imports:.2f} s (bytecode compiled first: {compiled})")
    print(f"warm in-process fit of {warm['samples']} samples: best {warm['best_ms']:.1f} ms, median {warm['median_ms']:.1f} ms")
    write_json("bench_cli.json", {"samples": {k: v["samples"] for k, v in files.items()}, "import_s": imports,
                                  "warm_fit": warm,
                                  "cores": os.cpu_count(), "bytecode_compiled": compiled,
                                  "PYTHONDONTWRITEBYTECODE": os.environ.get("PYTHONDONTWRITEBYTECODE", ""),
                                  "ml_dtypes": importlib.metadata.version("ml_dtypes"), "commands": rows})


if __name__ == "__main__":
    main()
