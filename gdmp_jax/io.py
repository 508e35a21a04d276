"""Demonstration files and model files.

Demonstrations
--------------
- CSV: optional header line; first column time [s], then x, y, z, optionally qw, qx, qy, qz.
- NPY: an ``(N, 4)`` or ``(N, 8)`` array with the same columns.
- MAT (``scipy.io.loadmat``): variables ``t`` (N,) and ``y`` (N, 3|7), or one ``(N, 4|8)``
  matrix under any name.

Models
------
A fitted primitive of any registered method (:mod:`gdmp_jax.primitives`) is saved as a NumPy
``.npz`` archive: ``format``, ``method`` and one array per leaf of its parameters. For a GDMP
those are the :class:`~gdmp_jax.path.GeometricPath`, the :class:`~gdmp_jax.sampling.SpatialSamples`
(so the original timing law can be replayed), ``delta`` and, with joint data, the Panda joint
path ``q*(s)`` (eq. 26). Arrays are stored as they are, so loading gives back the same bits.
"""

from __future__ import annotations

import os
import types
import typing
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from gdmp_jax._files import atomic_write
from gdmp_jax.path import GeometricPath, fit_path
from gdmp_jax.sampling import SpatialSamples, spatial_sampling

__all__ = ["GDMPModel", "load_demo", "fit_model", "save_model", "load_model", "save_primitive", "load_primitive", "with_joint_path"]

#: Version 2: every method's parameters under ``params/``, with ``method`` recorded.
MODEL_FORMAT = 2


class GDMPModel(NamedTuple):
    """A fitted GDMP: its path, the spatial samples it was fitted to, ``delta``, and optionally
    the Panda joint path ``q*(s)`` (:func:`with_joint_path`)."""

    path: GeometricPath
    samples: SpatialSamples
    delta: float
    joints: GeometricPath | None = None


def with_joint_path(model: GDMPModel) -> GDMPModel:
    """``model`` with the Panda joint path ``q*(s)`` added (IK at the spatial samples, eq. 26)."""
    from gdmp_jax.robot.panda import fit_joint_path

    return model._replace(joints=fit_joint_path(model.samples, model.path))


def _split_columns(name: str, table: np.ndarray):
    if table.ndim != 2 or table.shape[1] not in (4, 8):
        raise ValueError(
            f"{name}: expected columns t, x, y, z [, qw, qx, qy, qz] (4 or 8 columns), got shape {table.shape}"
        )
    return table[:, 0], table[:, 1:]


