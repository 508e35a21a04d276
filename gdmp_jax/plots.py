"""Figures as PNG files (matplotlib, Agg backend)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gdmp_jax.path import evaluate  # noqa: E402

__all__ = ["plot_spatial_sampling", "plot_spatial_adaptation"]


def _valid(samples):
    c = int(samples.count)
    return np.asarray(samples.s)[:c], np.asarray(samples.y)[:c], np.asarray(samples.t)[:c]


def plot_spatial_sampling(t, y, samples, path, filename, coarse=None) -> str:
    """Fig. 4 style: raw samples and spatial samples per axis, the path, and ``gamma(t)``.

    Parameters
    ----------
    t, y : (N,), (N, 3) raw demonstration. samples : SpatialSamples. path : GeometricPath.
    coarse : optional SpatialSamples at a larger delta, drawn for comparison (Fig. 4b).
    """
    s, ys, ts = _valid(samples)
    grid = np.linspace(0.0, float(path.s_f), 400)
    fitted = np.asarray(evaluate(path, grid, order=0)[0])
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    ax = axes[0, 0]
    for i, name in enumerate("xyz"):
        ax.plot(t, y[:, i], lw=0.8, label=f"raw {name}")
        ax.plot(ts, ys[:, i], ".", ms=3)
    ax.set(xlabel="t [s]", ylabel="position [m]", title="(a) raw y_T (lines) and spatial samples (dots)")
    ax.legend(fontsize=7)
    ax = axes[0, 1]
    for i, name in enumerate("xyz"):
        ax.plot(s, ys[:, i], ".", ms=3)
        ax.plot(grid, fitted[:, i], lw=1, label=f"y*_{name}(s)")
    if coarse is not None:
        sc, yc, _ = _valid(coarse)
        for i in range(3):
            ax.plot(sc, yc[:, i], "kx", ms=4)
    ax.set(xlabel="s [m]", ylabel="position [m]", title="(b, c) spatial samples and fitted y*(s)")
    ax.legend(fontsize=7)
    ax = axes[1, 0]
    ax.plot(ts, s, ".-", ms=3)
    ax.set(xlabel="t [s]", ylabel="s [m]", title="(d) timing law s_k = gamma(t_k), strictly increasing")
    ax = axes[1, 1]
    chords = np.linalg.norm(np.diff(ys, axis=0), axis=-1)
    ax.plot(s[1:], chords * 1e3, ".", ms=3)
    ax.set_ylim(0.0, 1.2e3 * float(np.max(chords)))
    ax.set(xlabel="s [m]", ylabel="chord [mm]", title="chord length ||y_k - y_(k-1)|| = delta (eq. 19)")
    fig.tight_layout()
    fig.savefig(filename, dpi=110)
    plt.close(fig)
    return str(filename)


def plot_spatial_adaptation(adaptation, filename) -> str:
    """Fig. 3: (a) a new goal, (b) a new start, (c) an obstacle, in 3-D."""
    fig = plt.figure(figsize=(15, 5))
    orig = np.asarray(adaptation.original.y)
    panels = [
        ("(a) new goal", adaptation.new_goal, adaptation.goal, "goal"),
        ("(b) new start", adaptation.new_start, adaptation.start, "start"),
        ("(c) obstacle", adaptation.obstacle, None, None),
    ]
    for k, (title, traj, point, label) in enumerate(panels):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        ax.plot(*orig.T, "k--", lw=1, label="original")
        ax.plot(*np.asarray(traj.y).T, "b", lw=1.5, label="GDMP")
        if point is not None:
            ax.scatter(*point, color="r", s=30, label=f"new {label}")
        else:
            c = np.asarray(adaptation.obstacles.centres[0])
            r = float(adaptation.obstacles.radii[0])
            u, v = np.mgrid[0 : 2 * np.pi : 20j, 0 : np.pi : 10j]
            ax.plot_wireframe(
                c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v), c[2] + r * np.cos(v), color="r", lw=0.5
            )
        ax.set(title=title, xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(filename, dpi=110)
    plt.close(fig)
    return str(filename)
