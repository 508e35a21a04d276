"""Figures drawn in two worker processes, beside the computation.

Importing matplotlib and drawing a figure (0.1-0.6 s each) is Python work that holds the GIL.
In forked workers it runs while JAX computes in this process, and two workers draw the last
figures side by side once the computation is done. The first worker is forked before JAX starts
its runtime, because a fork after it is unsafe (XLA's threads); it forks the second once it has
imported matplotlib, so the import is paid once. Both are in a process group of their own, which
the command kills if it fails or is interrupted, so no figure is written after it has ended. If
the command dies otherwise (a crash, SIGKILL), the first worker sees it within a second and
kills the second. They are never given a JAX array: the arguments are converted to NumPy first,
and the library's records (named tuples) to namespaces, so that a worker unpickles them without
importing their modules, and so JAX. The ``gdmp`` command forks the first worker even before it
imports JAX, for the commands that draw (:func:`fork_early`): matplotlib's import then runs on the
core that JAX's import leaves idle. Where ``fork`` is missing, the runtime is already up
(``cli.main`` called in a process that has used JAX) or other threads run, each figure is drawn
here, at once. The files are the same either way (tested).
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing
import os
import queue
import signal
import sys
import threading
import types
import warnings

import numpy as np

from gdmp_jax.cli._common import jax_started, show_warning

#: How often [s] an idle worker checks that the process that forked it is alive.
_POLL = 1.0


#: The worker :func:`fork_early` forked, for the next :class:`Figures` (at most one).
_EARLY: list = []


def _can_fork() -> bool:
    """True where a fork is safe: ``fork`` exists, JAX's runtime has not started (JAX not
    imported at all, or its backend not up) and no other Python thread runs (a notebook's kernel,
    a caller's threads: one may hold a lock the worker needs)."""
    return "fork" in multiprocessing.get_all_start_methods() and not jax_started() and threading.active_count() == 1


def _host(tree):
    """``tree`` with every JAX array as a NumPy array, a :class:`~gdmp_jax.path.GeometricPath` as
    its :func:`~gdmp_jax.path.curve` (what a figure draws of it, evaluated here) and every other
    named tuple as a :class:`types.SimpleNamespace` of its fields (what may cross to the workers:
    nothing whose unpickling imports JAX); dicts keep their order (``jax.tree_util`` would sort
    their keys, and a figure's legend with them)."""
    jax, path = sys.modules.get("jax"), sys.modules.get("gdmp_jax.path")  # not imported: none of theirs
    if jax is not None and isinstance(tree, jax.Array):
        return np.asarray(tree)
    if path is not None and isinstance(tree, path.GeometricPath):
        return path.curve(tree)
    if isinstance(tree, dict):
        return type(tree)((k, _host(v)) for k, v in tree.items())
    if isinstance(tree, tuple) and hasattr(tree, "_fields"):
        return types.SimpleNamespace(**{k: _host(v) for k, v in zip(tree._fields, tree)})
    if isinstance(tree, (list, tuple)):
        return type(tree)(_host(v) for v in tree)
    return tree


def _draw(job):
    """Run ``job = (name, args, kwargs)``: the function ``name`` of :mod:`gdmp_jax.plots`."""
    from gdmp_jax import plots

    name, args, kwargs = job
    return getattr(plots, name)(*args, **kwargs)


def _serve(jobs, results, parent: int) -> None:
    """The first worker: import matplotlib, fork the second, and with it draw the jobs
    ``(index, job)`` of the queue ``jobs``, sending ``(index, True, file)`` or ``(index, False,
    error)`` to ``results``, until ``None`` (one for each worker), or until the command, the
    process ``parent`` (given: it may be gone before matplotlib's import ends), is gone. Warnings
    are one line ``gdmp: warning: ...`` and NumPy's floating-point errors ignored, as in the
    command (its settings do not reach a worker forked before them)."""
    os.setpgid(0, 0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    warnings.showwarning = show_warning
    np.seterr(all="ignore")
    import gdmp_jax.plots  # noqa: F401  (matplotlib's import, while the command computes)

    gc.freeze()  # the modules' objects, out of the collector's reach (0.3 s a worker: cli.console)
    second = os.fork()
    if second == 0:  # the second watches the first worker, its parent
        try:
            _draw_jobs(jobs, results, os.getppid())
        finally:
            os._exit(0)
    if not _draw_jobs(jobs, results, parent):  # the command died (a crash, SIGKILL): so does the second
        with contextlib.suppress(OSError):
            os.kill(second, signal.SIGKILL)
    os.waitpid(second, 0)


def _draw_jobs(jobs, results, parent: int) -> bool:
    """Draw what ``jobs`` holds until ``None`` (then True), or until the process ``parent`` is
    gone (False)."""
    while True:
        try:
            item = jobs.get(timeout=_POLL)
        except queue.Empty:
            if os.getppid() != parent:
                return False
            continue
        if item is None:
            return True
        index, job = item
        try:
            results.send((index, True, _draw(job)))
        except Exception as exc:  # noqa: BLE001  (re-raised in the command by Figures.files)
            message = f"{job[0]}: {type(exc).__name__}: {exc}"[:1000]  # short: one atomic write to the shared pipe
            results.send((index, False, RuntimeError(message)))


def _fork():
    """Fork the first worker (:func:`_serve`); ``(process, jobs, results)``."""
    context = multiprocessing.get_context("fork")
    jobs = context.Queue()  # its feeder thread sends: no wait while a worker draws
    results, theirs = context.Pipe(duplex=False)
    process = context.Process(target=_serve, args=(jobs, theirs, os.getpid()), daemon=True, name="gdmp-figures")
    process.start()
    with contextlib.suppress(OSError):  # also here: killpg must find the group at once
        os.setpgid(process.pid, process.pid)
    theirs.close()
    return process, jobs, results


def fork_early() -> None:
    """Fork the first worker now, for the next :class:`Figures` of this process: ``gdmp``'s start,
    before it imports JAX, for a command that draws. Its import of matplotlib (0.3-0.5 s) then runs
    while this process imports JAX, on the core that import leaves idle. Nothing where a fork is
    not safe (:func:`_can_fork`); :func:`end_early` ends a worker no :class:`Figures` took."""
    if not _EARLY and _can_fork():
        _EARLY.append(_fork())


def end_early() -> None:
    """Kill the worker of :func:`fork_early` if no :class:`Figures` took it (the command failed
    first, or draws nothing)."""
    while _EARLY:
        _kill(*_EARLY.pop())


def _kill(process, jobs, results) -> None:
    """End a worker and its second at once: nothing is drawn after this."""
    with contextlib.suppress(OSError):
        os.killpg(process.pid, signal.SIGKILL)
    process.kill()
    process.join()
    jobs.cancel_join_thread()
    jobs.close()
    results.close()


class Figures:
    """Figures of :mod:`gdmp_jax.plots` drawn by worker processes where they can be forked.

    Use it as a context manager, entered before the command computes anything: the first worker
    is forked then (or the one :func:`fork_early` forked is taken), and both are ended on leaving
    (killed if an exception leaves the block).

    Parameters
    ----------
    worker : False where nothing will be drawn: no worker is forked, a figure is drawn here.
    """

    def __init__(self, worker: bool = True):
        self._count, self._done = 0, {}
        self._process = self._results = self._jobs = None
        if not worker:
            end_early()
        elif _EARLY:  # forked at the command's start (fork_early)
            self._process, self._jobs, self._results = _EARLY.pop()
        elif _can_fork():
            self._process, self._jobs, self._results = _fork()

    def draw(self, name: str, *args, **kwargs) -> None:
        """Draw ``gdmp_jax.plots.<name>(*args, **kwargs)``; its file name comes with :meth:`files`."""
        job = (name, _host(args), _host(kwargs))
        if self._process is None:
            self._done[self._count] = _draw(job)
        else:
            self._jobs.put((self._count, job))
        self._count += 1

    def files(self) -> list[str]:
        """The names of the figures asked for so far, in that order (waits for the workers)."""
        while len(self._done) < self._count:
            try:
                index, ok, value = self._results.recv()
            except EOFError:
                raise RuntimeError("the figure workers ended before drawing every figure") from None
            if not ok:
                raise value
            self._done[index] = value
        return [self._done[k] for k in range(self._count)]

    def __enter__(self):
        return self

    def __exit__(self, kind, *rest) -> None:
        if self._process is None:
            return
        if kind is not None:  # interrupted or failed: no figure is drawn after the command has ended
            _kill(self._process, self._jobs, self._results)
            return
        self._jobs.put(None)
        self._jobs.put(None)
        self._process.join()
        self._jobs.close()
        self._jobs.join_thread()  # its feeder thread ended: a later Figures may fork again
        self._results.close()
