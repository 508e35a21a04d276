"""The ``gdmp`` command line. Run ``gdmp --help`` or ``gdmp SUBCOMMAND --help``.

Every bad input ends in one line ``gdmp: error: ...`` on stderr and exit code 2, before any
output is touched: output paths are checked first, files are written whole or not at all, and
a result that is not finite is not written; an output folder the command made is removed again
when it fails. Ctrl-C and SIGTERM end a command with one line and exit code 130 and 143, no
fragment left. Warnings are one line ``gdmp: warning: ...``. Each subcommand prints a short
summary (to stderr when ``-o -`` writes the output to stdout); ``--json`` prints its JSON instead.
Numbers may be negative in any notation (``--goal 0.45 -3.2e-03 0.43``). The command line computes
in float64 (it turns ``jax_enable_x64`` on; importing the package does not), and keeps its
compiled programs in JAX's persistent compilation cache (``$GDMP_CACHE_DIR``, default
``~/.cache/gdmp_jax/jax``) and its traced programs in the folder ``programs`` there
(:mod:`gdmp_jax.programs`; ``--no-cache`` turns both off), so a second call loads them.

Each subcommand is one module of :data:`COMMANDS` with ``add_parser(subparsers)`` and
``run(args) -> dict``; the method, robot and demonstration flags come from the registries.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import gc
import importlib
import logging
import os
import re
import signal
import sys
import threading
import warnings

import numpy as np

from gdmp_jax._files import json_text
from gdmp_jax.cli import _figures
from gdmp_jax.cli._common import (SUMMARY_LINES, check_paths, jax_started, show_warning, summary_lines,
                                  use_compilation_cache, writes_stdout)
from gdmp_jax.cli._common import write_csv as _write_csv  # noqa: F401  (its old import path)

__all__ = ["COMMANDS", "CPU_OPTIONS", "SIZE_FLAGS", "main", "console"]

#: The names of the subcommands' modules, in the order ``gdmp --help`` lists them; ``COMMANDS``
#: are the modules. This module imports them (and so JAX) only when asked for ``COMMANDS``, so
#: that :func:`console` can fork the figure worker first (:data:`DRAWING`).
_COMMAND_NAMES = ("demo", "sample", "fit", "plan", "reproduce", "margin", "sweep", "tune")
#: The subcommands that draw their figures in the workers of :mod:`gdmp_jax.cli._figures`: for
#: them :func:`console` forks the first worker before JAX's import (tested against the modules).
DRAWING = ("demo", "sweep")


@functools.cache
def _commands() -> tuple:
    """The subcommands' modules (``COMMANDS``), imported on the first call."""
    return tuple(importlib.import_module(f"gdmp_jax.cli.{command}") for command in _COMMAND_NAMES)


def __getattr__(name: str):
    """``COMMANDS``, or a subcommand's module (``gdmp_jax.cli.demo``), imported when asked for."""
    if name == "COMMANDS":
        return _commands()
    if name in _COMMAND_NAMES:
        return importlib.import_module(f"gdmp_jax.cli.{name}")
    raise AttributeError(f"module 'gdmp_jax.cli' has no attribute {name!r}")


