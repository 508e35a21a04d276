"""A command-line option declared by the part of the library that takes it.

Primitives (:attr:`gdmp_jax.primitives.Primitive.options`) and robots
(:mod:`gdmp_jax.robot`) declare the options they take as :class:`Option` values; the command
line (:mod:`gdmp_jax.cli`) builds its flags from them, so the registries stay the one list.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

__all__ = ["Option"]


class Option(NamedTuple):
    """One option: ``flag`` on the command line, ``dest`` the keyword it is passed as.

    Attributes
    ----------
    flag : e.g. ``"--n-basis"``. dest : keyword of the function that takes it (``"n_basis"``).
    type : converter of one command-line value (``float``, ``int``, ``str``); None for a switch.
    default : the value when the flag is not given (per owner: two owners of one flag may
        differ here, and must agree on everything else).
    help : one line. nargs : as argparse's (None: one value). choices : allowed values or None.
    """

    flag: str
    dest: str
    type: Callable[[str], Any] | None = float
    default: Any = None
    help: str = ""
    nargs: int | str | None = None
    choices: tuple | None = None
