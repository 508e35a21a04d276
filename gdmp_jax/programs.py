"""Compiled programs kept across processes: ``jax.jit`` whose compiled program a new process
loads from disk instead of tracing, lowering and compiling the function again.

JAX's persistent compilation cache saves a program's XLA compilation, not its tracing and
lowering, which every new process repeats for every jitted function: 0.2-1 s for the closed
loop's gradient or the jerk-limited solver, most of a second ``gdmp`` call. :func:`jit` is
``jax.jit`` that, while :func:`use_directory` names a folder, traces and lowers each program on
its first call, compiles it and stores the executable there
(``jax.experimental.serialize_executable``), unless it holds what no stored program may (a host
callback: :func:`_stable_targets`); a later process loads that executable and calls it, with no
trace, no lowering and no look-up in the persistent cache (SciPy's import for the LAPACK kernels
and the lowering were 0.2 s of a ``gdmp margin``). The program is lowered as ``jax.jit`` lowers
it, not through ``jax.export``, whose serialised module and its call's second lowering cost
0.5 s of CPU on a first ``gdmp demo``. A program that calls LAPACK first gives XLA's kernels
their routines (:func:`gdmp_jax._lapack_routines.initialize`: lowering does that for a traced one). The executable to store is
compiled afresh, never taken from the persistent cache (:func:`_compile_afresh`): one loaded from
it serialises without its machine code. Off by default: the library
writes nothing until an entry point names a folder (the ``gdmp`` command line does, beside its
compilation cache; ``--no-cache`` keeps both off).

A stored program is found by a SHA-256 key of everything its trace depends on: the function's
module and name; the bytes of every file of this package; the versions of jax, jaxlib, numpy and
mujoco; ``jax_enable_x64`` and the default matmul precision; the backend, its device kind and,
the executable being machine code, the host's processor (:func:`_processor`); the XLA options
of :func:`cpu_options` (an entry point's: ``gdmp`` compiles at LLVM's level 1) and
``XLA_FLAGS`` (``gdmp`` adds :data:`~gdmp_jax.cli.SIZE_FLAGS` to most commands'); the static
arguments' values; the array arguments' tree structure, shapes, dtypes and weak types; and, for
a closure, the values it closes over (:func:`describe`: arrays by their bytes, functions by
their module, name and closure). A value that cannot be described so (an object known only by
its address) takes the plain ``jax.jit`` for that call, as do calls under a trace (inside
another ``jit``, ``vmap`` or ``grad``), runs over several devices or processes, and programs
that may not be stored. A file that does not load is made again.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import hashlib
import importlib.metadata
import inspect
import os
import pickle
import re
import tempfile
import threading
from collections.abc import Callable, Mapping

import jax
import numpy as np
from jax.experimental import serialize_executable

from gdmp_jax import _lapack_routines

__all__ = ["jit", "use_directory", "directory", "describe", "cpu_options"]

_DIRECTORY: list = [None]  # the folder of :func:`use_directory` (a list: no ``global`` statement)
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")
_DEPTH = 32  # how deep :func:`describe` follows closures and attributes
_PACKAGE = os.path.dirname(os.path.abspath(__file__))
_PROGRAMS: dict = {}  # key -> (compiled executable, output tree) loaded or made in this process
_JITTED: collections.OrderedDict = collections.OrderedDict()  # description -> its plain jax.jit (:meth:`jit._plain`)
_JITTED_KEPT = 64  # the most recent descriptions kept
_CPU_OPTIONS: list = [{}]  # the XLA options of :func:`cpu_options` (a list: no ``global`` statement)
#: A compiler option at its default value: it gives a stored program's compilation a persistent-cache key
#: of its own, which :func:`_compile_afresh` never writes, so that no compilation finds it there.
_OWN_KEY = {"xla_dump_large_constants": False}
_CACHE_HIT = "/jax/compilation_cache/cache_hits"  # JAX's monitoring event of a persistent-cache hit
_HITS = threading.local()  # this thread's hits while it compiles a program to store (:func:`_compile_afresh`)
_CUSTOM_CALL = re.compile(r"custom_call @([\w.]+)")  # a custom call's target in StableHLO's text ...
_CALL_TARGET = re.compile(r'call_target_name = "([^"]+)"')  # ... and in its generic form


class Uncacheable(Exception):
    """A value :func:`describe` cannot render deterministically."""


def use_directory(folder: str | None) -> None:
    """Store and load compiled programs in ``folder`` (made when first written); ``None``: off.

    A setting of the process for entry points (the ``gdmp`` command line); the library never
    calls it."""
    _DIRECTORY[0] = None if folder is None else os.path.abspath(folder)


def directory() -> str | None:
    """The folder of :func:`use_directory`, or None (off, the default)."""
    return _DIRECTORY[0]


def describe(value, depth: int = _DEPTH) -> str:
    """A deterministic text of ``value`` for a program's key; :class:`Uncacheable` if none.

    Scalars and strings by ``repr``; NumPy and concrete JAX arrays by dtype, shape and the
    SHA-256 of their bytes; tuples, lists, dicts, NamedTuples and dataclasses by their items;
    functions and classes by module and qualified name (functions also by their code, their
    source file outside this package, defaults and closure cells); ``functools.partial`` by its parts; other pytrees by structure and leaves;
    other objects by their type and attributes (``vars``)."""
    if depth < 0:
        raise Uncacheable("nested too deeply")
    inner = functools.partial(describe, depth=depth - 1)
    if value is None or isinstance(value, (bool, int, float, complex, str, bytes, np.dtype, np.generic)):
        return f"{type(value).__name__}:{value!r}"
    if isinstance(value, jax.core.Tracer):
        raise Uncacheable("a traced value")
    if isinstance(value, (np.ndarray, jax.Array)):
        array = np.ascontiguousarray(value)
        return f"array({array.dtype},{array.shape},{hashlib.sha256(array.tobytes()).hexdigest()})"
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        return f"{_name(type(value))}({','.join(f'{k}={inner(getattr(value, k))}' for k in value._fields)})"
    if isinstance(value, (tuple, list)):
        return f"{type(value).__name__}[{','.join(map(inner, value))}]"
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{inner(k)}:{inner(v)}" for k, v in sorted(value.items(), key=lambda kv: repr(kv[0]))) + "}"
    if isinstance(value, functools.partial):
        return f"partial({inner(value.func)},{inner(value.args)},{inner(value.keywords)})"
    if inspect.isfunction(value):
        cells = [cell.cell_contents for cell in value.__closure__ or ()]
        return (f"function:{_name(value)}:{_code(value.__code__)}:{_source(value.__code__.co_filename)}("
                f"{inner(value.__defaults__)},{inner(value.__kwdefaults__)},{inner(cells)})")
    if inspect.ismodule(value):
        return f"module:{value.__name__}:{_source(getattr(value, '__file__', None) or '')}"
    if type(value).__module__ == "typing":  # an annotation, e.g. Union[...]
        return f"typing:{value!r}"
    if type(value) is object:  # a sentinel (jax.vmap's function closes over one): no state but its type
        return "object"
    if isinstance(value, np.ufunc):
        return f"ufunc:{value.__name__}"
    if inspect.isclass(value) or inspect.isbuiltin(value) or inspect.ismethoddescriptor(value):
        return f"{type(value).__name__}:{_name(value)}"
    if inspect.ismethod(value):
        return f"method:{_name(value.__func__)}({inner(value.__self__)})"
    if dataclasses.is_dataclass(value):
        return f"{_name(type(value))}({','.join(f'{f.name}={inner(getattr(value, f.name))}' for f in dataclasses.fields(value))})"
    if isinstance(value, jit):
        return f"program:{inner(value._fun)}:{inner(value._static)}:{inner(value._constants)}"
    leaves, tree = jax.tree_util.tree_flatten(value)
    if tree.num_nodes > 1:
        return f"tree:{_checked(str(tree))}[{','.join(map(inner, leaves))}]"
    if hasattr(value, "__dict__") and not callable(value):  # a callable object's state may lie elsewhere
        return f"{_name(type(value))}{inner(vars(value))}"
    raise Uncacheable(f"a {type(value).__name__}")


def _code(code) -> str:
    """The SHA-256 of a code object's bytecode, line, names and constants (nested code objects
    alike): two lambdas of one function share a qualified name, not a body."""
    consts = [_code(c) if inspect.iscode(c) else f"{type(c).__name__}:{c!r}" for c in code.co_consts]
    text = f"{code.co_code.hex()}|{code.co_firstlineno}|{code.co_names}|{_checked(repr(consts))}"
    return hashlib.sha256(text.encode()).hexdigest()


@functools.cache
def _source(filename: str) -> str:
    """The SHA-256 of a function's source file outside this package (whose files the key
    holds already), so that editing the module of a function given to a program changes its key."""
    if os.path.abspath(filename).startswith(_PACKAGE + os.sep) or not os.path.isfile(filename):
        return ""
    with open(filename, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def _name(obj) -> str:
    return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', getattr(obj, '__name__', '?'))}"


def _checked(text: str) -> str:
    if _ADDRESS.search(text):
        raise Uncacheable("a value known by its address")
    return text


@functools.cache
def _versions(package_root: str) -> str:
    """The bytes of this package's files and the versions of what traces into its programs."""
    digest = hashlib.sha256()
    for folder, subfolders, files in sorted(os.walk(package_root)):
        subfolders[:] = sorted(d for d in subfolders if d != "__pycache__")
        for file in sorted(files):
            if not file.endswith((".pyc", ".pyo")):
                with open(os.path.join(folder, file), "rb") as fh:
                    digest.update(file.encode() + b"\0" + fh.read())
    versions = []
    for package in ("jax", "jaxlib", "numpy", "mujoco", "mujoco-core", "mujoco-mjx"):  # mujoco 4: mujoco-core
        try:
            versions.append(f"{package}={importlib.metadata.version(package)}")
        except importlib.metadata.PackageNotFoundError:
            versions.append(f"{package}=none")
    return digest.hexdigest() + ";" + ";".join(versions)


