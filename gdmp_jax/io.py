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
import warnings
import zipfile
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from gdmp_jax._files import atomic_write
from gdmp_jax.orientation import OrientationPath, fit_orientation
from gdmp_jax.path import GeometricPath, fit_path
from gdmp_jax.sampling import SpatialSamples, spatial_sampling

__all__ = ["GDMPModel", "load_demo", "fit_model", "save_model", "load_model", "save_primitive", "load_primitive", "with_joint_path"]

#: Version 2: every method's parameters under ``params/``, with ``method`` recorded.
MODEL_FORMAT = 2

#: The band of the fitted path's speed ``||y*'(s)||`` (1 for an exact arc-length path) outside
#: which :func:`fit_model` warns: the fit then bends the arc length (too few or too many RBFs).
SPEED_BAND = (0.5, 2.0)


class GDMPModel(NamedTuple):
    """A fitted GDMP: its path, the spatial samples it was fitted to, ``delta``, optionally the
    Panda joint path ``q*(s)`` (:func:`with_joint_path`) and, for a demonstration with
    quaternion columns, the orientation path ``R*(s)`` (:mod:`gdmp_jax.orientation`)."""

    path: GeometricPath
    samples: SpatialSamples
    delta: float
    joints: GeometricPath | None = None
    orientation: OrientationPath | None = None


def with_joint_path(model: GDMPModel) -> GDMPModel:
    """``model`` with the Panda joint path ``q*(s)`` added (IK at the spatial samples, eq. 26,
    following ``R*(s)`` when the model has an orientation)."""
    from gdmp_jax.robot.panda import fit_joint_path

    return model._replace(joints=fit_joint_path(model.samples, model.path, orientation=model.orientation))


def _split_columns(name: str, table: np.ndarray):
    if table.ndim != 2 or table.shape[1] not in (4, 8):
        raise ValueError(
            f"cannot read {name}: expected columns t, x, y, z [, qw, qx, qy, qz] (4 or 8 columns), got shape {table.shape}"
        )
    return table[:, 0], table[:, 1:]


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _read_csv(name: str) -> np.ndarray:
    """The numeric table of a CSV file; line 1 is a header only when none of its cells is a number.

    A byte-order mark is dropped. A first line with numbers and empty or text cells is data with
    a bad cell, reported with its line and column, never skipped.
    """
    with open(name, encoding="utf-8-sig") as fh:
        lines = [(k, line.strip()) for k, line in enumerate(fh, start=1)]
    lines = [(k, line) for k, line in lines if line]
    if lines and not any(_is_number(cell) for cell in lines[0][1].split(",")):
        lines = lines[1:]
    if not lines:
        raise ValueError("no data rows")
    rows = []
    for k, line in lines:
        cells = line.split(",")
        for column, cell in enumerate(cells, start=1):
            if not _is_number(cell):
                raise ValueError(f"line {k}, column {column}: {cell.strip()!r} is not a number")
        if rows and len(cells) != len(rows[0]):
            raise ValueError(f"line {k} has {len(cells)} columns, the first data line {len(rows[0])}")
        rows.append([float(cell) for cell in cells])
    return np.asarray(rows)


def _numeric(value, what: str) -> np.ndarray:
    """``value`` as a float array; MAT structs, cells and strings are refused by name."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} is not a numeric matrix (a struct, cell or string?)") from None


def _reason(exc: ValueError) -> str:
    """NumPy's refusal of pickled data, said without suggesting ``allow_pickle``; else the message."""
    return "it holds pickled Python objects, which are never loaded" if "pickle" in str(exc) else str(exc)


def _require_file(name: str) -> None:
    if not os.path.isfile(name):
        raise ValueError(f"cannot read {name}: {'it is a folder' if os.path.isdir(name) else 'no such file'}")


