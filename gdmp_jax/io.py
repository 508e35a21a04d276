"""Demonstration files and model files.

Demonstrations
--------------
- CSV: optional header line; first column time [s], then x, y, z, optionally qw, qx, qy, qz.
- NPY: an ``(N, 4)`` or ``(N, 8)`` array with the same columns.
- MAT (``scipy.io.loadmat``): variables ``t`` (N,) and ``y`` (N, 3|7), or one ``(N, 4|8)``
  matrix under any name.

Models
------
A fitted GDMP is saved as a NumPy ``.npz`` archive: the arrays of the
:class:`~gdmp_jax.path.GeometricPath` and of the :class:`~gdmp_jax.sampling.SpatialSamples`
(so the original timing law can be replayed), with ``delta`` and a format version; a model
with joint data also stores the Panda joint path ``q*(s)`` (``joint_*`` arrays, eq. 26). Arrays
are stored as they are, so loading gives back the same bits.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from gdmp_jax.basis import RBFBasis
from gdmp_jax.path import GeometricPath, fit_path
from gdmp_jax.sampling import SpatialSamples, spatial_sampling

__all__ = ["GDMPModel", "load_demo", "fit_model", "save_model", "load_model", "with_joint_path"]

MODEL_FORMAT = 1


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


def _path_arrays(prefix: str, path: GeometricPath) -> dict:
    return {f"{prefix}weights": path.weights, f"{prefix}centres": path.basis.centres, f"{prefix}widths": path.basis.widths,
            f"{prefix}s_f": path.s_f, f"{prefix}start": path.start, f"{prefix}goal": path.goal}


def _path_from(prefix: str, j: dict) -> GeometricPath:
    return GeometricPath(weights=j[f"{prefix}weights"], basis=RBFBasis(centres=j[f"{prefix}centres"], widths=j[f"{prefix}widths"]),
                         s_f=j[f"{prefix}s_f"], start=j[f"{prefix}start"], goal=j[f"{prefix}goal"])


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


def save_model(filename: str | os.PathLike, model: GDMPModel) -> None:
    """Write ``model`` to an ``.npz`` file (see the module docstring)."""
    smp = model.samples
    arrays = {
        "format": np.array(MODEL_FORMAT),
        "delta": np.array(model.delta),
        **_path_arrays("", model.path),
        **({} if model.joints is None else _path_arrays("joint_", model.joints)),
        "samples_s": smp.s,
        "samples_y": smp.y,
        "samples_t": smp.t,
        "samples_count": smp.count,
        "samples_overflow": smp.overflow,
    }
    with open(filename, "wb") as fh:
        np.savez(fh, **{k: np.asarray(v) for k, v in arrays.items()})


def load_model(filename: str | os.PathLike) -> GDMPModel:
    """Read a model written by :func:`save_model`.

    Raises
    ------
    ValueError
        The file is missing, not an ``.npz`` archive, or lacks a field.
    """
    name = os.fspath(filename)
    try:
        with np.load(name, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"model file {name!r} cannot be read: {exc}") from exc
    try:
        if int(arrays["format"]) != MODEL_FORMAT:
            raise ValueError(f"model file {name!r} has format {int(arrays['format'])}, expected {MODEL_FORMAT}")
        j = {k: jnp.asarray(v) for k, v in arrays.items()}
        path = _path_from("", j)
        joints = _path_from("joint_", j) if "joint_weights" in j else None
        samples = SpatialSamples(
            s=j["samples_s"], y=j["samples_y"], t=j["samples_t"], count=j["samples_count"], overflow=j["samples_overflow"]
        )
    except KeyError as exc:
        raise ValueError(f"model file {name!r} lacks the field {exc.args[0]!r}") from exc
    return GDMPModel(path=path, samples=samples, delta=float(arrays["delta"]), joints=joints)
