"""Figures as PNG files.

The figures are :class:`matplotlib.figure.Figure` objects drawn without ``pyplot``, so that
nothing here selects a backend or keeps global figure state: importing this module leaves the
user's matplotlib set-up as it was.
"""

from __future__ import annotations

import os

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from gdmp_jax._constraints import CONSTRAINTS
from gdmp_jax._files import atomic_write

#: zlib's level for PNG files: Pillow's default (6) took a sixth of a figure's time for files
#: about 5 % smaller.
PNG_COMPRESSION = 1
#: The most intervals between ticks (so at most one tick more) on each axis of a 3-D panel
#: (:func:`equal_axes_3d`).
TICK_INTERVALS_3D = 5

__all__ = ["equal_axes_3d", "fixed_layout", "plot_spatial_sampling", "plot_spatial_adaptation", "plot_maps",
           "plot_loop_traces", "plot_nyquist", "save_figure", "subplots"]


def subplots(nrows: int = 1, ncols: int = 1, figsize=None, **kwargs):
    """``(fig, axes)`` as :func:`matplotlib.pyplot.subplots` gives them, without ``pyplot``."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def save_figure(fig, filename, dpi: int = 110, tight: bool = True, **savefig) -> str:
    """Lay out ``fig`` (``tight``) and write it to ``filename``, whole or not at all.

    ``savefig`` goes to :meth:`Figure.savefig` (e.g. ``bbox_inches="tight"``). A PNG is
    compressed at zlib's level 1 (:data:`PNG_COMPRESSION`). Returns the name.
    """
    if tight:
        fig.tight_layout()
    kind = os.path.splitext(os.fspath(filename))[1].lstrip(".").lower() or "png"
    if kind == "png":
        savefig = {"pil_kwargs": {"compress_level": PNG_COMPRESSION}, **savefig}
    with atomic_write(filename, "wb") as fh:
        fig.savefig(fh, dpi=dpi, format=kind, **savefig)
    return str(filename)


#: :func:`fixed_layout`'s margins and gaps [in] for :func:`plot_maps`: room for tick labels of up
#: to six characters on each colorbar (its right) and of five on the b axis, a title over each
#: panel and the figure's title. ``tight_layout`` took 31 % of a map's time (cProfile; docs/cli.md).
MAP_LAYOUT = {"left": 0.8, "right": 0.7, "bottom": 0.6, "top": 0.75, "wgap": 1.5, "hgap": 0.95}


def fixed_layout(fig, left: float = 1.05, right: float = 0.2, bottom: float = 0.6, top: float = 0.4,
                 wgap: float = 1.05, hgap: float = 0.85) -> None:
    """Lay out ``fig``'s grid of axes with margins and gaps in inches (the defaults: room for
    y tick labels of eight characters, an axis label and a title at matplotlib's default sizes).

    What :meth:`Figure.tight_layout` finds for the built-in figures, without its cost: it lays
    out every tick label once more before the drawing does, 30-45 % of each of these figures'
    CPU time (docs/cli.md).
    """
    width, height = fig.get_size_inches()
    grid = next((ax.get_subplotspec().get_topmost_subplotspec().get_gridspec() for ax in fig.axes
                 if ax.get_subplotspec()), None)  # topmost: a colorbar splits its axes' cell
    rows, cols = grid.get_geometry() if grid is not None else (1, 1)
    cell_w = (width - left - right - (cols - 1) * wgap) / cols
    cell_h = (height - bottom - top - (rows - 1) * hgap) / rows
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height,
                        wspace=wgap / cell_w, hspace=hgap / cell_h)


def equal_axes_3d(ax, points) -> None:
    """Give the 3-D axes ``ax`` one scale on x, y and z: a cube around ``points`` (..., 3), with
    at most :data:`TICK_INTERVALS_3D` intervals between ticks on each axis.

    Without it matplotlib stretches each axis to its own data range, so a sphere is drawn as an
    ellipsoid and distances along z cannot be compared with those along x. Its default of about
    eight ticks crowded the labels where two axes meet, and making the ticks was a quarter of a
    3-D figure's time (cProfile; docs/cli.md).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * max(float(np.max(hi - lo)), 1e-9)
    ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half),
           zlim=(centre[2] - half, centre[2] + half))
    ax.set_box_aspect((1.0, 1.0, 1.0))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(TICK_INTERVALS_3D, steps=[1, 2, 5, 10]))