def _environment() -> str:
    device = jax.local_devices()[0]  # the backend has started: it has read XLA_FLAGS
    return (f"{_versions(_PACKAGE)};x64={jax.config.jax_enable_x64};"
            f"precision={jax.config.jax_default_matmul_precision};{device.platform};{device.device_kind};"
            f"{_processor()};{_xla_flags()}")


@functools.cache
def _xla_flags() -> str:
    """``XLA_FLAGS`` as the backend read them when it started (before the first key; a change
    after that has no effect on the compiler, nor on the key): they change the executables
    (``gdmp``'s :data:`~gdmp_jax.cli.SIZE_FLAGS`)."""
    return os.environ.get("XLA_FLAGS", "")


@functools.cache
def _processor() -> str:
    """The host's processor: its model and instruction-set flags (``/proc/cpuinfo``), else what
    :mod:`platform` knows. An executable compiled for one processor may not run on another (a
    folder shared by a cluster's nodes holds one program per kind of node)."""
    import platform

    try:
        with open("/proc/cpuinfo") as fh:
            lines = fh.read().splitlines()
    except OSError:
        lines = []
    wanted = [line for line in lines if line.split(":")[0].strip() in ("model name", "flags")]
    text = "\n".join(sorted(set(wanted))) or f"{platform.machine()} {platform.processor()}"
    return hashlib.sha256(text.encode()).hexdigest()


class jit:  # noqa: N801  (named as the function it stands in for)
    """``jax.jit(fun, static_argnames=...)`` whose programs are stored while :func:`use_directory`
    names a folder (see the module's text); use it as ``jax.jit``, also as a decorator.

    Parameters
    ----------
    fun : the function, of pytrees of arrays and of the static arguments.
    static_argnames : names of its static (hashable) arguments.
    constants : what else ``fun`` depends on, part of the key (its closure cells, defaults and
        ``functools.partial`` arguments are already, by :func:`describe`).
    """

    def __init__(self, fun: Callable | None = None, *, static_argnames=(), constants=None):
        self._static = (static_argnames,) if isinstance(static_argnames, str) else tuple(static_argnames)
        self._constants = constants
        if fun is not None:
            self._wrap(fun)

    def _wrap(self, fun):
        self._fun = fun
        self._signature = inspect.signature(fun)
        self._jitted = self._identity_text = None  # resolved at the first call
        functools.update_wrapper(self, fun)
        return self

    def _identity(self) -> str | None:
        """:func:`describe` of the function, its static names and ``constants``, once per object
        (as ``jax.jit`` traces once); None where it cannot be described."""
        if self._identity_text is None:
            try:
                self._identity_text = "\n".join([describe(self._fun), describe(self._static), describe(self._constants)])
            except Uncacheable:
                self._identity_text = ""
        return self._identity_text or None

    def _plain(self):
        """The plain ``jax.jit``, one per description and :func:`cpu_options` in the process: a
        function built anew for each call (a rollout's, of the primitive and the timing law it is
        given) compiles once for every call that describes it alike, not on every call."""
        options = _options()
        if self._jitted is None or self._jitted[0] != options:
            identity = self._identity()
            described = identity + "\n" + repr(options) if identity else None
            jitted = _JITTED.get(described) if described else None
            if jitted is None:
                jitted = jax.jit(self._fun, static_argnames=self._static, compiler_options=options or None)
                if described:
                    _JITTED[described] = jitted
                    while len(_JITTED) > _JITTED_KEPT:
                        _JITTED.popitem(last=False)
            self._jitted = (options, jitted)
        return self._jitted[1]

    def __call__(self, *args, **kwargs):
        if not hasattr(self, "_fun"):  # ``@jit(static_argnames=...)``: the decorator's call
            return self._wrap(*args)
        folder = directory()
        if folder is None or jax.device_count() > 1 or jax.process_count() > 1:
            return self._plain()(*args, **kwargs)
        bound = self._signature.bind(*args, **kwargs)
        static = {k: v for k, v in bound.arguments.items() if k in self._static}
        dynamic = {k: v for k, v in bound.arguments.items() if k not in self._static}
        leaves, tree = jax.tree_util.tree_flatten(dynamic)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return self._plain()(*args, **kwargs)
        try:
            key = self._key(static, leaves, tree)
        except Uncacheable:
            return self._plain()(*args, **kwargs)
        program = _PROGRAMS.get(key) or self._load(folder, key)
        if program is None:
            program = self._make(folder, key, static, leaves, tree)
            if program is None:
                return self._plain()(*args, **kwargs)
        compiled, out_tree = program
        return jax.tree_util.tree_unflatten(out_tree, compiled(*_committed(leaves)))

    def __getattr__(self, name):  # ``lower``, ``trace``, ``eval_shape``, ... of the plain jit
        if name.startswith("__") or "_fun" not in self.__dict__:
            raise AttributeError(name)
        return getattr(self._plain(), name)

    def _key(self, static: dict, leaves: list, tree) -> str:
        identity = self._identity()
        if identity is None:
            raise Uncacheable("the function or its constants")
        avals = ",".join(str(jax.typeof(x)) for x in leaves)
        text = "\n".join([_environment(), identity, describe(static), _checked(str(tree)), avals, repr(_options())])
        return hashlib.sha256(text.encode()).hexdigest()

    def _load(self, folder: str, key: str):
        path = os.path.join(folder, key + ".program")
        if not os.path.exists(path):
            return None
        try:
            with open(path, "rb") as fh:
                stored = pickle.load(fh)
            if stored["lapack"]:
                _lapack_routines.initialize()
            compiled = serialize_executable.deserialize_and_load(stored["executable"], stored["in_tree"],
                                                                 stored["flat_out_tree"])
        except Exception:  # written by another version, or cut short: make it again
            return None
        _PROGRAMS[key] = (compiled, stored["out_tree"])
        return _PROGRAMS[key]

    def _make(self, folder: str, key: str, static: dict, leaves: list, tree):
        """Trace, lower and compile the program, keep it and store its executable; None where it
        may not be stored (a custom call outside :func:`_stable_targets`) or fails."""
        out_trees = []

        def flat(*values):
            arguments = {**jax.tree_util.tree_unflatten(tree, values), **static}
            ordered = {k: arguments[k] for k in self._signature.parameters if k in arguments}
            bound = inspect.BoundArguments(self._signature, ordered)  # positional ones passed by position
            out = self._fun(*bound.args, **bound.kwargs)
            out_leaves, out_tree = jax.tree_util.tree_flatten(out)
            out_trees.append(out_tree)
            return out_leaves

        specs = [jax.ShapeDtypeStruct(np.shape(x), jax.typeof(x).dtype, weak_type=jax.typeof(x).weak_type) for x in leaves]
        try:
            lowered = jax.jit(flat).lower(*specs)
            targets = _custom_calls(lowered.as_text())
            if not targets <= _stable_targets():  # no stored program may hold a host callback
                return None
            compiled, fresh = _compile_afresh(lowered, _options())
            if not fresh:  # its serialisation would not run: use it in this process only
                _PROGRAMS[key] = (compiled, out_trees[-1])
                return _PROGRAMS[key]
            executable, in_tree, flat_out_tree = serialize_executable.serialize(compiled)
            blob = pickle.dumps({"executable": executable, "in_tree": in_tree, "flat_out_tree": flat_out_tree,
                                 "out_tree": out_trees[-1], "lapack": any(t.startswith("lapack_") for t in targets)})
        except Exception:
            return None
        _PROGRAMS[key] = (compiled, out_trees[-1])
        _store(os.path.join(folder, key + ".program"), blob)
        return _PROGRAMS[key]


def _custom_calls(text: str) -> set:
    """The custom-call targets of a lowered program's text."""
    return set(_CUSTOM_CALL.findall(text)) | set(_CALL_TARGET.findall(text))


@functools.cache
def _stable_targets() -> frozenset:
    """The custom calls a stored program may hold: those ``jax.export`` serialises, its private
    list of targets with a compatibility guarantee (LAPACK's kernels, sharding annotations); never
    a host callback or a TensorFlow function, which live in the process that traced them. Where
    the list is gone, none (programs with custom calls then take the plain ``jax.jit``)."""
    try:
        from jax._src.export import _export

        stable = _export._CUSTOM_CALL_TARGETS_GUARANTEED_STABLE
    except (ImportError, AttributeError):
        stable = ()
    return frozenset(t for t in stable if "callback" not in t and not t.startswith("tf."))


def _compile_afresh(lowered, options: dict):
    """``lowered.compile()`` with the XLA ``options`` that neither reads nor writes JAX's persistent
    cache, and whether it did so (False: a hit after all, where the private switch below is gone).

    An executable loaded from that cache serialises without its machine code: a later process that
    loads the file fails with ``NOT_FOUND: Function ... not found`` (jax 0.10.1; the first call
    after any edit of the package, which changes every key but few programs, stored such files).
    :data:`_OWN_KEY` keys the compilation apart from any plain ``jax.jit``, and this thread's
    ``jax_persistent_cache_min_compile_time_secs`` is infinite meanwhile, so it is never written.
    """
    _listen()
    try:
        from jax._src import config as jax_config  # private: the thread's own setting

        no_write = jax_config.persistent_cache_min_compile_time_secs(float("inf"))
    except (ImportError, AttributeError, TypeError):
        no_write = contextlib.nullcontext()
    _HITS.count, _HITS.counting = 0, True
    try:
        with no_write:
            compiled = lowered.compile(compiler_options={**_OWN_KEY, **options})
    finally:
        _HITS.counting = False
    return compiled, _HITS.count == 0


