"""Process-level XLA settings that must be made before :mod:`jax` is imported.

jaxlib 0.10.x on the CPU: the fusion emitter makes deep kinematic chains (MJX, the Panda)
thousands of times slower when batched (facts.md §7), and
``--xla_cpu_use_fusion_emitters=false`` fixes it. jaxlib >= 0.11 no longer knows the flag and
aborts on it, so the flag is added only for jaxlib < 0.11 and never when the user has already
set the option in ``XLA_FLAGS``.
"""

from __future__ import annotations

import os

FUSION_FLAG = "--xla_cpu_use_fusion_emitters=false"


def _jaxlib_version() -> tuple[int, int]:
    try:  # jaxlib's own version module: it starts nothing (importlib.metadata's import alone took 40 ms)
        from jaxlib.version import __version__ as text
    except ImportError:
        return (0, 0)
    major, minor = (int("".join(c for c in part if c.isdigit()) or 0) for part in text.split(".")[:2])
    return major, minor


def needs_fusion_flag(version: tuple[int, int] | None = None) -> bool:
    """Whether the installed (or given) jaxlib version needs :data:`FUSION_FLAG`."""
    major, minor = _jaxlib_version() if version is None else version
    return (major, minor) < (0, 11)


def configure() -> None:
    """Add :data:`FUSION_FLAG` to ``XLA_FLAGS`` where needed (no effect once jax is imported)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if needs_fusion_flag() and "xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " " + FUSION_FLAG).strip()
