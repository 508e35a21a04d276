"""Fig. 9: the minimum-time problem under the task-space limits (25), GDMP against the DMPs
the paper compares with (Sect. 5.1), every number measured from the trajectory each produced.

- gdmp: the exact minimum-time phase of the arc-length path (``gdmp_jax.min_time.topp``) gives T*.
- dmp: the classical DMP time-scaled to T* (tau = T*).
- tcdmp: the temporally coupled DMP with nominal duration T* and the same limits.
- rdmp: the RDMP driven by the min-time law of its own time phase x (the same solver on its
  path over x).
- dmp_p: DMP*_p, its QP solved at T* with per-axis bounds. The box inside the ball of (25),
  v / sqrt(3) and a / sqrt(3), is tried first; where that QP is infeasible at T* (it is on the
  embedded demonstration) the authors' per-axis formulation with the same numbers, |y_i'| <= v
  and |y_i''| <= a, is used, and the JSON says so (``dmp_p_bounds``).
- aldmp: the arc-length DMP driven by the min-time law of its lambda. Its reference is its DMP
  played along lambda (a table, not an RBF path), so the solver plans on an RBF path fitted to
  that reference over [0, L], the demonstration's arc length, where its own clock ends
  (``phase_path``, 600 kernels); the rollout follows the
  ALDMP's own reference, and the ratios measured on it show what the fit leaves out.

Every method gets one task, the demonstration's first and last points (``_common.one_task``):
the GDMP is fitted with ``append_last=True``, so its path ends exactly at the final point
(``_common.fit_for_task`` says why), and every rollout is given that start and goal. Each run
lasts its law's duration plus 1 s at rest. T_f is the last time the trajectory is more than
2 mm from that goal; the ratios are the maxima of ||y'|| / v_max and ||y''|| / a_max; the path
error is the distance of each point to the demonstrated path (the raw demonstration resampled
every 1 mm, nearest point on its segments). The table of Fig. 9c is derived with the thresholds
in ``THRESHOLDS``.

Usage: python experiments/fig09_min_time_comparison.py [--demo FILE] [--delta D]
       [--task-vmax V] [--task-amax A] [--intervals N] [--out DIR]
"""

import argparse
import os

import jax
import jax.numpy as jnp
import numpy as np
from _common import demonstration, fit_for_task, one_task, out_path, write_json


from gdmp_jax import primitives as P
from gdmp_jax.basis import uniform_basis
from gdmp_jax.min_time import limits
from gdmp_jax.min_time.topp import evaluate_at, topp
from gdmp_jax.path import fit_path
from gdmp_jax.primitives import phase_state
from gdmp_jax.primitives.timing import canonical, tabulated, temporal_coupling
from gdmp_jax.sampling import SpatialSamples, spatial_sampling

DT = 1e-3
SETTLE = 1.0
GOAL_RADIUS = 2e-3
#: Kernels and points of the RBF path that the min-time solver plans on for ALDMP (``phase_path``).
PHASE_PATH_BASIS, PHASE_PATH_POINTS = 600, 6000
#: Fig. 9c: reproduction if the path error stays below 5 mm; constraints if both ratios are
#: at most 1.02; optimal if T_f is within 2 % of T*.
THRESHOLDS = {"path_max_m": 5e-3, "ratio": 1.02, "T_f_over_T_star": 1.02}


def distance_to_polyline(points, poly, chunk=512):
    """Distance of each point ``(n, 3)`` to the polyline ``(m, 3)`` (nearest point on a segment)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
    out = []
    for start in range(0, len(points), chunk):
        p = points[start : start + chunk, None]
        u = np.clip(np.sum((p - a) * ab, axis=-1) / denom, 0.0, 1.0)
        out.append(np.min(np.linalg.norm(p - (a + u[..., None] * ab), axis=-1), axis=1))
    return np.concatenate(out)


def phase_path(name, params, task, x_f):
    """An RBF path through the reference of method ``name`` over its phase ``[0, x_f]`` on
    ``task`` (``PHASE_PATH_BASIS`` uniform kernels, least squares on ``PHASE_PATH_POINTS``
    points, ends exact): what the min-time solver plans on for a method whose reference is not
    a :class:`~gdmp_jax.path.GeometricPath`."""
    x = jnp.linspace(0.0, x_f, PHASE_PATH_POINTS)
    y = jax.vmap(lambda v: P.get(name).reference(params, phase_state(v), task).y)(x)
    samples = SpatialSamples(s=x, y=y, t=x, count=jnp.asarray(PHASE_PATH_POINTS), overflow=jnp.asarray(False))
    return fit_path(samples, PHASE_PATH_BASIS, make_basis=uniform_basis)


def min_time_law(path, lim, intervals=4000):
    """The exact minimum-time phase of ``path`` under (25) (``gdmp_jax.min_time.topp``, ``intervals``
    stages), evaluated on the DT grid (piecewise-quadratic s(t): s, sdot, sddot exactly), then
    SETTLE s at rest."""
    solution = topp(path, lim, n_intervals=intervals, active=("task_v", "task_a"))
    T = float(solution.T_f)
    n = int(np.ceil((T + SETTLE) / DT)) + 1
    s, sdot, sddot = evaluate_at(solution, jnp.minimum(jnp.arange(n) * DT, solution.T_f))
    rest = jnp.arange(n) * DT >= solution.T_f
    return tabulated(s, jnp.where(rest, 0.0, sdot), jnp.where(rest, 0.0, sddot)), n, T


def fit_dmp_p(t, y, T_star, v, a):
    """DMP*_p at ``T_star``: the box inside the ball first, else the authors' per-axis bounds;
    ``(params or None, notes)``."""
    notes = {}
    for norm_limits in (True, False):
        try:
            params = P.get("dmp_p").fit(t, y, duration=T_star, v_max=v, a_max=a, norm_limits=norm_limits)
        except ValueError as exc:
            notes["dmp_p_box_in_ball"] = str(exc)
            continue
        notes["dmp_p_bounds"] = "v/sqrt(3), a/sqrt(3) per axis" if norm_limits else "v, a per axis (box in the ball infeasible)"
        return params, notes
    return None, notes


def run_methods(t, y, delta, v, a, intervals=4000):
    """Every method's trajectory on :func:`one_task`: ``(T*, the min-time laws' durations,
    trajectories, notes)``."""
    lim = limits(task_v=v, task_a=a)
    task = one_task(y)
    fitted = fit_for_task(("gdmp", "dmp", "tcdmp", "rdmp", "aldmp"), t, y, delta)
    law, n, T_star = min_time_law(fitted["gdmp"].path, lim, intervals)
    runs = {"gdmp": (law, n)}
    steps = int(np.ceil((T_star + SETTLE) / DT)) + 1
    runs["dmp"] = (canonical(T_star, fitted["dmp"].alpha_x), steps)
    runs["tcdmp"] = (temporal_coupling(fitted["tcdmp"], task, T_star, v_max=v, a_max=a), 4 * steps)
    solved = {}
    planned = {"rdmp": fitted["rdmp"].path,
               "aldmp": phase_path("aldmp", fitted["aldmp"], task, fitted["aldmp"].dmp.tau)}
    for name, path in planned.items():
        law, n, solved[name] = min_time_law(path, lim, intervals)
        runs[name] = (law, n)
    params, notes = fit_dmp_p(t, y, T_star, v, a)
    if params is not None:
        fitted["dmp_p"] = params
        runs["dmp_p"] = P.get("dmp_p").clock(params, task, DT, None, SETTLE)
    trajectories = {name: P.rollout(P.get(name), fitted[name], law, n, DT, task) for name, (law, n) in runs.items()}
    return T_star, solved, trajectories, notes


def measure(traj, goal, v, a, polyline):
    """T_f to ``goal``, the limit ratios and the path error of one trajectory."""
    y = np.asarray(traj.y)
    far = np.flatnonzero(np.linalg.norm(y - goal, axis=-1) > GOAL_RADIUS)
    T_f = float(traj.t[far[-1] + 1]) if far.size and far[-1] + 1 < len(y) else float("inf") if far.size else 0.0
    dist = distance_to_polyline(y[::5], polyline)
    return {
        "T_f": T_f,
        "max_speed_ratio": float(np.max(np.linalg.norm(np.asarray(traj.ydot), axis=-1)) / v),
        "max_acc_ratio": float(np.max(np.linalg.norm(np.asarray(traj.yddot), axis=-1)) / a),
        "path_rms_m": float(np.sqrt(np.mean(dist**2))),
        "path_max_m": float(np.max(dist)),
    }


def table(methods, T_star):
    """Fig. 9c: each method's three booleans under ``THRESHOLDS``."""
    rows = {}
    for name, m in methods.items():
        rows[name] = {
            "trajectory reproduction": m["path_max_m"] <= THRESHOLDS["path_max_m"],
            "constraint satisfaction": max(m["max_speed_ratio"], m["max_acc_ratio"]) <= THRESHOLDS["ratio"],
            "optimal execution (min T)": m["T_f"] <= THRESHOLDS["T_f_over_T_star"] * T_star,
        }
    return rows