def _curve(path):
    """``(s, y*(s))`` of a :class:`~gdmp_jax.path.GeometricPath`, or ``path`` where it is that pair."""
    if hasattr(path, "s_f"):
        from gdmp_jax.path import curve

        return curve(path)
    return path


def _valid(samples):
    c = int(samples.count)
    return np.asarray(samples.s)[:c], np.asarray(samples.y)[:c], np.asarray(samples.t)[:c]


def plot_spatial_sampling(t, y, samples, path, filename, coarse=None) -> str:
    """Fig. 4 style: raw samples and spatial samples per axis, the path, and ``gamma(t)``.

    Parameters
    ----------
    t, y : (N,), (N, 3) raw demonstration. samples : SpatialSamples.
    path : GeometricPath, or its :func:`~gdmp_jax.path.curve` ``(s, y*(s))`` (what a process
        without JAX draws, :mod:`gdmp_jax.cli._figures`).
    coarse : optional SpatialSamples at a larger delta, drawn for comparison (Fig. 4b).
    """
    s, ys, ts = _valid(samples)
    grid, fitted = _curve(path)
    fig, axes = subplots(2, 2, figsize=(11, 7))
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
    fixed_layout(fig)
    return save_figure(fig, filename, tight=False)


def plot_spatial_adaptation(adaptation, filename) -> str:
    """Fig. 3: (a) a new goal, (b) a new start, (c) an obstacle, in 3-D."""
    fig = Figure(figsize=(15, 5))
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
        equal_axes_3d(ax, np.concatenate([orig, np.asarray(traj.y)]))
        ax.legend(fontsize=7)
    # fixed margins: tight_layout cut the 3-D panels' titles off, and was 30-45 % of the figure's time
    fig.subplots_adjust(left=0.01, right=0.98, bottom=0.04, top=0.93, wspace=0.06)
    return save_figure(fig, filename, tight=False)


def plot_maps(result: dict, metric: str, filename, overlay: dict | None = None, title: str | None = None, cmap="viridis") -> str:
    """Maps of ``result[metric]`` over (m, b), one panel per combination of the other axes.

    Parameters
    ----------
    result : output of :func:`gdmp_jax.sweep.sweep_loops` or :func:`gdmp_jax.sweep.margin_map`,
        whose first two axes are ``m`` and ``b``.
    overlay : optional ``{"values": array of the same grid, "level": float, "label": str}``
        drawn as a contour line over each panel (e.g. the time-domain oscillation boundary).
    """
    import itertools

    axes = result["axes"]
    names = list(axes)
    if names[:2] != ["m", "b"]:
        raise ValueError(f"the first two grid axes must be m and b, got {names[:2]}")
    rest = names[2:]
    combos = list(itertools.product(*(range(len(axes[k])) for k in rest)))
    cols = min(len(combos), 4)
    rows = -(-len(combos) // cols)
    fig, panels = subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False)
    values = np.asarray(result[metric], dtype=float)
    finite = values[np.isfinite(values)]
    vmin, vmax = (np.percentile(finite, 1), np.percentile(finite, 99)) if finite.size else (0, 1)
    for ax, combo in zip(panels.ravel(), combos):
        index = (slice(None), slice(None)) + tuple(combo)
        mesh = ax.pcolormesh(axes["m"], axes["b"], values[index].T, shading="auto", vmin=vmin, vmax=vmax, cmap=cmap)
        if overlay is not None:
            ov = np.asarray(overlay["values"], dtype=float)[index].T
            if np.nanmin(ov) < overlay["level"] < np.nanmax(ov):
                ax.contour(axes["m"], axes["b"], ov, levels=[overlay["level"]], colors="w", linewidths=1.5)
        label = ", ".join(f"{k}={axes[k][i]:g}" for k, i in zip(rest, combo))
        ax.set(xlabel="m [kg]", ylabel="b [N s/m]", title=label)
        fig.colorbar(mesh, ax=ax)
    for ax in panels.ravel()[len(combos):]:
        ax.axis("off")
    fig.suptitle(title or metric + ("" if overlay is None else f" (white: {overlay['label']})"))
    fixed_layout(fig, **MAP_LAYOUT)
    return save_figure(fig, filename, dpi=100, tight=False)


