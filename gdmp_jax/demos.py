"""Seeded synthetic kinesthetic demonstrations (3-D, 1 kHz, pauses, rests, tremor).

Each demonstration is a sequence of segments: a rest (the hand held still, with optional
slow drift) or a motion along a geometric curve (a straight line or a cubic Bezier curve)
timed by a minimum-jerk law ``10u^3 - 15u^4 + 6u^5``. Physiological tremor (8-12 Hz,
band-limited, seeded) of a chosen peak amplitude is added on top, as in a real recording.

The embedded demonstrations:

``"insertion"``
    Rest 2 s, curved approach to a point over a hole, pause 4 s (drifting 2 mm), straight
    descent into the hole, rest 2 s (about 13 s, 0.6 m).
``"curve"``
    Rest 2 s, a curved 3-D path with a 3 s pause midway, rest 2 s (about 14 s, 1.1 m).
``"welding"``
    A seam over four sections of a plate (Fig. 20a): four straight welds in the plate's plane
    ``z = 0.15 m``, a 1 s pause at each corner (about 15 s, 0.8 m).
``"lemniscate"``
    Rest 1 s, five eighths of a figure eight (a lemniscate of Bernoulli, 0.15 m half width:
    from its right tip to the crossing, a 2 s pause there, then round the left lobe) climbing
    0.1 m, rest 1 s (about 10 s, 0.5 m); its start and goal differ on every axis.

``pause`` sets the length of the pauses (the insertion's over the hole, the curve's midway, the
welding's at each corner, the lemniscate's at the crossing); the drift of the insertion's pause
stays 2 mm in all.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Demonstration", "make_demo", "with_orientation", "DEMO_KINDS", "PAUSES", "HAND_DOWN"]

#: The quaternion (w, x, y, z) of the Panda hand pointing down, ``diag(1, -1, -1)``.
HAND_DOWN = (0.0, 1.0, 0.0, 0.0)

DEMO_KINDS = ("insertion", "curve", "welding", "lemniscate")

#: The pause of each kind [s] (``make_demo(..., pause=None)``).
PAUSES = {"insertion": 4.0, "curve": 3.0, "welding": 1.0, "lemniscate": 2.0}


class Demonstration(NamedTuple):
    """A raw demonstration: ``t (N,)`` [s] and ``y (N, 3)`` [m]."""

    t: np.ndarray
    y: np.ndarray


def _min_jerk(u):
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def _bezier(points, u):
    p0, p1, p2, p3 = (np.asarray(p, dtype=float) for p in points)
    u = u[:, None]
    return (1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * p1 + 3 * (1 - u) * u**2 * p2 + u**3 * p3


def _tremor(n: int, rate: float, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """Band-limited (8-12 Hz) noise per axis, scaled to a peak of ``amplitude`` metres."""
    if amplitude == 0:
        return np.zeros((n, 3))
    spectrum = np.fft.rfft(rng.standard_normal((n, 3)), axis=0)
    freqs = np.fft.rfftfreq(n, d=1.0 / rate)
    spectrum[(freqs < 8.0) | (freqs > 12.0)] = 0.0
    signal = np.fft.irfft(spectrum, n=n, axis=0)
    return amplitude * signal / np.max(np.abs(signal))


def _lemniscate(a: float, centre, climb: float, turns):
    """``u -> (n, 3)``: the lemniscate of Bernoulli of half width ``a`` from angle ``turns[0]``
    to ``turns[1]`` (min-jerk in the angle), climbing ``climb`` per radian."""
    def curve(u):
        phi = turns[0] + _min_jerk(u) * (turns[1] - turns[0])
        r = a / (1.0 + np.sin(phi) ** 2)
        return np.asarray(centre) + np.stack([r * np.cos(phi), r * np.sin(phi) * np.cos(phi), climb * phi], axis=-1)

    return curve


def _segments(kind: str, pause: float):
    """(duration [s], curve(u) -> (n, 3)) pairs; the curve of a rest is constant."""
    line = lambda a, b: (lambda u: np.asarray(a) + _min_jerk(u)[:, None] * (np.asarray(b) - np.asarray(a)))  # noqa: E731
    rest = lambda p, drift=(0.0, 0.0, 0.0): (lambda u: np.asarray(p) + u[:, None] * np.asarray(drift))  # noqa: E731
    bezier = lambda pts: (lambda u: _bezier(pts, _min_jerk(u)))  # noqa: E731
    if kind == "insertion":
        home, above, hole = (0.45, -0.20, 0.40), (0.55, 0.15, 0.25), (0.55, 0.15, 0.10)
        drifted = (0.5515, 0.1514, 0.2500)
        return [
            (2.0, rest(home)),
            (3.0, bezier([home, (0.45, 0.00, 0.55), (0.60, 0.10, 0.35), above])),
            (pause, rest(above, np.subtract(drifted, above))),
            (2.0, line(drifted, hole)),
            (2.0, rest(hole)),
        ]
    if kind == "curve":
        a, b, c = (0.40, -0.30, 0.30), (0.55, 0.00, 0.50), (0.40, 0.30, 0.25)
        return [
            (2.0, rest(a)),
            (3.5, bezier([a, (0.70, -0.30, 0.35), (0.65, -0.10, 0.60), b])),
            (pause, rest(b)),
            (3.5, bezier([b, (0.45, 0.10, 0.40), (0.20, 0.25, 0.45), c])),
            (2.0, rest(c)),
        ]
    if kind == "welding":
        corners = [(0.40, -0.20, 0.15), (0.60, -0.20, 0.15), (0.60, 0.00, 0.15), (0.40, 0.00, 0.15), (0.40, 0.20, 0.15)]
        segments = [(2.0, rest(corners[0]))]
        for a, b in zip(corners[:-1], corners[1:]):
            segments += [(2.0, line(a, b)), (pause, rest(b))]
        return segments + [(1.0, rest(corners[-1]))]
    if kind == "lemniscate":
        centre, climb = (0.50, 0.00, 0.30), 0.1 / (1.25 * np.pi)
        first = _lemniscate(0.15, centre, climb, (0.0, 0.5 * np.pi))
        second = _lemniscate(0.15, centre, climb, (0.5 * np.pi, 1.25 * np.pi))
        return [(1.0, rest(first(np.zeros(1))[0])), (2.5, first), (pause, rest(second(np.zeros(1))[0])),
                (3.5, second), (1.0, rest(second(np.ones(1))[0]))]
    raise ValueError(f"kind must be one of {DEMO_KINDS}, got {kind!r}")


def make_demo(kind: str = "insertion", seed: int = 0, tremor: float = 0.0005, rate: float = 1000.0,
              pause: float | None = None) -> Demonstration:
    """Generate an embedded synthetic demonstration.

    Parameters
    ----------
    kind : one of :data:`DEMO_KINDS` (see the module docstring).
    seed : seed of the tremor.
    tremor : peak tremor amplitude per axis [m] (0.5 mm by default; below the authors'
        Delta = 6 mm, so spatial sampling filters it out).
    rate : sampling rate [Hz] (1 kHz like the authors' recordings).
    pause : length of the pauses [s] (default :data:`PAUSES`, the embedded demonstration).

    Returns
    -------
    Demonstration with ``t`` starting at 0.
    """
    if rate <= 0 or not np.isfinite(rate):
        raise ValueError(f"rate must be > 0, got {rate}")
    if tremor < 0 or not np.isfinite(tremor):
        raise ValueError(f"tremor must be >= 0, got {tremor}")
    if pause is not None and not (pause > 0 and np.isfinite(pause)):
        raise ValueError(f"pause must be > 0, got {pause}")
    pieces = []
    for duration, curve in _segments(kind, PAUSES.get(kind, 0.0) if pause is None else float(pause)):
        n = int(round(duration * rate))
        pieces.append(curve(np.arange(n) / n))
    pieces.append(pieces[-1][-1:])  # the final sample closes the last segment
    y = np.concatenate(pieces, axis=0)
    t = np.arange(len(y)) / rate
    rng = np.random.default_rng(seed)
    return Demonstration(t=t, y=y + _tremor(len(y), rate, tremor, rng))


def with_orientation(demo: Demonstration, turn=(0.5, 0.0, 0.8), start=HAND_DOWN) -> Demonstration:
    """``demo`` with a tool orientation that turns with the progress along its path.

    The orientation is ``exp(u turn) start`` with ``u`` in [0, 1] the fraction of the path
    length done, so it rests in the pauses and changes smoothly with the motion (and with the
    tremor, a little): a demonstration for the orientation GDMP (:mod:`gdmp_jax.orientation`).

    Parameters
    ----------
    demo : Demonstration with ``y (N, 3)``. turn : rotation vector [rad] of the whole turn,
        world frame (default 0.5 rad about x and 0.8 rad about z). start : (4,) initial
        ``(w, x, y, z)`` (default the hand pointing down).

    Returns
    -------
    Demonstration with ``y (N, 7)``: positions, then ``qw, qx, qy, qz``.
    """
    from gdmp_jax import quaternion as quat

    steps = np.linalg.norm(np.diff(demo.y[:, :3], axis=0), axis=1)
    u = np.concatenate([[0.0], np.cumsum(steps)]) / np.sum(steps)
    q = np.asarray(quat.multiply(quat.exp(u[:, None] * np.asarray(turn, dtype=float)), np.asarray(start, dtype=float)))
    return Demonstration(t=demo.t, y=np.concatenate([demo.y[:, :3], q / np.linalg.norm(q, axis=1, keepdims=True)], axis=1))
