"""Output files written whole or not at all.

:func:`atomic_write` opens a temporary file in the target's folder and moves it into place with
``os.replace`` only when the writing finished: a run that fails midway (an error, a full disk)
leaves any previous file byte for byte and no fragment behind.
"""

from __future__ import annotations

import contextlib
import os
import tempfile

__all__ = ["atomic_write"]


@contextlib.contextmanager
def atomic_write(filename, mode: str = "w", **kwargs):
    """``with atomic_write(path, "w") as fh:`` write to ``fh``; ``path`` changes only on success.

    Parameters
    ----------
    filename : the target path. mode : ``"w"`` (text) or ``"wb"`` (binary).
    **kwargs : passed to ``open`` (``encoding``, ``newline``).
    """
    target = os.fspath(filename)
    directory = os.path.dirname(os.path.abspath(target))
    fd, temporary = tempfile.mkstemp(prefix="." + os.path.basename(target) + ".", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, mode, **kwargs) as handle:
            yield handle
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise
