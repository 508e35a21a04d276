"""The engines that run batches of closed loops, and what each supports.

========= ============================================= ======= ======= ========= ========
engine    runs                                          robots  guides  gradient  compiles
========= ============================================= ======= ======= ========= ========
scan      ``jax.vmap`` of :func:`gdmp_jax.loop.scan.run` any     any     yes       anywhere
fused     :func:`gdmp_jax.loop.fused.fused_loops`        ideal   GDMP    no        CUDA GPU
========= ============================================= ======= ======= ========= ========

Both run float32 and float64. The fused kernel returns metrics only (no trajectories) and runs
elsewhere than on a GPU in Pallas' interpreter (slow). :func:`choose` picks an engine for a
request (``"auto"``: the first, in :data:`NAMES` order of preference, that supports it and
compiles on the default backend); :meth:`Engine.batched` builds ``params -> LoopMetrics`` over
a batch of checked parameters.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax

from gdmp_jax import programs
from gdmp_jax.loop.fused import fused_available, fused_loops
from gdmp_jax.loop.params import LoopConfig
from gdmp_jax.loop.scan import run
from gdmp_jax.path import GeometricPath

__all__ = ["Engine", "ENGINES", "NAMES", "get_engine", "choose"]


class Engine(NamedTuple):
    """An engine of closed loops and what it supports.

    Attributes
    ----------
    name : its name. robots : names of the robots it runs (``robot.name``; None: any robot
        model, ``robot=None`` being the ideal one). guides : whether it runs other guides than the
        GDMP's. record : whether it records trajectories. gradient : whether reverse mode runs
        through it. dtypes : the dtypes it runs. shards : whether its batch may be split over
        the local devices (:func:`gdmp_jax.sharding.shard_batch`). compiles : ``() -> bool``,
        whether it compiles for the default backend. build : ``(path, config, robot, guide) ->
        (params -> LoopMetrics)`` over a leading batch axis, the parameters not checked again.
    """

    name: str
    robots: tuple[str, ...] | None
    guides: bool
    record: bool
    gradient: bool
    dtypes: tuple[str, ...]
    shards: bool
    compiles: Callable[[], bool]
    build: Callable

    def refuses(self, robot=None, guide=None, config: LoopConfig = LoopConfig(), dtype="float64",
                gradient: bool = False) -> str | None:
        """Why this engine cannot run the request (None: it can)."""
        if self.robots is not None and robot is not None and getattr(robot, "name", None) not in self.robots:
            return f"it runs the {' or '.join(self.robots)} robot only"
        if guide is not None and not self.guides:
            return "it runs the GDMP's own guide only"
        if config.record and not self.record:
            return "it records no trajectories"
        if str(jax.numpy.dtype(dtype)) not in self.dtypes:
            return f"it runs {', '.join(self.dtypes)} only"
        if gradient and not self.gradient:
            return "it has no reverse mode"
        return None

    def batched(self, path: GeometricPath, config: LoopConfig, robot=None, guide=None) -> Callable:
        """``params -> LoopMetrics`` over a batch of loops of ``path`` (see ``build``)."""
        return self.build(path, config, robot, guide)


_SCANS: dict = {}


def _scan_loops(path: GeometricPath, config: LoopConfig, robot, guide) -> Callable:
    """The scan vmapped, one function object per ``(path, config, robot, guide)``, so that a
    sweep that repeats traces and compiles once. The path stays a constant of the function (as
    an argument, XLA's GPU algebraic simplifier fails on the float32 loop: docs/known-issues.md),
    so the cache holds the path it was built for and checks identity; it keeps the last 16."""
    key = (id(path), config, id(robot), id(guide))
    entry = _SCANS.get(key)
    if entry is None or entry[0] is not path or entry[1] is not robot or entry[2] is not guide:
        loops = programs.jit(jax.vmap(lambda p: run(path, p, config, robot=robot, guide=guide)._replace(trajectory=None)))
        entry = _SCANS[key] = (path, robot, guide, loops)
        while len(_SCANS) > 16:
            _SCANS.pop(next(iter(_SCANS)))
    return entry[3]


#: The engines, in order of preference for ``"auto"``.
ENGINES = {
    "fused": Engine(name="fused", robots=("ideal",), guides=False, record=False, gradient=False,
                    dtypes=("float32", "float64"), shards=False, compiles=fused_available,
                    build=lambda path, config, robot, guide: fused_loops(path, config)),
    "scan": Engine(name="scan", robots=None, guides=True, record=True, gradient=True, dtypes=("float32", "float64"),
                   shards=True, compiles=lambda: True, build=_scan_loops),
}
NAMES = tuple(ENGINES)


def get_engine(name: str) -> Engine:
    """The engine called ``name`` (one of :data:`NAMES`)."""
    if name not in ENGINES:
        raise ValueError(f"unknown engine {name!r}; use one of {NAMES}")
    return ENGINES[name]


def choose(engine: str = "auto", robot=None, guide=None, config: LoopConfig = LoopConfig(), dtype="float64",
           gradient: bool = False) -> Engine:
    """The engine for a request (see :meth:`Engine.refuses`): ``engine`` itself if it supports it,
    else ``ValueError``; for ``"auto"`` the first of :data:`ENGINES` that supports it and compiles
    for the default backend."""
    request = dict(robot=robot, guide=guide, config=config, dtype=dtype, gradient=gradient)
    if engine == "auto":
        return next(e for e in ENGINES.values() if e.compiles() and e.refuses(**request) is None)
    if engine not in ENGINES:
        raise ValueError(f"engine must be 'auto' or one of {NAMES}, got {engine!r}")
    reason = ENGINES[engine].refuses(**request)
    if reason is not None:
        raise ValueError(f"engine={engine!r} cannot run this request: {reason}; engine='scan' runs any robot "
                         "model, any guide and LoopConfig(record=True)")
    return ENGINES[engine]