def plot_loop_traces(traces: dict, filename) -> str:
    """Fig. 13: ``s(t)`` and ``P_r(t)`` for a few recorded loops ``{label: LoopRecord}``."""
    fig, (ax_s, ax_p) = subplots(2, 1, figsize=(9, 6), sharex=True)
    for label, tr in traces.items():
        ax_s.plot(np.asarray(tr.t), np.asarray(tr.s), label=label)
        ax_p.plot(np.asarray(tr.t), np.asarray(tr.power), lw=0.8, label=label)
    ax_s.set(ylabel="s [m]", title="stop at a point")
    ax_p.set(xlabel="t [s]", ylabel="P_r = F_r sdot [W]")
    ax_s.legend()
    fixed_layout(fig, hgap=0.3)  # the panels share t; room for an offset text ("1e6")
    return save_figure(fig, filename, tight=False)


def plot_nyquist(curves: dict, filename) -> str:
    """Fig. 15: Nyquist curves ``{label: L(j omega)}`` with the unit circle and -1."""
    fig, ax = subplots(figsize=(6, 6))
    for label, values in curves.items():
        values = np.asarray(values)
        ax.plot(values.real, values.imag, label=label)
    u = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(u), np.sin(u), "k:", lw=0.8)
    ax.plot([-1], [0], "r+", ms=12)
    ax.set(xlim=(-3, 1), ylim=(-3, 1), xlabel="Re L", ylabel="Im L", title="Nyquist of eq. (41)", aspect="equal")
    ax.legend(fontsize=8)
    return save_figure(fig, filename)


def plot_phase_profiles(phases: dict, filename) -> str:
    """Fig. 7: phase profiles ``{label: (t, s)}`` (the original timing law and min-time ones)."""
    fig, ax = subplots(figsize=(8, 4.5))
    for label, (t, s) in phases.items():
        ax.plot(np.asarray(t), np.asarray(s), label=label)
    ax.set(xlabel="t [s]", ylabel="s [m]", title="phase profiles")
    ax.legend()
    fixed_layout(fig)
    return save_figure(fig, filename, tight=False)


def plot_constraint_ratios(result, filename, title: str = "normalised profiles") -> str:
    """Fig. 8: each constraint group's ratio to its limit over time, and their envelope.

    ``result`` is one :class:`~gdmp_jax.min_time.MinTimePhase`; groups that never exceed 1e-6
    (unset limits) are left out. The envelope at 1 shows a limit active at every instant.
    """
    t, ratios = np.asarray(result.t), np.asarray(result.ratios)
    fig, ax = subplots(figsize=(8, 4.5))
    for k, name in enumerate(CONSTRAINTS):
        if ratios[:, k].max() > 1e-6:
            ax.plot(t, ratios[:, k], lw=1.2, label=name)
    ax.plot(t, ratios.max(axis=1), "k:", lw=1.0, label="max")
    ax.set(xlabel="t [s]", ylabel="|quantity| / limit", ylim=(0, 1.08), title=title)
    ax.legend(fontsize=8, ncol=4, loc="lower center")
    fixed_layout(fig)
    return save_figure(fig, filename, tight=False)
