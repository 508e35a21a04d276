"""Spatial sampling of a demonstration (Sect. 4.2, Alg. 1, eq. 18-21).

The raw samples ``(t_k, y_k)`` are joined by a first-order hold (eq. 18). Starting at the
first sample, each new spatial sample is the point ON the current raw segment
``[y_i, y_{i+1}]`` at chord distance exactly ``delta`` from the previous spatial sample
(circle-segment intersection, eq. 19), and its time is the linear interpolation along that
segment (eq. 20). Hence ``s_k = k * delta`` and ``||y_{k+1} - y_k|| = delta`` (eq. 21):
pauses, repeated samples and tremor smaller than ``delta`` produce no samples.

Fixed capacity
--------------
The number of spatial samples depends on the data, so the output has a fixed ``capacity``
and a ``count``. Entries ``k >= count`` are padding: they repeat the last valid sample (same
``s``, ``y`` and ``t``), so that evaluating anything at them is harmless. The default
capacity is ``floor(L / delta) + 2`` for a polyline of length ``L`` (a chord is never longer
than the arc it spans, so this is never exceeded); it must be given explicitly under ``jit``.

The final raw point
-------------------
By default the final raw point is *not* appended (as in Alg. 1 and the authors' code): every
chord is then exactly ``delta``. With ``append_last=True`` it is appended when it differs from
the last spatial sample, with ``s = s_{M} + ||y_N - y_M||`` (a last chord shorter than delta).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _validation
from gdmp_jax._batch import over_leading

__all__ = ["SpatialSamples", "spatial_sampling", "default_capacity", "valid_mask"]


class SpatialSamples(NamedTuple):
    """Spatially sampled demonstration, padded to a fixed capacity.

    Attributes
    ----------
    s : (..., capacity) arc-length values ``s_k = k delta`` (eq. 19-21).
    y : (..., capacity, d) samples; the position columns satisfy the chord condition (19),
        the other columns are interpolated at the same ``t`` (quaternions by slerp).
    t : (..., capacity) demonstration time of each sample, ``t_{Delta,k}`` of eq. (20).
    count : (...,) int, the number of valid entries.
    overflow : (...,) bool, True if ``capacity`` was too small (results are then truncated).
    """

    s: jax.Array
    y: jax.Array
    t: jax.Array
    count: jax.Array
    overflow: jax.Array


def valid_mask(samples: SpatialSamples) -> jax.Array:
    """Boolean mask ``(..., capacity)``, True for the valid (non-padding) entries."""
    idx = jnp.arange(samples.s.shape[-1])
    return idx < samples.count[..., None]


#: The most spatial samples one demonstration may give (checked before anything is allocated).
MAX_SAMPLES = 10_000_000


def default_capacity(y, delta, position_columns: int | None = None, append_last: bool = False) -> int:
    """Capacity that always suffices: ``max floor(L / delta) + 2`` over the batch (+1 if appending).

    Parameters
    ----------
    y : (..., N, d) raw samples.
    delta : float or (...,) spatial period.
    """
    y = np.asarray(y, dtype=float)
    p = _position_columns(y.shape[-1], position_columns)
    length = np.sum(np.linalg.norm(np.diff(y[..., :p], axis=-2), axis=-1), axis=-1)
    return int(np.max(np.floor(length / np.asarray(delta, dtype=float)))) + 2 + int(append_last)


def _position_columns(d: int, position_columns: int | None) -> int:
    return min(d, 3) if position_columns is None else int(position_columns)


def _circle_segment_fraction(a, b, centre, delta):
    """Largest ``lam`` in [0, 1] with ``||a + lam (b - a) - centre|| = delta``.

    ``||a - centre|| <= delta < ||b - centre||`` holds when this is called, so exactly one
    root of the quadratic lies in (0, 1]. The root is taken in the cancellation-free form.
    """
    d = b - a
    w = a - centre
    # Elementwise sums, not jnp.dot: under vmap a dot becomes a slow batched matmul on the CPU.
    qa = jnp.sum(d * d, axis=-1)
    qb = 2.0 * jnp.sum(d * w, axis=-1)
    qc = jnp.sum(w * w, axis=-1) - delta**2  # <= 0
    disc = jnp.sqrt(jnp.maximum(qb * qb - 4.0 * qa * qc, 0.0))
    safe_qa = jnp.where(qa > 0, qa, 1.0)
    plus = (-qb + disc) / (2.0 * safe_qa)
    denom = -qb - disc
    stable = jnp.where(denom != 0, 2.0 * qc / jnp.where(denom != 0, denom, 1.0), plus)
    lam = jnp.where(qb > 0, stable, plus)
    return jnp.clip(jnp.where(qa > 0, lam, 1.0), 0.0, 1.0)


def _sample_indices(positions, delta, capacity: int, window: int = 64):
    """Alg. 1 on the position columns: segment index and fraction of each spatial sample.

    Alg. 1 advances ``i`` while ``||y_{i+1} - y_c|| <= delta`` and places a sample on the
    first segment where it is exceeded. Instead of one step per raw sample, each step of the
    ``lax.scan`` tests the next ``window`` raw points against ``y_c`` at once and jumps to the
    first one farther than ``delta`` (or ``window`` points ahead when there is none, e.g. in a
    pause). A step either places one sample or advances ``window`` points, so
    ``capacity - 1 + ceil((N - 1) / window)`` steps always suffice; the carry is only
    ``(i, y_c)`` and the samples are compacted from the stacked step outputs afterwards.

    Parameters
    ----------
    positions : (N, p) raw positions.
    delta : scalar.

    Returns
    -------
    segment : (capacity,) int, the raw segment ``i`` holding sample ``k``.
    fraction : (capacity,) float, the position ``lam`` along that segment.
    count : int scalar; overflow : bool scalar.
    """
    n = positions.shape[0]
    padded = jnp.concatenate([positions, jnp.repeat(positions[-1:], window, axis=0)], axis=0)
    steps = capacity - 1 + -(-(n - 1) // window)

    def step(carry, _):
        i, current = carry
        ahead = jax.lax.dynamic_slice_in_dim(padded, i + 1, window)  # y_{i+1}, ..., y_{i+window}
        far = (jnp.sum((ahead - current) ** 2, axis=-1) > delta**2) & (i < n - 1)
        found = jnp.any(far)
        j = i + jnp.argmax(far).astype(i.dtype)  # first segment [y_j, y_{j+1}] that leaves the ball
        a, b = padded[j], padded[j + 1]
        lam = _circle_segment_fraction(a, b, current, delta)
        current = jnp.where(found, a + lam * (b - a), current)
        i = jnp.where(found, j, jnp.minimum(i + window, n - 1)).astype(j.dtype)
        return (i, current), (j, lam, found)

    (i, current), (seg, lam, found) = jax.lax.scan(
        step, (jnp.int32(0), positions[0]), None, length=steps, unroll=4
    )
    slot = jnp.where(found, jnp.cumsum(found), capacity)  # sample k = 1, 2, ... or dropped
    segment = jnp.zeros(capacity, jnp.int32).at[slot].set(seg, mode="drop")
    fraction = jnp.zeros(capacity, positions.dtype).at[slot].set(lam, mode="drop")
    total = 1 + jnp.sum(found)
    remaining = (jnp.arange(n) > i) & (jnp.sum((positions - current) ** 2, axis=-1) > delta**2)
    return segment, fraction, jnp.minimum(total, capacity).astype(jnp.int32), (total > capacity) | jnp.any(remaining)


def _slerp(q0, q1, lam):
    """Spherical interpolation of unit quaternions ``(..., 4)`` along the shorter arc."""
    dot = jnp.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = jnp.where(dot < 0, -q1, q1)
    dot = jnp.abs(dot)
    theta = jnp.arccos(jnp.clip(dot, -1.0, 1.0))
    small = theta < 1e-8
    sin_theta = jnp.where(small, 1.0, jnp.sin(theta))
    w0 = jnp.where(small, 1.0 - lam, jnp.sin((1.0 - lam) * theta) / sin_theta)
    w1 = jnp.where(small, lam, jnp.sin(lam * theta) / sin_theta)
    q = w0 * q0 + w1 * q1
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def _spatial_sampling_single(t, y, delta, capacity, position_columns, quaternion, append_last):
    p = position_columns
    positions = y[:, :p]
    segment, fraction, count, overflow = _sample_indices(positions, delta, capacity)
    s = jnp.arange(capacity, dtype=y.dtype) * delta

    if append_last:
        last = jnp.clip(count - 1, 0, capacity - 1)
        a, b = positions[segment[last]], positions[segment[last] + 1]
        y_m = a + fraction[last] * (b - a)
        gap = jnp.linalg.norm(positions[-1] - y_m)
        add = (gap > 0) & (count < capacity)
        at = jnp.clip(count, 0, capacity - 1)
        segment = jnp.where(add, segment.at[at].set(y.shape[0] - 2), segment)
        fraction = jnp.where(add, fraction.at[at].set(1.0), fraction)
        s = jnp.where(add, s.at[at].set(s[last] + gap), s)
        overflow = overflow | ((gap > 0) & (count >= capacity))
        count = count + add.astype(count.dtype)

    # Padding repeats the last valid entry.
    k = jnp.arange(capacity)
    last = jnp.clip(count - 1, 0, capacity - 1)
    take = jnp.where(k < count, k, last)
    segment, fraction, s = segment[take], fraction[take], s[take]

    lam = fraction[:, None]
    y0, y1 = y[segment], y[segment + 1]
    out = y0 + lam * (y1 - y0)
    if quaternion:
        q = _slerp(y0[:, p : p + 4], y1[:, p : p + 4], lam)
        out = out.at[:, p : p + 4].set(q)
    times = t[segment] + fraction * (t[segment + 1] - t[segment])
    return SpatialSamples(s=s, y=out, t=times, count=count, overflow=overflow)


def _validate(t, y, delta, position_columns, quaternion):
    t = _validation.as_finite("t", t, min_ndim=1)
    y = _validation.as_finite("y", y, min_ndim=2)
    if y.shape[:-1] != t.shape:
        raise ValueError(f"y must have shape (..., N, d) matching t of shape {t.shape}, got {y.shape}")
    if t.shape[-1] < 2:
        raise ValueError(f"t must hold at least 2 samples, got {t.shape[-1]}")
    steps = np.diff(t, axis=-1)
    if np.any(steps <= 0):
        k = np.argwhere(steps <= 0)[0]
        raise ValueError(
            f"t must be strictly increasing; t[{k[-1] + 1}] = {t[tuple(k[:-1]) + (k[-1] + 1,)]:g} "
            f"follows t[{k[-1]}] = {t[tuple(k)]:g}"
        )
    delta = _validation.positive("delta", delta)
    d = y.shape[-1]
    if not 1 <= position_columns <= d:
        raise ValueError(f"position_columns must be in [1, {d}], got {position_columns}")
    if quaternion:
        if d < position_columns + 4:
            raise ValueError(f"quaternion=True needs 4 columns after the {position_columns} position columns, y has {d}")
        norms = np.linalg.norm(y[..., position_columns : position_columns + 4], axis=-1)
        if np.any(np.abs(norms - 1.0) > 1e-3):
            raise ValueError(f"y quaternion columns must be unit quaternions, found norm {norms.ravel()[np.argmax(np.abs(norms - 1).ravel())]:g}")
    with np.errstate(over="ignore", invalid="ignore"):
        chords = np.sum(np.diff(y[..., :position_columns], axis=-2) ** 2, axis=-1)
    if not np.all(np.isfinite(chords)):
        raise ValueError(f"y holds coordinates so large that the squared distances overflow (max |y| = "
                         f"{np.max(np.abs(y[..., :position_columns])):g}): give positions in metres")
    length = np.sum(np.sqrt(chords), axis=-1)
    if np.any(length == 0):
        raise ValueError("y has no motion: every position sample is identical")
    count = float(np.max(np.floor(length / delta)))
    if count > MAX_SAMPLES:
        raise ValueError(f"delta={float(np.min(delta)):g} gives {count:.3g} spatial samples over a path of "
                         f"{float(np.max(length)):g} m, more than {MAX_SAMPLES:,}: choose a larger delta")
    return delta


def spatial_sampling(
    t,
    y,
    delta,
    *,
    capacity: int | None = None,
    position_columns: int | None = None,
    quaternion: bool = False,
    append_last: bool = False,
) -> SpatialSamples:
    """Spatially sample a demonstration with chord length ``delta`` (Alg. 1, eq. 18-21).

    Parameters
    ----------
    t : (..., N) strictly increasing sample times [s].
    y : (..., N, d) samples. The first ``position_columns`` columns are positions [m]; the
        chord condition (19) uses only those. The other columns are interpolated at the same
        ``t_Delta`` (linearly, or by slerp for a quaternion ``(qw, qx, qy, qz)``).
    delta : float or (...,) spatial period Delta > 0 [m].
    capacity : int, optional
        Output length. Default :func:`default_capacity`; required under ``jit``/``vmap``.
    position_columns : int, optional
        Number of leading position columns; default ``min(d, 3)``.
    quaternion : bool
        The 4 columns after the positions are a unit quaternion, interpolated by slerp.
    append_last : bool
        Append the final raw point (see the module docstring). Default False.

    Returns
    -------
    SpatialSamples
        Padded to ``capacity``; leading batch dimensions as in the input.

    Raises
    ------
    ValueError
        Non-finite values, fewer than 2 samples, non-increasing ``t``, shape mismatch,
        ``delta <= 0``, no motion, coordinates whose squares overflow, more than
        :data:`MAX_SAMPLES` samples, ``delta`` too large for 2 spatial samples, or a given
        ``capacity`` that is too small (checked only for concrete inputs).
    """
    y_shape = jnp.shape(y)
    p = _position_columns(y_shape[-1], position_columns)
    concrete = _validation.is_concrete(t, y, delta)
    if concrete:
        _validate(t, y, delta, p, quaternion)
        if capacity is None:
            capacity = default_capacity(y, delta, p, append_last)
    elif capacity is None:
        raise ValueError("capacity must be given when spatial_sampling is traced (jit/vmap/grad)")
    if capacity < 2:
        raise ValueError(f"capacity must be >= 2, got {capacity}")

    y = jnp.asarray(y)
    dtype = y.dtype if jnp.issubdtype(y.dtype, jnp.floating) else jnp.result_type(float)
    y = y.astype(dtype)
    t = jnp.asarray(t, dtype=dtype)
    batch = y.shape[:-2]
    delta = jnp.broadcast_to(jnp.asarray(delta, dtype=dtype), batch)

    def single(t_, y_, d_):
        return _spatial_sampling_single(t_, y_, d_, capacity, p, quaternion, append_last)

    result = over_leading(single, len(batch))(t, y, delta)

    if concrete:
        count = np.asarray(result.count)
        if np.any(np.asarray(result.overflow)):
            raise ValueError(f"capacity={capacity} is too small for this demonstration and delta")
        if np.any(count < 2):
            raise ValueError(
                f"delta={np.max(np.asarray(delta)):g} is too large: the demonstration gives fewer than "
                "2 spatial samples (no raw sample lies farther than delta from the start)"
            )
    return result
