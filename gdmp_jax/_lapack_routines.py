"""XLA:CPU's LAPACK kernels given their routines, for an executable that is loaded, not lowered.

Lowering a program that calls LAPACK gives XLA's kernels their routines; a loaded executable
(:mod:`gdmp_jax.programs`) is not lowered, so :func:`initialize` does it first. jaxlib takes the
routines from SciPy's extension modules ``scipy.linalg.cython_blas`` and ``cython_lapack``, whose
import ran ``scipy.linalg``'s package first: 0.2-0.35 s of a second ``gdmp fit``, before its
first program could run. Where ``scipy.linalg`` is not imported yet, the two modules are loaded
from their files alone (0.03 s) for jaxlib's one reading, and taken out of ``sys.modules`` again.
"""

from __future__ import annotations

import contextlib
import importlib.machinery
import importlib.util
import os
import sys
import threading

import numpy as np

#: SciPy's extension modules whose ``__pyx_capi__`` give jaxlib the BLAS and LAPACK routines.
ROUTINES = ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")
_LOCK = threading.Lock()
_READY: list = []  # [True] once :func:`initialize` has run


def initialize() -> None:
    """Give XLA:CPU's LAPACK kernels their routines (jaxlib's ``prepare_lapack_call``), once a
    process, with :data:`ROUTINES` loaded alone where ``scipy.linalg`` is not imported yet."""
    from jaxlib import lapack

    with _LOCK:
        if not _READY:
            with _routines_alone():
                lapack.prepare_lapack_call("getrf", np.float64)
            _READY.append(True)


@contextlib.contextmanager
def _routines_alone():
    """:data:`ROUTINES` in ``sys.modules``, each loaded from its file without its package, while
    the block runs, and taken out again after it (a later ``import scipy.linalg`` is then as it
    would have been, the extension loaded anew); nothing where ``scipy.linalg`` is imported or a
    module is not found so (another layout of SciPy: jaxlib imports them as usual)."""
    seeded = {}
    try:
        if "scipy.linalg" not in sys.modules:
            scipy = importlib.util.find_spec("scipy")
            folder = os.path.join(scipy.submodule_search_locations[0], "linalg")
            for name in ROUTINES:
                spec = importlib.machinery.PathFinder.find_spec(name, [folder])
                if not isinstance(getattr(spec, "loader", None), importlib.machinery.ExtensionFileLoader):
                    raise ImportError(name)
                seeded[name] = sys.modules[name] = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(seeded[name])
    except Exception:  # noqa: BLE001  (jaxlib's own import then)
        _unseed(seeded)
        seeded = {}
    try:
        yield
    finally:
        _unseed(seeded)


def _unseed(seeded: dict) -> None:
    """Take the modules of ``seeded`` (name -> module) out of ``sys.modules`` where they are still there."""
    for name, module in seeded.items():
        if sys.modules.get(name) is module:
            del sys.modules[name]