@contextlib.contextmanager
def cpu_options(options: Mapping[str, object]):
    """Compile the programs of :func:`jit` that run on the CPU with the XLA compiler ``options``
    while the block runs (in every thread), stored or not; an entry point's setting for its
    process (``gdmp``: :data:`gdmp_jax.cli.CPU_OPTIONS`), the library sets none. The options are
    part of a program's key, and the previous ones come back after the block.
    """
    previous = _CPU_OPTIONS[0]
    _CPU_OPTIONS[0] = dict(options)
    try:
        yield
    finally:
        _CPU_OPTIONS[0] = previous


def _options() -> dict:
    """The XLA options of :func:`cpu_options` for a program called now: none under a trace (the
    outer program's hold there, and JAX refuses them on a nested ``jit``) or off the CPU."""
    if not _CPU_OPTIONS[0] or not _top_level():
        return {}
    return _CPU_OPTIONS[0] if jax.local_devices()[0].platform == "cpu" else {}


def _top_level() -> bool:
    """Whether no trace is running (a private function of JAX: where it is gone, False, and
    :func:`cpu_options` has no effect)."""
    try:
        from jax._src import core

        return bool(core.trace_state_clean())
    except (ImportError, AttributeError):
        return False


@functools.cache
def _listen() -> None:
    """Register :func:`_count_hit` with JAX's monitoring, once a process (twice at worst, in a race:
    a hit then counts twice, still not zero)."""
    jax.monitoring.register_event_listener(_count_hit)


def _count_hit(event: str, **kwargs) -> None:
    """JAX's monitoring listener: count a persistent-cache hit of a thread in :func:`_compile_afresh`."""
    if event == _CACHE_HIT and getattr(_HITS, "counting", False):
        _HITS.count += 1


def _committed(leaves: list) -> list:
    """The arguments as arrays committed to the one device: JAX compiles a program anew for every
    mix of committed (computed) and uncommitted (NumPy, Python) arguments, so a rollout for a goal
    given as a NumPy array compiled again (0.4 s; from the persistent cache, 0.05 s)."""
    device = jax.local_devices()[0]
    return [x if isinstance(x, jax.Array) and x.committed else jax.device_put(x, device) for x in leaves]


def _store(path: str, blob: bytes) -> None:
    """Write ``blob`` to ``path`` whole or not at all; a read-only or full disk costs the stored
    program, not the call."""
    temporary = None
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=os.path.dirname(path), prefix="." + os.path.basename(path), suffix=".tmp")
        with os.fdopen(handle, "wb") as fh:
            fh.write(blob)
        os.replace(temporary, path)
    except OSError:
        pass
    finally:  # no fragment, also after Ctrl-C
        if temporary is not None:
            with contextlib.suppress(OSError):
                os.remove(temporary)
