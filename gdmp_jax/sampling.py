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
than the arc it spans, so this is never exceeded), rounded up to a :func:`bucket` size; it must
be given explicitly under ``jit``. Concrete raw inputs are likewise extended to a bucket length
by repeating their last sample (no spatial sample, no time), so that demonstrations of
different lengths share one compiled program.

The final raw point
-------------------
By default the final raw point is *not* appended (as in Alg. 1 and the authors' code): every
chord is then exactly ``delta``. With ``append_last=True`` it is appended when it differs from
the last spatial sample, with ``s = s_{M} + ||y_N - y_M||`` (a last chord shorter than delta).

Rotation in place (pose space)
------------------------------
The chord (19) sees the positions only, so an orientation change while the hand rests gives
no sample. With ``rotation_scale = l > 0`` [m/rad] the chord is measured in pose space,
``sqrt(||p_{k+1} - p_k||^2 + (l theta_k)^2)`` with ``theta_k`` the rotation angle between the
samples' orientations; a raw segment is linear in the position and a slerp in the orientation,
and each sample is again at chord exactly ``delta`` (to round-off) from the previous one
(:func:`gdmp_jax._chord.pose_chord`). ``s`` is then the pose-space arc length (see
``docs/orientation.md`` for the paths of ``s``). With ``l = 0`` (the default) nothing changes,
but an orientation that turns more than :data:`TURN_WARNING_DEG` within one sample warns.
"""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import _chord, _validation, programs

__all__ = ["SpatialSamples", "spatial_sampling", "default_capacity", "capacity_for", "bucket", "valid_mask",
           "OrientationUndersampledWarning", "TURN_WARNING_DEG"]

#: In position-only sampling (``rotation_scale = 0``), the largest turn [deg] of the raw
#: orientation within one spatial sample before :class:`OrientationUndersampledWarning`.
TURN_WARNING_DEG = 5.0


class OrientationUndersampledWarning(UserWarning):
    """Position-only sampling drops an orientation change: the raw orientation turns more than
    :data:`TURN_WARNING_DEG` away from a spatial sample before the next one (a turn while the hand
    rests). Sampling in pose space (``rotation_scale > 0``) keeps it."""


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


def bucket(n: int) -> int:
    """The smallest size ``>= n`` of the form ``64 2^k`` or ``96 2^k`` (64, 96, 128, 192, ...).

    Capacities and padded raw lengths are rounded up to these sizes, so that demonstrations of
    different lengths share one compiled program (at most 1.5x the memory, two programs per
    doubling of the length; the persistent compilation cache of the command line keeps them).
    """
    size = 64
    while size < n:
        size = size * 3 // 2 if size & (size - 1) == 0 else size * 4 // 3
    return size


def default_capacity(y, delta, position_columns: int | None = None, append_last: bool = False,
                     rotation_scale: float = 0.0) -> int:
    """Capacity that always suffices: ``max floor(L / delta) + 2`` over the batch (+1 if
    appending), rounded up to a :func:`bucket` size.

    Parameters
    ----------
    y : (..., N, d) raw samples.
    delta : float or (...,) spatial period.
    rotation_scale : with ``> 0``, ``L`` is the pose-space length of the polyline (the chord in
        pose space is a metric, so it never exceeds the length of the raw segments it spans).
    """
    y = np.asarray(y, dtype=float)
    p = _position_columns(y.shape[-1], position_columns)
    if rotation_scale > 0:
        length = np.sum(np.sqrt(_pose_steps2(y, p, rotation_scale)), axis=-1)
    else:
        length = _polyline_length(y[..., :p])
    return capacity_for(length, delta, append_last)


def _polyline_length(positions) -> np.ndarray:
    """The length ``(...)`` of polylines ``(..., N, p)`` (host side)."""
    steps = np.diff(positions, axis=-2)
    return np.sum(np.sqrt(np.einsum("...i,...i->...", steps, steps)), axis=-1)  # 2x np.linalg.norm's speed


def capacity_for(length, delta, append_last: bool = False) -> int:
    """:func:`default_capacity` of polylines of lengths ``length (...)``."""
    return bucket(int(np.max(np.floor(np.asarray(length) / np.asarray(delta, dtype=float)))) + 2 + int(append_last))


def _position_columns(d: int, position_columns: int | None) -> int:
    return min(d, 3) if position_columns is None else int(position_columns)


def _pose_steps2(y, p: int, rotation_scale: float) -> np.ndarray:
    """The squared pose-space lengths ``||Delta p||^2 + (l theta)^2`` (..., N - 1) of the raw segments."""
    turn = np.asarray(_chord.angle2(y[..., :-1, p : p + 4], y[..., 1:, p : p + 4]))
    return np.sum(np.diff(y[..., :p], axis=-2) ** 2, axis=-1) + rotation_scale**2 * turn


def window_size(n_raw: int, capacity: int) -> int:
    """The raw points one step of Alg. 1 tests at once (:func:`_sample_indices`): the power of two
    nearest ``3 N / capacity``, in [8, 256]. A step costs more the wider it looks, and a pause
    costs ``pause / window`` steps: wide for long recordings of few samples (1 kHz with pauses:
    256 for the 13,001-point insertion at capacity 128, 0.20 ms against 0.25 ms at 64), narrow
    where most raw points become samples (the LASA shapes, 1,000 points at capacity 384: 8, 3.4 ms
    against 12.6 ms at 64 for all 210 demonstrations). Speed only: every window gives the same samples."""
    return int(2 ** np.clip(np.round(np.log2(max(3.0 * n_raw / capacity, 1.0))), 3, 8))


#: Steps of Alg. 1 per chunk of :func:`_sample_indices`: a finished batch stops at the next chunk.
CHUNK = 16


def _sample_indices(positions, delta, capacity: int, window: int = 64, chord: _chord.Chord = _chord.POSITION,
                    early_exit: bool = False):
    """Alg. 1 on the position columns (or the poses, with the pose ``chord``) of a batch of
    demonstrations: segment index and fraction of each spatial sample.

    Alg. 1 advances ``i`` while ``||y_{i+1} - y_c|| <= delta`` and places a sample on the
    first segment where it is exceeded. Instead of one step per raw sample, each step tests the
    next ``window`` raw points against ``y_c`` at once and jumps to the first one farther than
    ``delta`` (or ``window`` points ahead when there is none, e.g. in a pause). A step either places
    one sample or advances ``window`` points, so ``capacity - 1 + ceil((N - 1) / window)`` steps
    always suffice; they run in chunks of :data:`CHUNK` steps (a ``lax.scan`` over the batch), the
    carry is only ``(i, y_c, lam_c)`` (``lam_c`` where ``y_c`` lies on segment ``i``, the lower end
    of the pose chord's bracket) and the samples are compacted from the steps' outputs afterwards.
    With ``early_exit`` the chunks stop once every demonstration has reached its last raw point
    (a ``lax.while_loop``: 290 of the bound's 508 steps on LASA, but no reverse-mode derivative);
    the steps it skips place no sample, so the result is the same bit for bit.

    Parameters
    ----------
    positions : (B, N, p) raw positions (or (B, N, p + 4) poses). delta : (B,).
    chord : :data:`gdmp_jax._chord.POSITION` (eq. 19) or :func:`gdmp_jax._chord.pose_chord`.

    Returns
    -------
    segment : (B, capacity) int, the raw segment ``i`` holding sample ``k``.
    fraction : (B, capacity) float, the position ``lam`` along that segment.
    count : (B,) int; overflow : (B,) bool.
    """
    n = positions.shape[1]
    padded = jnp.concatenate([positions, jnp.repeat(positions[:, -1:], window, axis=1)], axis=1)
    chunks = -(-(capacity - 1 + -(-(n - 1) // window)) // CHUNK)

    def step(padded, delta, carry):
        i, current, at = carry
        ahead = jax.lax.dynamic_slice_in_dim(padded, i + 1, window)  # y_{i+1}, ..., y_{i+window}
        far = (chord.distance2(ahead, current) > delta**2) & (i < n - 1)
        found = jnp.any(far)
        j = i + jnp.argmax(far).astype(i.dtype)  # first segment [y_j, y_{j+1}] that leaves the ball
        a, b = padded[j], padded[j + 1]
        lam = chord.fraction(a, b, current, delta, jnp.where(j == i, at, 0.0))
        current = jnp.where(found, chord.point(a, b, lam), current)
        at = jnp.where(found, lam, 0.0)
        i = jnp.where(found, j, jnp.minimum(i + window, n - 1)).astype(j.dtype)
        return (i, current, at), (j, lam, found)

    # The pose chord's Newton loop compiles 4x slower unrolled, and runs no faster.
    unroll = 4 if chord is _chord.POSITION else 1

    def run_chunk(padded, delta, carry):
        return jax.lax.scan(lambda c, _: step(padded, delta, c), carry, None, length=CHUNK, unroll=unroll)

    def body(c, state):
        carry, outputs = state
        carry, chunk = jax.vmap(run_chunk)(padded, delta, carry)
        outputs = [jax.lax.dynamic_update_slice_in_dim(o, x, c * CHUNK, axis=1) for o, x in zip(outputs, chunk)]
        return carry, outputs

    b = positions.shape[0]
    carry = (jnp.zeros(b, jnp.int32), positions[:, 0], jnp.zeros(b, positions.dtype))
    outputs = [jnp.zeros((b, chunks * CHUNK), dtype) for dtype in (jnp.int32, positions.dtype, bool)]
    if early_exit:
        def unfinished(state):  # a chunk left, and a demonstration short of its last raw point
            c, ((i, _, _), _) = state
            return (c < chunks) & jnp.any(i < n - 1)

        _, (carry, outputs) = jax.lax.while_loop(unfinished, lambda s: (s[0] + 1, body(*s)), (0, (carry, outputs)))
    else:
        carry, outputs = jax.lax.fori_loop(0, chunks, body, (carry, outputs))
    (i, current, _), (seg, lam, found) = carry, outputs
    slot = jnp.where(found, jnp.cumsum(found, axis=1), capacity)  # sample k = 1, 2, ... or dropped
    rows = jnp.arange(b)[:, None]
    segment = jnp.zeros((b, capacity), jnp.int32).at[rows, slot].set(seg, mode="drop")
    fraction = jnp.zeros((b, capacity), positions.dtype).at[rows, slot].set(lam, mode="drop")
    total = 1 + jnp.sum(found, axis=1)
    remaining = (jnp.arange(n) > i[:, None]) & (jax.vmap(chord.distance2)(positions, current) > delta[:, None] ** 2)
    return segment, fraction, jnp.minimum(total, capacity).astype(jnp.int32), (total > capacity) | jnp.any(remaining, axis=1)


def _samples_at(t, y, positions, delta, segment, fraction, count, overflow, chord: _chord.Chord, capacity: int,
                p: int, quaternion: bool, append_last: bool) -> SpatialSamples:
    """One demonstration's samples from the segments and fractions of :func:`_sample_indices` on
    its ``positions`` (the chord's columns of ``y``): the final raw point appended if asked, the
    padding repeating the last valid entry."""
    s = jnp.arange(capacity, dtype=y.dtype) * delta

    if append_last:
        last = jnp.clip(count - 1, 0, capacity - 1)
        a, b = positions[segment[last]], positions[segment[last] + 1]
        gap = jnp.sqrt(chord.distance2(positions[-1], chord.point(a, b, fraction[last])))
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
        q = _chord.slerp(y0[:, p : p + 4], y1[:, p : p + 4], lam)
        out = out.at[:, p : p + 4].set(q)
    times = t[segment] + fraction * (t[segment + 1] - t[segment])
    return SpatialSamples(s=s, y=out, t=times, count=count, overflow=overflow)


@functools.partial(programs.jit, static_argnames=("capacity", "p", "quaternion", "append_last", "early_exit"))
def _sampling(t, y, delta, scale, capacity: int, p: int, quaternion: bool, append_last: bool,
              early_exit: bool) -> SpatialSamples:
    """Alg. 1 over the leading dimensions of ``y (..., N, d)`` as one compiled program: with
    ``scale`` None the chord (19), else the pose chord of ``l = scale`` (traced: every ``l`` and
    ``delta`` share it); ``early_exit`` as in :func:`_sample_indices`."""
    batch, (n, d) = y.shape[:-2], y.shape[-2:]
    t, y, delta = t.reshape(-1, n), y.reshape(-1, n, d), delta.reshape(-1)
    chord = _chord.POSITION if scale is None else _chord.pose_chord(p, scale)
    positions = y[..., :p] if scale is None else y[..., : p + 4]
    indices = _sample_indices(positions, delta, capacity, window_size(n, capacity), chord, early_exit)
    single = functools.partial(_samples_at, chord=chord, capacity=capacity, p=p, quaternion=quaternion,
                               append_last=append_last)
    samples = jax.vmap(single)(t, y, positions, delta, *indices)
    return jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), samples)


def _pad_raw(t, y):
    """``t (..., N)`` and ``y (..., N, d)`` extended to ``bucket(N)`` samples by repeating the last
    one (a raw segment of length 0 in no time: it gives no spatial sample and no time)."""
    extra = bucket(t.shape[-1]) - t.shape[-1]
    if extra == 0:
        return t, y
    return (np.concatenate([t, np.repeat(t[..., -1:], extra, axis=-1)], axis=-1),
            np.concatenate([y, np.repeat(y[..., -1:, :], extra, axis=-2)], axis=-2))


def _check_arguments(y, capacity, quaternion, append_last) -> tuple:
    """The shape of ``y`` (``ValueError`` unless ``(..., N, d)``); ``TypeError`` naming a
    ``capacity`` that is not an integer or flags that are not booleans."""
    if y is None or isinstance(y, (str, bytes)):
        raise ValueError(f"y must be a numeric array (..., N, d), got {y!r}")
    y_shape = jnp.shape(y)
    if len(y_shape) < 2:
        raise ValueError(f"y must have at least 2 dimension(s), got shape {y_shape}")
    if capacity is not None and (isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer))):
        raise TypeError(f"capacity must be an integer, got {capacity!r}")
    for name, flag in (("quaternion", quaternion), ("append_last", append_last)):
        if not isinstance(flag, (bool, np.bool_)):
            raise TypeError(f"{name} must be True or False, got {flag!r}")
    return y_shape


def _check_rotation_scale(rotation_scale, quaternion: bool) -> float:
    """``rotation_scale`` as a float: finite, >= 0, and 0 unless ``quaternion`` (``ValueError``)."""
    rotation_scale = float(_validation.positive("rotation_scale", rotation_scale, allow_zero=True))
    if rotation_scale > 0 and not quaternion:
        raise ValueError("rotation_scale > 0 samples in pose space: it needs the orientation columns qw, qx, qy, qz "
                         "(quaternion=True)")
    return rotation_scale


def _validate(t, y, delta, position_columns, quaternion, rotation_scale=0.0):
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
    if rotation_scale > 0:
        chords = _pose_steps2(y, position_columns, rotation_scale)
    length = np.sum(np.sqrt(chords), axis=-1)
    if np.any(length == 0):
        raise ValueError("y has no motion: every position sample is identical" + (" and so is every orientation"
                                                                                 if rotation_scale > 0 else ""))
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
    rotation_scale: float = 0.0,
    early_exit: bool | None = None,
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
    rotation_scale : float
        ``l >= 0`` [m/rad]: with ``l > 0`` (and ``quaternion``) the chord is ``sqrt(||Delta p||^2 +
        (l theta)^2)`` in pose space (the module docstring). Default 0, the chord (19); then a turn
        of more than :data:`TURN_WARNING_DEG` within one sample warns (:class:`OrientationUndersampledWarning`).
    early_exit : bool, optional
        Stop once every demonstration of the batch has reached its last raw point (the same
        samples, faster, but no reverse-mode derivative). Default: for concrete inputs only, so
        that ``jax.grad`` through the sampling works.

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
        ``capacity`` that is too small (checked only for concrete inputs); ``rotation_scale``
        negative, not finite, or > 0 without ``quaternion``.
    """
    y_shape = _check_arguments(y, capacity, quaternion, append_last)
    p = _position_columns(y_shape[-1], position_columns)
    rotation_scale = _check_rotation_scale(rotation_scale, quaternion)
    concrete = _validation.is_concrete(t, y, delta)
    if concrete:
        _validate(t, y, delta, p, quaternion, rotation_scale)
        if capacity is None:
            capacity = default_capacity(y, delta, p, append_last, rotation_scale)
    elif capacity is None:
        raise ValueError("capacity must be given when spatial_sampling is traced (jit/vmap/grad)")
    if capacity < 2:
        raise ValueError(f"capacity must be >= 2, got {capacity}")

    raw_t, raw_y = t, y
    if concrete:  # one program for every raw length of a bucket
        t, y = _pad_raw(np.asarray(t), np.asarray(y))
    xp = np if concrete else jnp  # NumPy on the host: jnp.asarray of a NumPy array compiles a program
    y = xp.asarray(y)
    dtype = jax.dtypes.canonicalize_dtype(y.dtype if jnp.issubdtype(y.dtype, jnp.floating) else float)
    y = y.astype(dtype)
    t = xp.asarray(t, dtype=dtype)
    batch = y.shape[:-2]
    delta_shape = np.shape(delta)
    if len(delta_shape) > len(batch) or np.broadcast_shapes(delta_shape, batch) != batch:
        raise ValueError(f"delta must be a scalar or of the batch shape {batch} of y, got shape {delta_shape}")
    delta = xp.broadcast_to(xp.asarray(delta, dtype=dtype), batch)
    scale = xp.asarray(rotation_scale, dtype) if rotation_scale > 0 else None
    early_exit = concrete if early_exit is None else bool(early_exit)
    result = _sampling(t, y, delta, scale, capacity, p, quaternion, append_last, early_exit)

    if concrete:
        count = np.asarray(result.count)
        if np.any(np.asarray(result.overflow)):
            raise ValueError(f"capacity={capacity} is too small for this demonstration and delta")
        if np.any(count < 2):
            raise ValueError(
                f"delta={np.max(np.asarray(delta)):g} is too large: the demonstration gives fewer than "
                "2 spatial samples (no raw sample lies farther than delta from the start)"
            )
        if quaternion and rotation_scale == 0:
            _warn_undersampled_turn(raw_t, raw_y, result, p, delta)
    return result


def _warn_undersampled_turn(t, y, samples: SpatialSamples, p: int, delta) -> None:
    """:class:`OrientationUndersampledWarning` when a raw orientation lies more than
    :data:`TURN_WARNING_DEG` from the spatial sample at or before its time (host side)."""
    n, d = np.shape(t)[-1], np.shape(y)[-1]
    t, y = np.reshape(t, (-1, n)), np.reshape(y, (-1, n, d))
    times = np.reshape(np.asarray(samples.t), (len(t), -1))
    quats = np.reshape(np.asarray(samples.y), (len(t), -1, d))[..., p : p + 4]
    counts = np.reshape(np.asarray(samples.count), -1)
    before = np.stack([np.searchsorted(times[k, : counts[k]], t[k], side="right") - 1 for k in range(len(t))])
    held = np.take_along_axis(quats, before[..., None], axis=1)
    turn = np.degrees(np.sqrt(np.asarray(_chord.angle2(held, y[..., p : p + 4]))))
    row, i = np.unravel_index(np.argmax(turn), turn.shape)
    if turn[row, i] > TURN_WARNING_DEG:
        k = before[row, i]
        until = f"t = {times[row, k + 1]:.4g} s" if k + 1 < counts[row] else "the end"
        scale = float(np.max(delta)) / np.radians(TURN_WARNING_DEG)
        warnings.warn(f"the orientation turns {turn[row, i]:.3g} deg away from a spatial sample before the next one "
                      f"(t = {times[row, k]:.4g} s to {until}), more than {TURN_WARNING_DEG:g} deg: position-only sampling drops it; sample in pose "
                      f"space, e.g. rotation_scale = {scale:.3g} m/rad keeps each sample within {TURN_WARNING_DEG:g} deg",
                      OrientationUndersampledWarning, stacklevel=3)