def load_demo(filename: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a demonstration file (CSV, NPY or MAT; see the module docstring).

    Returns
    -------
    t : (N,) times. y : (N, 3) or (N, 7) positions [and quaternions].

    Raises
    ------
    ValueError
        The file is missing, unreadable, or not of the expected layout.
    """
    name = os.fspath(filename)
    ext = os.path.splitext(name)[1].lower()
    if not os.path.isfile(name):
        raise ValueError(f"demo file {name!r} does not exist")
    try:
        if ext == ".csv":
            with open(name, encoding="utf-8") as fh:
                first = fh.readline()
            try:
                [float(v) for v in first.split(",")]
                has_header = False
            except ValueError:
                has_header = True
            table = np.loadtxt(name, delimiter=",", skiprows=int(has_header), ndmin=2)
        elif ext == ".npy":
            table = np.load(name, allow_pickle=False)
        elif ext == ".mat":
            from scipy.io import loadmat

            data = {k: v for k, v in loadmat(name).items() if not k.startswith("__")}
            if "t" in data and "y" in data:
                table = np.column_stack([np.ravel(data["t"]), np.asarray(data["y"], dtype=float)])
            elif len(data) == 1:
                table = np.asarray(next(iter(data.values())), dtype=float)
            else:
                raise ValueError(f"expected variables 't' and 'y' or a single matrix, found {sorted(data)}")
        else:
            raise ValueError(f"unknown extension {ext!r} (use .csv, .npy or .mat)")
    except ValueError as exc:
        raise ValueError(f"demo file {name!r} is malformed: {exc}") from exc
    except OSError as exc:
        raise ValueError(f"demo file {name!r} cannot be read: {exc}") from exc
    return _split_columns(f"demo file {name!r}", np.asarray(table, dtype=float))


def fit_model(t, y, delta: float, n_basis: int = 22, append_last: bool = False) -> GDMPModel:
    """Spatial sampling (Alg. 1) of the position columns, then the path fit (eq. 10-11).

    A 7-column ``y`` is position plus a quaternion, slerp-interpolated at the sample times;
    the path is fitted to the positions.
    """
    y = np.asarray(y, dtype=float)
    samples = spatial_sampling(t, y, delta, quaternion=y.shape[-1] == 7, append_last=append_last)
    position = samples._replace(y=samples.y[..., :3])
    return GDMPModel(path=fit_path(position, n_basis), samples=samples, delta=float(delta))


def _to_arrays(prefix: str, value, out: dict) -> dict:
    """Flatten a NamedTuple of arrays (nested, ``None`` fields skipped) into ``{prefix/field: array}``."""
    if value is None:
        return out
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        for name in value._fields:
            _to_arrays(f"{prefix}/{name}", getattr(value, name), out)
    else:
        out[prefix] = np.asarray(value)
    return out


def _from_arrays(prefix: str, kind, arrays: dict):
    """Rebuild a value of type ``kind`` (a NamedTuple class, possibly optional) from ``arrays``."""
    optional = typing.get_origin(kind) in (typing.Union, types.UnionType)
    if optional:
        kind = next(k for k in typing.get_args(kind) if k is not type(None))
    if isinstance(kind, type) and issubclass(kind, tuple) and hasattr(kind, "_fields"):
        if optional and not any(k.startswith(prefix + "/") for k in arrays):
            return None
        hints = typing.get_type_hints(kind)
        return kind(**{name: _from_arrays(f"{prefix}/{name}", hints[name], arrays) for name in kind._fields})
    if prefix not in arrays:
        raise KeyError(prefix)
    value = arrays[prefix]
    return float(value) if kind is float else jnp.asarray(value)


def save_primitive(filename: str | os.PathLike, method: str, params) -> None:
    """Write the fitted ``params`` of a registered primitive to an ``.npz`` file.

    The archive holds ``format`` (:data:`MODEL_FORMAT`), ``method`` and one array per leaf of
    ``params`` under ``params/<field>/...``; loading gives back the same bits. The file is
    written whole or not at all (:func:`gdmp_jax._files.atomic_write`).
    """
    from gdmp_jax.primitives import get

    get(method)  # an unknown method is a ValueError naming the known ones
    arrays = {"format": np.array(MODEL_FORMAT), "method": np.array(method), **_to_arrays("params", params, {})}
    with atomic_write(filename, "wb") as fh:
        np.savez(fh, **arrays)


def load_primitive(filename: str | os.PathLike):
    """Read a file written by :func:`save_primitive`: returns ``(method, params)``.

    Raises
    ------
    ValueError
        The file is missing, not an ``.npz`` archive, of another format version, of an unknown
        method, or lacks a field.
    """
    from gdmp_jax.primitives import get

    name = os.fspath(filename)
    try:
        with np.load(name, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as exc:
        raise ValueError(f"model file {name!r} cannot be read: {exc}") from exc
    try:
        version = int(arrays["format"])
        if version != MODEL_FORMAT:
            raise ValueError(f"model file {name!r} has format {version}, expected {MODEL_FORMAT}: fit it again")
        method = str(arrays["method"])
        params = _from_arrays("params", get(method).params_type, arrays)
    except KeyError as exc:
        raise ValueError(f"model file {name!r} lacks the field {exc.args[0]!r}") from exc
    return method, params


def save_model(filename: str | os.PathLike, model: GDMPModel) -> None:
    """Write a GDMP ``model`` to an ``.npz`` file (:func:`save_primitive` with method ``gdmp``)."""
    save_primitive(filename, "gdmp", model)


def load_model(filename: str | os.PathLike) -> GDMPModel:
    """Read a GDMP model written by :func:`save_model`.

    Raises
    ------
    ValueError
        As :func:`load_primitive`, or the file holds another method's model.
    """
    method, model = load_primitive(filename)
    if method != "gdmp":
        raise ValueError(f"model file {os.fspath(filename)!r} holds a {method!r} model, not a GDMP: use load_primitive")
    return model
