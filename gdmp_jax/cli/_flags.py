"""Command-line flags from the :class:`~gdmp_jax._options.Option` values of a registry.

The owners (the methods of ``gdmp fit``, the robots of ``gdmp sweep``) each declare their
options; :func:`add_options` adds the union of them as flags, and :func:`chosen_options` gives
the chosen owner its own, refusing a flag that only another owner takes.
"""

from __future__ import annotations

import argparse

from gdmp_jax.cli._common import format_value

__all__ = ["add_options", "chosen_options", "given_options"]


def add_options(parser: argparse.ArgumentParser, owners: dict, selector: str) -> None:
    """Add the flags of every owner's options to ``parser``, each with ``default=None``.

    Parameters
    ----------
    owners : ``{name: (Option, ...)}``, e.g. every method's :attr:`~gdmp_jax.primitives.Primitive.options`.
    selector : the flag that picks the owner (``"--method"``); the help of a flag names its
        owners (unless all take it) and their defaults. A flag not given reads None (a switch
        too), so that :func:`chosen_options` tells it from a given one.
    """
    for option, names in _union(owners).values():
        text = _help(option, names, owners, selector)
        if option.type is None:
            parser.add_argument(option.flag, dest=_dest(option), action="store_const", const=True, default=None, help=text)
        else:
            parser.add_argument(option.flag, dest=_dest(option), type=option.type, nargs=option.nargs,
                                choices=option.choices, default=None, metavar=_metavar(option), help=text)


def given_options(args: argparse.Namespace, owners: dict) -> dict:
    """``{flag: value}`` of the flags of :func:`add_options` that were given."""
    return {flag: getattr(args, _dest(option)) for flag, (option, _) in _union(owners).items()
            if getattr(args, _dest(option)) is not None}


def chosen_options(args: argparse.Namespace, owners: dict, name: str, selector: str) -> dict:
    """The options of the owner ``name`` from the flags of :func:`add_options`: ``{dest: value}``,
    the given value or else the :class:`~gdmp_jax._options.Option`'s default.

    Raises
    ------
    ValueError
        A flag given that ``name`` does not take: ``"--a, --b only applies to --method gdmp, not dmp"``.
    """
    union = _union(owners)
    stray = [flag for flag in given_options(args, owners) if name not in union[flag][1]]
    if stray:
        names = union[stray[0]][1]
        flags = [flag for flag in stray if union[flag][1] == names]
        raise ValueError(f"{', '.join(flags)} only applies to {selector} {' or '.join(names)}, not {name}")
    return {option.dest: option.default if getattr(args, _dest(option)) is None else getattr(args, _dest(option))
            for option in owners[name]}


def _help(option, names: list, owners: dict, selector: str) -> str:
    """The help of ``option``, then its owners ``names`` (unless all take it) and their defaults."""
    notes = [] if len(names) == len(owners) else [f"{selector} {'/'.join(names)}"]
    defaults = {}
    for name in names:
        default = next(o.default for o in owners[name] if o.flag == option.flag)
        if default is not None and default is not False:
            defaults.setdefault(format_value(default), []).append(name)
    if len(defaults) == 1:
        notes.append(f"default {next(iter(defaults))}")
    elif defaults:
        notes.append("default " + ", ".join(f"{value} {'/'.join(by)}" for value, by in defaults.items()))
    return f"{option.help} ({'; '.join(notes)})" if notes else option.help


def _union(owners: dict) -> dict:
    """``{flag: (Option, names)}``: every flag of the owners' options, the first owner's Option and
    the names of the owners that take it, in the owners' order."""
    union = {}
    for name, options in owners.items():
        for option in options:
            union.setdefault(option.flag, (option, []))[1].append(name)
    return union


def _dest(option) -> str:
    """Where ``args`` holds ``option`` (apart from the command's own arguments)."""
    return f"option.{option.dest}"


def _metavar(option) -> str | None:
    """The flag's value as argparse names it (``--n-basis`` -> ``N_BASIS``); None with choices."""
    return None if option.choices else option.flag.lstrip("-").replace("-", "_").upper()
