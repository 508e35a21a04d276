"""Plain NumPy reference implementations, written as directly from the paper as possible.

They are slow on purpose (Python loops) and serve the tests and the benchmarks as the
independent check of the JAX implementations.
"""

from __future__ import annotations

import numpy as np

__all__ = ["spatial_sampling_numpy"]


def spatial_sampling_numpy(t, y, delta, append_last: bool = False):
    """Alg. 1 as written: walk the raw samples, drop a point whenever the chord reaches delta.

    Parameters
    ----------
    t : (N,) times. y : (N, p) positions. delta : float.

    Returns
    -------
    s, y_delta, t_delta : (M,), (M, p), (M,) arrays.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    points, times = [y[0].copy()], [t[0]]
    current = y[0].copy()
    i = 0
    n = len(t) - 1
    while i < n:
        a, b = y[i], y[i + 1]
        if np.linalg.norm(b - current) > delta:
            # Solve ||a + lam (b - a) - current|| = delta for the root in [0, 1].
            d, w = b - a, a - current
            qa, qb, qc = d @ d, 2 * d @ w, w @ w - delta**2
            lam = (-qb + np.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
            current = a + lam * d
            points.append(current.copy())
            times.append(t[i] + lam * (t[i + 1] - t[i]))
        else:
            i += 1
    s = delta * np.arange(len(points))
    if append_last and np.linalg.norm(y[-1] - points[-1]) > 0:
        s = np.append(s, s[-1] + np.linalg.norm(y[-1] - points[-1]))
        points.append(y[-1].copy())
        times.append(t[-1])
    return s, np.array(points), np.array(times)
