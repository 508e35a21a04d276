"""What the subcommands share: the subcommand's parser and its paths by role (checked before
any work), CSV files, the summary lines, and the task path of the loops."""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from gdmp_jax._files import STDOUT, atomic_write, check_output, check_output_folder

__all__ = ["DEMO_HELP", "SUMMARY_LINES", "add_topic", "cache_dir", "check_paths", "writes_stdout", "check_stop_at", "format_value", "jax_started", "show_warning", "subcommand", "summary_lines",
           "task_path", "unlimited", "use_compilation_cache", "write_csv", "TRAJECTORY_HEADER", "trajectory_columns"]

#: The most lines of the human summary a command prints.
SUMMARY_LINES = 40


def subcommand(subparsers, name: str, run, help: str, *, inputs=(), outputs=(), folders=(),
               binary=(), runs_long: bool = False) -> argparse.ArgumentParser:
    """Add the subcommand ``name`` to ``subparsers``, with the flags every subcommand takes
    (``--json``, ``--no-cache``).

    Parameters
    ----------
    run : ``args -> dict``, the command (see :func:`gdmp_jax.cli.main`). help : one line.
    inputs, outputs : names of its arguments that hold a file it reads, or writes.
    folders : ``(name, files)`` pairs: an output folder and the files the command writes there
        (every path is checked by :func:`check_paths` before the command runs).
    binary : the outputs that are binary (an ``.npz`` model): ``-`` (standard output) names the
        others only.
    runs_long : whether the command's time is mostly running its programs (a sweep), not
        compiling them: only the others are compiled for size (:data:`gdmp_jax.cli.SIZE_FLAGS`).
    """
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="print the result as JSON instead of a summary")
    common.add_argument("--no-cache", action="store_true",
                        help="do not use the persistent compilation cache (GDMP_CACHE_DIR, default ~/.cache/gdmp_jax)")
    parser = subparsers.add_parser(name, parents=[common], help=help)
    parser.set_defaults(run=run, inputs=tuple(inputs), outputs=tuple(outputs), folders=tuple(folders),
                        binary=tuple(binary), runs_long=runs_long)
    return parser


def show_warning(message, *rest, **kwargs) -> None:
    """:func:`warnings.showwarning` of the command line: one line ``gdmp: warning: ...`` on stderr."""
    print(f"gdmp: warning: {message}", file=sys.stderr)


def jax_started() -> bool:
    """Whether JAX's backend has started in this process (a private function of JAX: where it is
    gone, True, the safe answer): it has read ``XLA_FLAGS`` then, and forking is no longer safe.
    False without importing JAX where JAX is not imported yet (``gdmp``'s start)."""
    if "jax" not in sys.modules:
        return False
    from jax._src import xla_bridge

    return getattr(xla_bridge, "backends_are_initialized", lambda: True)()


def cache_dir() -> str:
    """The persistent compilation cache's folder: ``$GDMP_CACHE_DIR``, else ``gdmp_jax/jax``
    under the user's cache folder (``$XDG_CACHE_HOME``, default ``~/.cache``)."""
    if os.environ.get("GDMP_CACHE_DIR"):
        return os.path.abspath(os.environ["GDMP_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "gdmp_jax", "jax")


def use_compilation_cache(enabled: bool) -> None:
    """Point JAX's persistent compilation cache at :func:`cache_dir` (every program, however
    quick its compilation) and keep the compiled programs of :mod:`gdmp_jax.programs` in its
    ``programs`` folder, or leave both off (``enabled`` false: ``--no-cache``; or
    ``$GDMP_NO_CACHE`` set): a second ``gdmp`` call then loads its programs instead of tracing,
    lowering and compiling them. An entry point's setting for its process; the library never sets it."""
    import jax

    from gdmp_jax import programs

    if enabled and not os.environ.get("GDMP_NO_CACHE"):
        programs.use_directory(os.path.join(cache_dir(), "programs"))
        jax.config.update("jax_compilation_cache_dir", cache_dir())
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def check_paths(args: argparse.Namespace) -> None:
    """Vet every output path of the command before any work (see :func:`gdmp_jax._files.check_output`)."""
    values = [getattr(args, name) for name in args.inputs]  # a path, or a list of them (nargs="+")
    inputs = [path for value in values for path in (value if isinstance(value, list) else [value])]
    for name in args.outputs:
        check_output(getattr(args, name), inputs, stdout=name not in args.binary)
    for name, files in args.folders:
        folder = getattr(args, name)
        if folder is not None:
            check_output_folder(folder)
            if os.path.isdir(folder):
                for file in files:
                    check_output(os.path.join(folder, file), inputs)


def writes_stdout(args: argparse.Namespace) -> bool:
    """Whether one of the command's outputs is standard output (``-o -``)."""
    return any(getattr(args, name, None) == STDOUT for name in args.outputs)


#: The help of a demonstration argument.
DEMO_HELP = "demonstration file (.csv, .npy, .mat) or ROS 2 bag (a bag folder, .mcap, .db3; with --topic)"


def add_topic(parser: argparse.ArgumentParser) -> None:
    """Add ``--topic``, the topic a ROS 2 bag demonstration is read from (:mod:`gdmp_jax.bags`)."""
    parser.add_argument("--topic", metavar="TOPIC",
                        help="the topic of a ROS 2 bag demonstration: geometry_msgs PoseStamped or TransformStamped, "
                             "or the Panda's sensor_msgs JointState (forward kinematics to the TCP)")


#: The columns of a trajectory's CSV: time, position, velocity, acceleration.
TRAJECTORY_HEADER = ("t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")


def trajectory_columns(traj) -> list:
    """The columns of :data:`TRAJECTORY_HEADER` of a trajectory (``t (n,)``, ``y``, ``ydot``,
    ``yddot (n, 3)``) as NumPy arrays."""
    return [np.asarray(traj.t), *np.asarray(traj.y).T, *np.asarray(traj.ydot).T, *np.asarray(traj.yddot).T]


def write_csv(filename, header, columns) -> None:
    """Write ``columns`` under ``header`` to ``filename`` whole, or raise ``ValueError`` if one is not finite."""
    table = np.column_stack([np.asarray(c, dtype=float) for c in columns])
    if not np.all(np.isfinite(table)):
        bad = np.argwhere(~np.isfinite(table))[0]
        raise ValueError(f"the result holds a non-finite value (row {bad[0] + 1}, column {header[bad[1]]}): "
                         f"{filename} was not written")
    with atomic_write(filename, "w", encoding="utf-8") as fh:
        np.savetxt(fh, table, delimiter=",", header=",".join(header), comments="", fmt="%.10g")


def summary_lines(result, key: str = "") -> list[str]:
    """``key: value`` lines of a (nested) result; long lists are shown by their length."""
    if isinstance(result, dict):
        return [line for k, v in result.items() for line in summary_lines(v, f"{key}.{k}" if key else str(k))]
    if isinstance(result, (list, tuple)):
        if len(result) <= 4 and all(isinstance(v, (int, float, str, bool)) or v is None for v in result):
            return [f"{key}: {', '.join(format_value(v) for v in result)}"]
        return [f"{key}: [{len(result)} items]"]
    return [f"{key}: {format_value(result)}"]


def format_value(value) -> str:
    """A number as the summary shows it (floats to 6 significant digits)."""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def unlimited(value):
    """``value``, or ``inf`` for a limit that was not given."""
    return np.inf if value is None else value


def check_stop_at(value: float) -> None:
    """``--stop-at`` is a fraction of ``s_f``: ``ValueError`` outside [0, 1]."""
    if not 0 <= value <= 1:
        raise ValueError(f"--stop-at must lie in [0, 1] (a fraction of s_f), got {value:g}")


def task_path(model_file):
    """The path of a model file, or of the embedded insertion demonstration (Delta = 6 mm)."""
    from gdmp_jax.demos import make_demo
    from gdmp_jax.io import load_model
    from gdmp_jax.primitives.gdmp import fit_model

    if model_file:
        return load_model(model_file).path
    demo = make_demo("insertion")
    return fit_model(demo.t, demo.y, 0.006).path
