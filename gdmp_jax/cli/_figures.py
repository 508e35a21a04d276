"""Figures drawn in a second process, beside the computation.

Importing matplotlib and drawing a figure (0.1-0.5 s each) is Python work that holds the GIL.
In a forked worker it runs on the second core while JAX computes in this process. The worker is
forked before JAX starts its runtime, because a fork after it is unsafe (XLA's threads), and it
is never given a JAX array: the arguments are converted to NumPy first. Where ``fork`` is missing
or the runtime is already up (``cli.main`` called in a process that has used JAX), each figure
is drawn here, at once. The files are the same either way (tested).
"""

from __future__ import annotations

import multiprocessing
import signal

import jax
import numpy as np
from jax._src import xla_bridge


def _can_fork() -> bool:
    """True where a fork is safe: ``fork`` exists and JAX's runtime has not started."""
    initialized = getattr(xla_bridge, "backends_are_initialized", lambda: True)  # private: assume started if gone
    return "fork" in multiprocessing.get_all_start_methods() and not initialized()


def _host(tree):
    """``tree`` with every JAX array as a NumPy array (what may cross to the worker); dicts keep
    their order (``jax.tree_util`` would sort their keys, and a figure's legend with them)."""
    if isinstance(tree, jax.Array):
        return np.asarray(tree)
    if isinstance(tree, dict):
        return type(tree)((k, _host(v)) for k, v in tree.items())
    if isinstance(tree, tuple) and hasattr(tree, "_fields"):
        return type(tree)(*(_host(v) for v in tree))
    if isinstance(tree, (list, tuple)):
        return type(tree)(_host(v) for v in tree)
    return tree


def _draw(job):
    """Run ``job = (name, args, kwargs)``: the function ``name`` of :mod:`gdmp_jax.plots`."""
    from gdmp_jax import plots

    name, args, kwargs = job
    return getattr(plots, name)(*args, **kwargs)


def _serve(jobs, connection) -> None:
    """The worker: draw each job of the queue ``jobs`` and send back ``(True, file)`` or
    ``(False, error)``, until ``None``. Ctrl-C is for the command, which ends the worker."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    import gdmp_jax.plots  # noqa: F401  (matplotlib's import, while the command computes)

    while True:
        job = jobs.get()
        if job is None:
            return
        try:
            connection.send((True, _draw(job)))
        except Exception as exc:  # noqa: BLE001  (re-raised in the command by Figures.files)
            connection.send((False, RuntimeError(f"{job[0]}: {type(exc).__name__}: {exc}")))


class Figures:
    """Figures of :mod:`gdmp_jax.plots` drawn in a worker process where one can be forked.

    Use it as a context manager, entered before the command computes anything: the worker is
    forked then, and is ended on leaving (killed if an exception leaves the block).
    """

    def __init__(self):
        self._pending, self._done = [], []
        self._process = self._connection = self._jobs = None
        if _can_fork():
            context = multiprocessing.get_context("fork")
            self._jobs = context.Queue()  # its feeder thread sends: no wait while the worker draws
            self._connection, theirs = context.Pipe(duplex=False)
            self._process = context.Process(target=_serve, args=(self._jobs, theirs), daemon=True, name="gdmp-figures")
            self._process.start()
            theirs.close()

    def draw(self, name: str, *args, **kwargs) -> None:
        """Draw ``gdmp_jax.plots.<name>(*args, **kwargs)``; its file name comes with :meth:`files`."""
        job = (name, _host(args), _host(kwargs))
        if self._process is None:
            self._done.append(_draw(job))
        else:
            self._jobs.put(job)
            self._pending.append(name)

    def files(self) -> list[str]:
        """The names of the figures drawn so far, in the order asked for (waits for the worker)."""
        while self._pending:
            self._pending.pop(0)
            try:
                ok, value = self._connection.recv()
            except EOFError:
                raise RuntimeError("the figure worker ended before drawing every figure") from None
            if not ok:
                raise value
            self._done.append(value)
        return list(self._done)

    def __enter__(self):
        return self

    def __exit__(self, kind, *rest) -> None:
        if self._process is None:
            return
        if kind is None:
            self._jobs.put(None)
            self._process.join()
        else:  # interrupted or failed: no figure is drawn after the command has ended
            self._process.kill()
            self._process.join()
            self._jobs.cancel_join_thread()
        self._jobs.close()
        self._connection.close()