def _load_npz(name: str) -> dict:
    """The arrays of an ``.npz`` archive; pickled objects are never loaded."""
    try:
        with np.load(name, allow_pickle=False) as data:
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise ValueError("not an .npz archive")
            arrays = {k: data[k] for k in data.files}
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise ValueError(f"cannot read {name}: {exc or type(exc).__name__}") from None
    except ValueError as exc:
        raise ValueError(f"cannot read {name}: {_reason(exc)}") from None
    stray = [k for k, v in arrays.items() if not isinstance(v, np.ndarray)]
    if stray:
        raise ValueError(f"cannot read {name}: the member {stray[0]!r} is not a NumPy array")
    return arrays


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
    if ext not in (".csv", ".npy", ".mat"):
        raise ValueError(f"cannot read {name}: unknown extension {ext!r} (use .csv, .npy or .mat)")
    _require_file(name)
    try:
        if ext == ".csv":
            table = _read_csv(name)
        elif ext == ".npy":
            table = _numeric(np.load(name, allow_pickle=False), "the array")
        else:
            from scipy.io import loadmat
            from scipy.io.matlab import MatReadError

            try:
                raw = loadmat(name)
            except MatReadError as exc:  # an empty or truncated MAT file; not a ValueError
                raise ValueError(str(exc)) from None
            data = {k: v for k, v in raw.items() if not k.startswith("__")}
            if "t" in data and "y" in data:
                table = np.column_stack([np.ravel(_numeric(data["t"], "'t'")), _numeric(data["y"], "'y'")])
            elif len(data) == 1:
                key, value = next(iter(data.items()))
                table = _numeric(value, repr(key))
            else:
                raise ValueError(f"expected variables 't' and 'y' or a single matrix, found {sorted(data)}")
    except ValueError as exc:
        raise ValueError(f"cannot read {name}: {_reason(exc)}") from None
    except (OSError, EOFError, UnicodeDecodeError, NotImplementedError) as exc:
        raise ValueError(f"cannot read {name}: {exc}") from None
    return _split_columns(name, table)


def fit_model(t, y, delta: float, n_basis: int = 22, append_last: bool = False) -> GDMPModel:
    """Spatial sampling (Alg. 1) of the position columns, then the path fit (eq. 10-11).

    A 7-column ``y`` is position plus a quaternion, slerp-interpolated at the sample times;
    the path is fitted to the positions and ``R*(s)`` to the quaternions
    (:func:`gdmp_jax.orientation.fit_orientation`, the same ``n_basis``). A fit whose speed ``||y*'(s)||`` leaves
    :data:`SPEED_BAND` gets a ``UserWarning`` with the numbers.
    """
    from gdmp_jax.path import fit_quality

    y = np.asarray(y, dtype=float)
    samples = spatial_sampling(t, y, delta, quaternion=y.shape[-1] == 7, append_last=append_last)
    position = samples._replace(y=samples.y[..., :3])
    path = fit_path(position, n_basis)
    quality = fit_quality(path, position)
    low, high = float(np.min(quality.speed_min)), float(np.max(quality.speed_max))
    if low < SPEED_BAND[0] or high > SPEED_BAND[1]:
        warnings.warn(f"the fitted path's speed ||y*'|| spans [{low:.3g}, {high:.3g}], outside {list(SPEED_BAND)} "
                      f"(1 for an exact arc length): try another n_basis ({n_basis}) or delta ({delta:g})", stacklevel=2)
    orientation = fit_orientation(samples, n_basis) if y.shape[-1] == 7 else None
    return GDMPModel(path=path, samples=samples, delta=float(delta), orientation=orientation)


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
    if value.dtype.kind not in "biuf":
        raise ValueError(f"{prefix} has dtype {value.dtype}, not a number")
    if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
        raise ValueError(f"{prefix} holds non-finite values")
    if kind is float:
        if value.ndim:
            raise ValueError(f"{prefix} must be a scalar, got shape {value.shape}")
        return float(value)
    return jnp.asarray(value)


def _check_finite(prefix: str, value) -> None:
    """Refuse to save parameters with a non-finite leaf (a failed fit)."""
    for key, array in _to_arrays(prefix, value, {}).items():
        if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
            raise ValueError(f"the fitted {key} holds non-finite values: the fit failed, nothing was written")


def _check_path(prefix: str, path: GeometricPath) -> None:
    """One RBF path: its shapes agree, ``n_basis >= 2``, widths and ``s_f`` > 0."""
    n_basis, d = np.shape(path.weights)[-2:] if np.ndim(path.weights) == 2 else (0, 0)
    shapes = {"weights": (np.shape(path.weights), (n_basis, d)), "basis/centres": (np.shape(path.basis.centres), (n_basis,)),
              "basis/widths": (np.shape(path.basis.widths), (n_basis,)), "s_f": (np.shape(path.s_f), ()),
              "start": (np.shape(path.start), (d,)), "goal": (np.shape(path.goal), (d,))}
    for key, (got, want) in shapes.items():
        if got != want or n_basis < 2:
            raise ValueError(f"{prefix}/{key} has shape {got}, expected {want} with n_basis >= 2")
    if np.any(np.asarray(path.basis.widths) <= 0) or float(path.s_f) <= 0:
        raise ValueError(f"{prefix}: the RBF widths and s_f must be > 0")


#: Scalar parameters of the baselines that must be > 0 (time constants, durations, gains).
_POSITIVE_FIELDS = ("tau", "duration", "alpha", "beta", "alpha_x", "stiffness", "damping")


