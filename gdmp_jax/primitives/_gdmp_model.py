"""The fitted GDMP: its model (path, spatial samples, optional joint and orientation paths), the
fit (Alg. 1, eq. 10-11), the model file's checks and the fit's summary.

:mod:`gdmp_jax.primitives.gdmp` makes the primitive of it; :mod:`gdmp_jax.io` reads and writes
the model as any primitive's parameters.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

from gdmp_jax.orientation import OrientationPath, evaluate_orientation, fit_orientation
from gdmp_jax.path import GeometricPath, evaluate, fit_path, fit_quality
from gdmp_jax.primitives._checks import check_path, check_skill
from gdmp_jax.quaternion import angle_between
from gdmp_jax.sampling import SpatialSamples, spatial_sampling
from gdmp_jax.skills import WeightGaussian, path_moments

__all__ = ["GDMPModel", "SPEED_BAND", "fit_model", "with_joint_path", "check_model", "quality_summary", "describe_model"]

#: The band of the fitted path's speed ``||y*'(s)||`` (1 for an exact arc-length path) outside
#: which :func:`fit_model` warns: the fit then bends the arc length (too few or too many RBFs).
SPEED_BAND = (0.5, 2.0)


class GDMPModel(NamedTuple):
    """A fitted GDMP: its path, the spatial samples it was fitted to, ``delta``, optionally the
    Panda joint path ``q*(s)`` (:func:`with_joint_path`), for a demonstration with
    quaternion columns the orientation path ``R*(s)`` (:mod:`gdmp_jax.orientation`) and, for
    several demonstrations, ``skill``: the Gaussian over the path's weights of which ``path`` is
    the mean (:mod:`gdmp_jax.primitives._gdmp_skill`)."""

    path: GeometricPath
    samples: SpatialSamples
    delta: float
    joints: GeometricPath | None = None
    orientation: OrientationPath | None = None
    skill: WeightGaussian | None = None


def with_joint_path(model: GDMPModel) -> GDMPModel:
    """``model`` with the Panda joint path ``q*(s)`` added (IK at the spatial samples, eq. 26,
    following ``R*(s)`` when the model has an orientation)."""
    from gdmp_jax.robot.panda import fit_joint_path

    return model._replace(joints=fit_joint_path(model.samples, model.path, orientation=model.orientation))


def fit_model(t, y, delta: float, n_basis: int = 22, append_last: bool = False,
              rotation_scale: float = 0.0) -> GDMPModel:
    """Spatial sampling (Alg. 1) of the position columns, then the path fit (eq. 10-11).

    Parameters
    ----------
    t : (N,) times [s]. y : (N, 3) positions or (N, 7) positions and quaternions ``qw, qx, qy, qz``.
    delta : spatial period Delta [m]. n_basis : RBFs of the path (and of ``R*(s)``).
    append_last : append the final raw point to the samples.
    rotation_scale : ``l`` [m/rad] of sampling in pose space (a 7-column ``y``; default 0, the
        positions only): :func:`gdmp_jax.sampling.spatial_sampling`.

    A 7-column ``y`` is position plus a quaternion, slerp-interpolated at the sample times;
    the path is fitted to the positions and ``R*(s)`` to the quaternions
    (:func:`gdmp_jax.orientation.fit_orientation`, the same ``n_basis``). A fit whose speed
    ``||y*'(s)||`` (in pose space ``sqrt(||y*'||^2 + l^2 ||omega*||^2)``) leaves :data:`SPEED_BAND`
    gets a ``UserWarning`` with the numbers.
    """
    y = np.asarray(y, dtype=float)
    samples = spatial_sampling(t, y, delta, quaternion=y.shape[-1] == 7, append_last=append_last,
                               rotation_scale=rotation_scale)
    position = samples._replace(y=samples.y[..., :3])
    path = fit_path(position, n_basis)
    orientation = fit_orientation(samples, n_basis) if y.shape[-1] == 7 else None
    low, high = _speed_band(path, position, orientation, rotation_scale)
    if low < SPEED_BAND[0] or high > SPEED_BAND[1]:
        warnings.warn(f"the fitted path's speed ||y*'|| spans [{low:.3g}, {high:.3g}], outside {list(SPEED_BAND)} "
                      f"(1 for an exact arc length): try another n_basis ({n_basis}) or delta ({delta:g})", stacklevel=2)
    return GDMPModel(path=path, samples=samples, delta=float(delta), orientation=orientation)


def _speed_band(path: GeometricPath, position: SpatialSamples, orientation, rotation_scale: float) -> tuple:
    """The range of the path's speed at the samples: ``||y*'(s)||``, or in pose space
    ``sqrt(||y*'||^2 + l^2 ||omega*(s)||^2)`` for ``rotation_scale = l > 0`` (1 for an exact arc length)."""
    if rotation_scale == 0:
        quality = fit_quality(path, position)
        return float(np.min(np.asarray(quality.speed_min))), float(np.max(np.asarray(quality.speed_max)))
    s = position.s[: int(position.count)]
    speed2 = np.sum(np.asarray(evaluate(path, s, order=1)[1]) ** 2, axis=-1)
    speed2 += rotation_scale**2 * np.sum(np.asarray(evaluate_orientation(orientation, s)[1]) ** 2, axis=-1)
    return float(np.sqrt(np.min(speed2))), float(np.sqrt(np.max(speed2)))


def check_model(model: GDMPModel) -> None:
    """The structure of a GDMP model read from a file: shapes agree, widths > 0, samples increase
    in ``s`` and ``t``, the joint and orientation paths (if any) are sound and ``q0`` is a unit
    quaternion (``ValueError`` naming the field)."""
    path, samples = model.path, model.samples
    for prefix, sub in (("params/path", path), ("params/joints", model.joints),
                        ("params/orientation/rotation", model.orientation and model.orientation.rotation)):
        if sub is not None:
            check_path(prefix, sub)
    if model.delta <= 0:
        raise ValueError("params/delta must be > 0")
    if model.skill is not None:
        check_skill("params/skill", model.skill, np.shape(path.weights))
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


def quality_summary(path: GeometricPath, samples: SpatialSamples) -> dict:
    """The fit's numbers: sample ``count``, ``s_f``, per-axis ``rms_m``, ``max_m`` and the speed
    band ``||y*'||`` at the samples (:func:`gdmp_jax.path.fit_quality`)."""
    q = fit_quality(path, samples._replace(y=samples.y[..., :3]))
    return {
        "count": int(samples.count),
        "s_f": float(path.s_f),
        "rms_m": [float(v) for v in np.asarray(q.rms)],
        "max_m": float(q.max),
        "speed_min": float(q.speed_min),
        "speed_max": float(q.speed_max),
    }


def _orientation_error_deg(model: GDMPModel) -> float:
    """The largest angle [deg] between ``R*(s_k)`` and the demonstrated orientation at the samples."""
    count = int(model.samples.count)
    fitted = evaluate_orientation(model.orientation, model.samples.s[:count])[0]
    return float(np.degrees(np.max(angle_between(fitted, model.samples.y[:count, 3:7]))))


def _skill_summary(skill: WeightGaussian) -> dict:
    """``demonstrations`` and ``std_max_m``, the path's largest standard deviation (101 sigma, every axis)."""
    _, cov = path_moments(skill, np.linspace(0.0, 1.0, 101))
    return {"demonstrations": int(skill.count),
            "std_max_m": float(np.sqrt(np.max(np.diagonal(np.asarray(cov), axis1=-2, axis2=-1))))}


def describe_model(model: GDMPModel) -> dict:
    """The ``gdmp fit`` summary of a GDMP: ``joint_data``, :func:`quality_summary`, with an
    orientation ``orientation_max_deg`` and, for several demonstrations, ``demonstrations`` and
    ``std_max_m``."""
    summary = {"joint_data": model.joints is not None, **quality_summary(model.path, model.samples)}
    if model.skill is not None:
        summary.update(_skill_summary(model.skill))
    if model.orientation is not None:
        summary["orientation_max_deg"] = _orientation_error_deg(model)
    return summary
