"""Output files written whole or not at all, and JSON that never holds NaN.

:func:`atomic_write` opens a temporary file in the target's folder and moves it into place with
``os.replace`` only when the writing finished: a run that fails midway (an error, a full disk)
leaves any previous file byte for byte and no fragment behind. :func:`write_json` writes through
it, with every non-finite number as ``null`` and its key listed under ``"non_finite"``.
:func:`check_output` and :func:`check_output_folder` vet an output path before any work.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile

__all__ = ["atomic_write", "check_output", "check_output_folder", "finite_json", "json_text", "write_json"]


def finite_json(data, key: str = ""):
    """``(clean, keys)``: ``data`` with each NaN or infinite float replaced by ``None``, and the
    dotted keys (``a.b[2]``) where that happened. NumPy scalars and arrays become Python values."""
    if hasattr(data, "tolist"):
        data = data.tolist()
    if isinstance(data, dict):
        pairs = [(k, finite_json(v, f"{key}.{k}" if key else str(k))) for k, v in data.items()]
        return {k: v for k, (v, _) in pairs}, [bad for _, (_, keys) in pairs for bad in keys]
    if isinstance(data, (list, tuple)):
        items = [finite_json(v, f"{key}[{i}]") for i, v in enumerate(data)]
        return [v for v, _ in items], [bad for _, keys in items for bad in keys]
    if isinstance(data, float) and not math.isfinite(data):
        return None, [key]
    return data, []


def json_text(data) -> str:
    """``data`` as indented JSON (:func:`finite_json`; ``"non_finite"`` lists the nulled keys)."""
    clean, keys = finite_json(data)
    if keys:
        clean = {**clean, "non_finite": keys}
    return json.dumps(clean, indent=2, allow_nan=False)


def write_json(filename, data) -> str:
    """Write ``data`` as :func:`json_text` to ``filename``, whole or not at all; return the name."""
    with atomic_write(filename, "w", encoding="utf-8") as fh:
        fh.write(json_text(data) + "\n")
    return os.fspath(filename)


def _same_file(a: str, b: str) -> bool:
    if os.path.exists(a) and os.path.exists(b):
        return os.path.samefile(a, b)
    return os.path.realpath(a) == os.path.realpath(b)


def check_output(filename, inputs=()) -> None:
    """``ValueError`` unless ``filename`` can be written: not a folder, in an existing writable
    folder, and none of ``inputs`` (the files a command reads)."""
    name = os.fspath(filename)
    folder = os.path.dirname(os.path.abspath(name))
    if not name or name.endswith((os.sep, "/")) or os.path.isdir(name):
        raise ValueError(f"cannot write {name!r}: it names a folder, not a file")
    if not os.path.isdir(folder):
        raise ValueError(f"cannot write {name}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK) or (os.path.exists(name) and not os.access(name, os.W_OK)):
        raise ValueError(f"cannot write {name}: permission denied")
    for source in inputs:
        if source is not None and _same_file(name, os.fspath(source)):
            raise ValueError(f"cannot write {name}: it is also an input; choose another output name")


def check_output_folder(folder) -> None:
    """``ValueError`` unless ``folder`` is, or can be made as, a writable folder."""
    name = os.fspath(folder)
    if os.path.exists(name) and not os.path.isdir(name):
        raise ValueError(f"cannot write to {name}: it is a file, not a folder")
    existing = os.path.abspath(name)
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing) or not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write to {name}: {existing} is not a writable folder")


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