def _check_baseline(params) -> None:
    """A baseline's parameters: every RBF path sound, its time constants and gains > 0."""
    for name in params._fields:
        value = getattr(params, name)
        if isinstance(value, GeometricPath):
            _check_path(f"params/{name}", value)
        elif name in _POSITIVE_FIELDS and np.any(np.asarray(value) <= 0):
            raise ValueError(f"params/{name} must be > 0, got {np.asarray(value).ravel()[0]:g}")


def _check_gdmp(model: GDMPModel) -> None:
    """The structure of a GDMP model: shapes agree, widths > 0, samples increase in ``s`` and
    ``t``, the joint and orientation paths (if any) are sound and ``q0`` is a unit quaternion."""
    path, samples = model.path, model.samples
    for prefix, sub in (("params/path", path), ("params/joints", model.joints),
                        ("params/orientation/rotation", model.orientation and model.orientation.rotation)):
        if sub is not None:
            _check_path(prefix, sub)
    if model.delta <= 0:
        raise ValueError("params/delta must be > 0")
    if model.orientation is not None:
        q0 = np.asarray(model.orientation.q0)
        if q0.shape != (4,) or abs(np.linalg.norm(q0) - 1) > 1e-9:
            raise ValueError(f"params/orientation/q0 must be a unit quaternion (4,), got shape {q0.shape}")
    if np.ndim(samples.count) != 0 or np.ndim(samples.s) != 1:
        raise ValueError(f"params/samples: count must be a scalar and s 1-D, got shapes {np.shape(samples.count)}, "
                         f"{np.shape(samples.s)}")
    count, capacity = int(samples.count), np.shape(samples.s)[-1]
    if np.shape(samples.t) != (capacity,) or np.shape(samples.y)[:1] != (capacity,) or not 2 <= count <= capacity:
        raise ValueError(f"params/samples: inconsistent shapes s {np.shape(samples.s)}, t {np.shape(samples.t)}, "
                         f"y {np.shape(samples.y)} for count {count}")
    for key in ("s", "t"):
        if np.any(np.diff(np.asarray(getattr(samples, key))[:count]) <= 0):
            raise ValueError(f"params/samples/{key} must increase over the {count} samples")


def save_primitive(filename: str | os.PathLike, method: str, params) -> None:
    """Write the fitted ``params`` of a registered primitive to an ``.npz`` file.

    The archive holds ``format`` (:data:`MODEL_FORMAT`), ``method`` and one array per leaf of
    ``params`` under ``params/<field>/...``; loading gives back the same bits. The file is
    written whole or not at all (:func:`gdmp_jax._files.atomic_write`).
    """
    from gdmp_jax.primitives import get

    get(method)  # an unknown method is a ValueError naming the known ones
    _check_finite("params", params)
    arrays = {"format": np.array(MODEL_FORMAT), "method": np.array(method), **_to_arrays("params", params, {})}
    with atomic_write(filename, "wb") as fh:
        np.savez(fh, **arrays)


def load_primitive(filename: str | os.PathLike):
    """Read a file written by :func:`save_primitive`: returns ``(method, params)``.

    Raises
    ------
    ValueError
        ``cannot read PATH: reason``: the file is missing, not an ``.npz`` archive (truncated,
        text, pickled objects), of another format version or an unknown method, lacks a field,
        or holds a field of the wrong dtype or shape, non-finite values, or (GDMP) widths
        <= 0 or samples whose ``s`` or ``t`` do not increase.
    """
    from gdmp_jax.primitives import get

    name = os.fspath(filename)
    _require_file(name)
    arrays = _load_npz(name)
    try:
        if "format" not in arrays or arrays["format"].dtype.kind not in "iu" or arrays["format"].ndim:
            raise ValueError("not a gdmp model file (no integer 'format' field)")
        version = int(arrays["format"])
        if version != MODEL_FORMAT:
            raise ValueError(f"format {version}, expected {MODEL_FORMAT}: fit it again")
        if "method" not in arrays or arrays["method"].dtype.kind != "U" or arrays["method"].ndim:
            raise ValueError("no 'method' field naming the primitive")
        method = str(arrays["method"])
        params = _from_arrays("params", get(method).params_type, arrays)
        if method == "gdmp":
            _check_gdmp(params)
        else:
            _check_baseline(params)
    except KeyError as exc:
        raise ValueError(f"cannot read {name}: it lacks the field {exc.args[0]!r}") from None
    except ValueError as exc:
        raise ValueError(f"cannot read {name}: {exc}") from None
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
        raise ValueError(f"{os.fspath(filename)} holds a {method!r} model, not a GDMP: use load_primitive")
    return model