def plot(trajectories, demo_y, methods, rows, v, a, out_dir):
    from matplotlib.figure import Figure

    from gdmp_jax.plots import equal_axes_3d, save_figure, subplots

    files = []
    fig = Figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*demo_y[::20].T, "k", lw=2, label="demonstration")
    for name, tr in trajectories.items():
        ax.plot(*np.asarray(tr.y).T, lw=1, label=name)
    equal_axes_3d(ax, np.concatenate([demo_y] + [np.asarray(tr.y) for tr in trajectories.values()]))
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="Fig. 9a: paths under the limits (25)")
    ax.legend(fontsize=7)
    files.append(save_figure(fig, os.path.join(out_dir, "fig09a_paths.png"), dpi=120))

    fig, axes = subplots(3, 1, figsize=(8, 8), sharex=True)
    for name, tr in trajectories.items():
        t = np.asarray(tr.t)
        for ax, values in zip(axes, (tr.y, tr.ydot, tr.yddot)):
            ax.plot(t, np.asarray(values)[:, 2], lw=1, label=name)
    for ax, limit in zip(axes[1:], (v, a)):
        ax.axhline(limit, color="r", ls="--", lw=0.8)
        ax.axhline(-limit, color="r", ls="--", lw=0.8)
    axes[0].set(ylabel="z [m]", title="Fig. 9b: z position, velocity, acceleration (limits dashed)")
    axes[1].set(ylabel="z' [m/s]")
    axes[2].set(ylabel="z'' [m/s^2]", xlabel="t [s]")
    axes[0].legend(fontsize=7, ncol=3)
    files.append(save_figure(fig, os.path.join(out_dir, "fig09b_z_profiles.png"), dpi=120))

    columns = list(next(iter(rows.values())))
    fig, ax = subplots(figsize=(9, 0.5 + 0.4 * len(rows)))
    ax.axis("off")
    cells = [["yes" if rows[n][c] else "no" for c in columns] + [f"{methods[n]['T_f']:.2f}"] for n in rows]
    tab = ax.table(cellText=cells, rowLabels=list(rows), colLabels=columns + ["T_f [s]"], loc="center")
    tab.scale(1, 1.4)
    ax.set_title("Fig. 9c (reproduction: path error <= 5 mm; constraints: ratios <= 1.02; optimal: T_f <= 1.02 T*)",
                 fontsize=8)
    files.append(save_figure(fig, os.path.join(out_dir, "fig09c_table.png"), dpi=120, bbox_inches="tight"))
    return files


def compare(t, y, delta, v, a, intervals=4000):
    """Fig. 9 on the demonstration ``(t, y)``: ``(result for the JSON, trajectories)``, every
    method measured against the one goal ``y[-1]``."""
    T_star, solved, trajectories, notes = run_methods(t, y, delta, v, a, intervals)
    fine = spatial_sampling(t, y, 1e-3, append_last=True)
    polyline = np.asarray(fine.y)[: int(fine.count)]
    goal = np.asarray(one_task(y).goal)
    methods = {name: measure(tr, goal, v, a, polyline) for name, tr in trajectories.items()}
    for name, T in solved.items():
        methods[name]["T_min_time_law"] = T
    result = {"T_star": T_star, "limits": {"task_vmax": v, "task_amax": a}, "thresholds": THRESHOLDS,
              "goal": goal.tolist(), "delta": delta, "intervals": intervals,
              "methods": methods, "table": table(methods, T_star), "notes": notes}
    return result, trajectories


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demo", help="demonstration file or embedded kind, e.g. lemniscate (default: the embedded insertion demonstration)")
    ap.add_argument("--delta", type=float, default=0.006, help="spatial period of the GDMP [m]")
    ap.add_argument("--task-vmax", type=float, default=0.3, help="speed limit ||y'|| [m/s] (default 0.3)")
    ap.add_argument("--task-amax", type=float, default=1.0, help="acceleration limit ||y''|| [m/s^2] (default 1.0)")
    ap.add_argument("--intervals", type=int, default=4000, help="stages of the exact min-time solver (default 4000)")
    ap.add_argument("--out", default=out_path("fig09"), help="output folder")
    args = ap.parse_args()
    t, y = demonstration(args.demo)
    os.makedirs(args.out, exist_ok=True)
    v, a = args.task_vmax, args.task_amax
    result, trajectories = compare(t, y, args.delta, v, a, args.intervals)
    methods = result["methods"]
    result["figures"] = plot(trajectories, np.asarray(y), methods, result["table"], v, a, args.out)
    write_json(os.path.abspath(os.path.join(args.out, "fig09.json")), result)
    print(f"T* = {result['T_star']:.3f} s (v_max {v} m/s, a_max {a} m/s^2)")
    print(f"{'method':<8}{'T_f [s]':>9}{'speed':>8}{'acc':>8}{'path rms':>10}{'path max':>10}")
    for name, m in methods.items():
        print(f"{name:<8}{m['T_f']:>9.3f}{m['max_speed_ratio']:>8.3f}{m['max_acc_ratio']:>8.3f}"
              f"{1e3 * m['path_rms_m']:>8.2f}mm{1e3 * m['path_max_m']:>8.2f}mm")
    for key, note in result["notes"].items():
        print(f"{key}: {note}")


if __name__ == "__main__":
    main()