def _cores() -> int:
    """The cores this process may run on (its affinity, where the system tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on macOS and Windows
        return os.cpu_count() or 1


#: XLA's options for the library's programs on the CPU (:func:`gdmp_jax.programs.cpu_options`):
#: LLVM's optimisation level 1 instead of 3. A call's time is mostly compiling and loading, and
#: at level 1 ``gdmp demo``'s first call took a fifth less CPU, its second a sixth less (smaller
#: executables load faster), while a 900-loop sweep and an MJX Panda sweep ran no slower (docs/cli.md).
#: Results differ from level 3's in the last bits (1e-15 relative).
CPU_OPTIONS = {"xla_backend_optimization_level": 1}
#: ``XLA_FLAGS`` of the commands whose time is mostly compiling (all but those declared
#: ``runs_long``: ``sweep``, ``tune``): LLVM optimises for size, without its loop unroller and SLP
#: vectorizer. ``gdmp demo``'s first call took 1.2 s less (8.4-8.8 s against 9.2-10.4 s; CPU
#: 14.3-15.0 s against 15.9-17.9 s), its jerk-limited solver compiled with a third less CPU, its
#: second call no slower; a 900-loop sweep ran 10-15 % slower, so the sweeps keep XLA's setting
#: (docs/cli.md). And XLA splits a program's machine code into as many parts as the process has
#: cores (at most XLA's default, 32), each compiled in a thread of its own: on the 2-core CPU a
#: first ``gdmp demo`` took 16.4 s of CPU with 2 parts and 15.2 s with 1 against 18.3 s with 32
#: (means of four interleaved rounds; docs/cli.md), and a program compiled alone still uses both
#: cores (with 1 part it took longer). XLA reads both flags once,
#: when JAX starts its backend (no per-program option sets them), so they are set before, or not
#: at all.
SIZE_FLAGS = (("--xla_backend_extra_options="
               "xla_cpu_optimize_for_size,xla_cpu_disable_loop_unrolling,xla_cpu_disable_slp_vectorizer"),
              f"--xla_cpu_parallel_codegen_split_count={min(_cores(), 32)}")


class _UsageError(ValueError):
    """A bad flag or argument, reported as one line like every other bad input."""


#: What ``argparse`` reads as a negative number rather than a flag: every float notation
#: (``-3.2e-03``, ``-.5``, ``-1E6``, ``-inf``), where its own rule takes only ``-3`` and ``-3.2``.
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line ``gdmp: error: ...`` and exit code 2 (see :func:`main`)
    and that takes negative numbers in any notation as values (:data:`NEGATIVE_NUMBER`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message):
        raise _UsageError(f"{message} (see '{self.prog} --help')")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gdmp", description="Geometric DMPs: spatial sampling, fitting, reproduction.")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for command in _commands():
        command.add_parser(subparsers)
    return parser


class _Terminated(BaseException):
    """SIGTERM, raised where Python runs so that files being written are cleaned up."""


#: After how long [s] a signal whose exception Python ignored is sent again.
_RESEND = 0.01


def _terminate(signum, frame):
    raise _Terminated


def _ignored(previous):
    """A ``sys.unraisablehook`` that sends SIGTERM or SIGINT again, :data:`_RESEND` s later, where
    Python has ignored the exception its handler raised (in a garbage collection callback, which
    JAX runs at every collection, a weakref callback or a ``__del__``): the command would run on.
    Other exceptions go to ``previous``."""

    def hook(unraisable):
        if not isinstance(unraisable.exc_value, (_Terminated, KeyboardInterrupt)):
            previous(unraisable)
            return
        signum = signal.SIGTERM if isinstance(unraisable.exc_value, _Terminated) else signal.SIGINT
        timer = threading.Timer(_RESEND, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()

    return hook


@contextlib.contextmanager
def _terminate_as_exception():
    """Turn SIGTERM into :class:`_Terminated` in the main thread while a command runs; a SIGTERM
    or Ctrl-C whose exception Python ignored is sent again (:func:`_ignored`: a sweep sent SIGTERM
    in JAX's garbage collection callback ran to its end)."""
    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    hook, sys.unraisablehook = sys.unraisablehook, _ignored(sys.unraisablehook)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        sys.unraisablehook = hook


def _missing_folders(args) -> list[str]:
    """The output folders of ``args`` (and their parents) that do not exist yet, deepest first."""
    missing = []
    for name, _ in getattr(args, "folders", ()):
        folder = getattr(args, name, None)
        folder = folder and os.path.abspath(folder)
        while folder and not os.path.exists(folder):
            missing.append(folder)
            folder = os.path.dirname(folder)
    return sorted(set(missing), key=len, reverse=True)


def _remove_empty(folders) -> None:
    for folder in folders:
        with contextlib.suppress(OSError):
            os.rmdir(folder)


def _run(args) -> dict:
    """Check the paths and run the command; output folders it made are removed if it fails."""
    created = _missing_folders(args)
    try:
        check_paths(args)
        with np.errstate(all="ignore"):  # results are checked to be finite where they are written
            return args.run(args)
    except BaseException:
        _remove_empty(created)
        raise


def _compile_for_size(args) -> None:
    """Add :data:`SIZE_FLAGS` to ``XLA_FLAGS`` for a command not ``runs_long``, unless JAX's
    backend has started (it has read them then: a command called in a process that has used JAX);
    a flag whose option ``XLA_FLAGS`` already sets is left out (the user's choice stands)."""
    if args.runs_long or jax_started():
        return
    flags = os.environ.get("XLA_FLAGS", "")
    added = [flag for flag in SIZE_FLAGS if flag.split("=")[0].lstrip("-") not in flags]
    if added:
        os.environ["XLA_FLAGS"] = " ".join([flags, *added]).strip()


def main(argv=None) -> int:
    """Entry point of the ``gdmp`` console script; returns the exit code.

    Turns on float64 in JAX (``jax_enable_x64``) and the persistent compilation cache, compiles
    the library's programs on the CPU with :data:`CPU_OPTIONS` while the command runs (and for
    size, :func:`_compile_for_size`), and handles SIGTERM while a command runs, as an entry
    point may. JAX's and XLA's logs are kept to critical messages (``jax_logging_level``, unless ``$JAX_LOGGING_LEVEL`` is set): jaxlib 0.10
    logs an error line for every program the cache loads (a spurious mismatch of CPU tuning
    features), dozens a call.
    """
    import jax

    from gdmp_jax import programs

    jax.config.update("jax_enable_x64", True)
    if not os.environ.get("JAX_LOGGING_LEVEL"):
        jax.config.update("jax_logging_level", "CRITICAL")
    with warnings.catch_warnings(), _terminate_as_exception():
        warnings.showwarning = show_warning
        try:
            args = _parser().parse_args(argv)
            _compile_for_size(args)
            use_compilation_cache(not args.no_cache)
            with programs.cpu_options(CPU_OPTIONS):
                result = _run(args)
        except (ValueError, OSError) as exc:
            print(f"gdmp: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("gdmp: interrupted (Ctrl-C); no partial file was left", file=sys.stderr)
            return 130
        except _Terminated:
            print("gdmp: terminated (SIGTERM); no partial file was left", file=sys.stderr)
            return 143
    stream = sys.stderr if writes_stdout(args) else sys.stdout
    if args.json:
        print(json_text(result), file=stream)
    else:
        lines = summary_lines(result)
        if len(lines) > SUMMARY_LINES:
            lines = [*lines[: SUMMARY_LINES - 1], f"... {len(lines) - SUMMARY_LINES + 1} more (--json shows all)"]
        print("\n".join(lines), file=stream)
    return 0


def console() -> None:
    """The ``gdmp`` console script: :func:`main`, then the process ends with its code at once
    (``os._exit``, the streams flushed). The interpreter's teardown of JAX's runtime took
    0.3-0.4 s of every call (``gdmp margin``: 1.05-1.33 s, 0.78-0.97 s without it) and holds
    nothing a command needs: its files are written and moved, its figure workers joined. A
    multi-process run first shuts its ``jax.distributed`` client down, as JAX's exit handler
    would. After Ctrl-C or SIGTERM (130, 143) XLA's threads may still be running the interrupted
    computation, and a teardown under them could crash (a segmentation fault instead of the code).

    The objects made so far (JAX's, NumPy's and the package's modules, a few hundred thousand)
    are first moved out of the garbage collector's reach (``gc.freeze``): they live until the
    process ends, and every full collection scanned them all again, which took 0.1 s of a
    ``gdmp demo`` and 0.3 s of each figure worker (:mod:`gdmp_jax.cli._figures` freezes its own
    after importing matplotlib); what a command makes is collected as before.

    For a command of :data:`DRAWING` the first figure worker is forked before anything imports
    JAX (:func:`gdmp_jax.cli._figures.fork_early`), so that it imports matplotlib meanwhile."""
    if sys.argv[1:2] and sys.argv[1] in DRAWING:
        _figures.fork_early()
    try:
        _commands()  # the subcommands' modules, and with them JAX and the package
        gc.freeze()
        code = main()
    finally:
        _figures.end_early()  # forked, and no command took it (a bad flag, an error before it)
    if code not in (130, 143):
        import jax

        if jax.distributed.is_initialized():
            jax.distributed.shutdown()
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a reader gone (``gdmp ... | head``) or a closed stream
            stream.flush()
    os._exit(code)
