"""The ``gdmp`` command line. Run ``gdmp --help`` or ``gdmp SUBCOMMAND --help``.

Every bad input ends in one line ``gdmp: error: ...`` on stderr and exit code 2, before any
output is touched: output paths are checked first, files are written whole or not at all, and
a result that is not finite is not written. Warnings are one line ``gdmp: warning: ...``. Each
subcommand prints a short summary; ``--json`` prints its JSON instead. The command line computes
in float64 (it turns ``jax_enable_x64`` on; importing the package does not), and keeps its
compiled programs in JAX's persistent compilation cache (``$GDMP_CACHE_DIR``, default
``~/.cache/gdmp_jax/jax``; ``--no-cache`` turns it off), so a second call loads them.

Each subcommand is one module of :data:`COMMANDS` with ``add_parser(subparsers)`` and
``run(args) -> dict``; the method, robot and demonstration flags come from the registries.
"""

from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np

from gdmp_jax._files import json_text
from gdmp_jax.cli import demo, fit, margin, plan, reproduce, sample, sweep, tune
from gdmp_jax.cli._common import SUMMARY_LINES, check_paths, summary_lines, use_compilation_cache
from gdmp_jax.cli._common import write_csv as _write_csv  # noqa: F401  (its old import path)

__all__ = ["COMMANDS", "main"]

#: The subcommands, in the order ``gdmp --help`` lists them.
COMMANDS = (demo, sample, fit, plan, reproduce, margin, sweep, tune)


class _UsageError(ValueError):
    """A bad flag or argument, reported as one line like every other bad input."""


class _Parser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line ``gdmp: error: ...`` and exit code 2 (see :func:`main`)."""

    def error(self, message):
        raise _UsageError(f"{message} (see '{self.prog} --help')")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gdmp", description="Geometric DMPs: spatial sampling, fitting, reproduction.")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(subparsers)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``gdmp`` console script; returns the exit code.

    Turns on float64 in JAX (``jax_enable_x64``) and the persistent compilation cache, as an
    entry point may.
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    with warnings.catch_warnings():
        warnings.showwarning = lambda message, *rest, **kw: print(f"gdmp: warning: {message}", file=sys.stderr)
        try:
            args = _parser().parse_args(argv)
            use_compilation_cache(not args.no_cache)
            check_paths(args)
            with np.errstate(all="ignore"):  # results are checked to be finite where they are written
                result = args.run(args)
        except (ValueError, OSError) as exc:
            print(f"gdmp: error: {exc}", file=sys.stderr)
            return 2
    if args.json:
        print(json_text(result))
    else:
        lines = summary_lines(result)
        if len(lines) > SUMMARY_LINES:
            lines = [*lines[: SUMMARY_LINES - 1], f"... {len(lines) - SUMMARY_LINES + 1} more (--json shows all)"]
        print("\n".join(lines))
    return 0

