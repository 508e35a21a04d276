"""``gdmp reproduce --via ... --sample N``: the paths of a skill fitted to several demonstrations.

``--via S X Y Z`` (repeatable) conditions the skill's weight Gaussian on passing ``(X, Y, Z)`` at
the fraction ``S`` of the arc length (``S = 0`` the start, 1 the goal); ``--sample N --seed K``
rolls out N paths drawn from the (conditioned) distribution instead of its mean, in one CSV with a
leading ``sample`` column. The summary gives, over the via-points (and samples), the largest
distance of the path itself at ``S`` (``via_path_error_m``) and of the rollout's closest time
point (``via_closest_m``).
"""

from __future__ import annotations

import numpy as np

from gdmp_jax.cli._common import TRAJECTORY_HEADER, trajectory_columns, write_csv

__all__ = ["MAX_DRAWS", "add_skill_flags", "uses_skill", "run_skill"]

#: The most paths ``--sample`` draws in one call (each one a rollout of its own).
MAX_DRAWS = 1000


def add_skill_flags(parser) -> None:
    """Add ``--via``, ``--sample`` and ``--seed`` to ``parser``."""
    parser.add_argument("--via", type=float, nargs=4, action="append", metavar=("S", "X", "Y", "Z"),
                        help="a point the path must pass at the fraction S in [0, 1] of its arc length (repeatable; "
                             "a model fitted to several demonstrations)")
    parser.add_argument("--sample", type=int, metavar="N",
                        help=f"roll out N paths drawn from the skill's distribution (a leading 'sample' column; "
                             f"N <= {MAX_DRAWS})")
    parser.add_argument("--seed", type=int, default=0, help="seed of --sample (default 0)")


def uses_skill(args) -> bool:
    """Whether ``args`` ask for the skill's distribution (``--via`` or ``--sample``)."""
    return args.via is not None or args.sample is not None


def _models(args, method: str, params) -> list:
    """The models to roll out: the (conditioned) mean, or ``--sample`` draws of it."""
    import jax

    from gdmp_jax.primitives.gdmp import condition_skill, sample_skill

    if method != "gdmp" or getattr(params, "skill", None) is None:
        raise ValueError("--via and --sample need a model fitted to several demonstrations (gdmp fit A.csv B.csv ...)")
    if args.sample is not None and not 1 <= args.sample <= MAX_DRAWS:
        raise ValueError(f"--sample must be in [1, {MAX_DRAWS}] (each draw is a rollout of its own), got {args.sample}")
    if args.via is not None:
        if args.start is not None or args.goal is not None:
            raise ValueError("--start and --goal would scale the path off its via-points: give them as --via 0 X Y Z "
                             "and --via 1 X Y Z")
        via = np.asarray(args.via, dtype=float)
        try:
            params = condition_skill(params, via[:, 0], via[:, 1:])
        except ValueError as exc:
            raise ValueError(f"--via: {exc}") from None
    if args.sample is None:
        return [params]
    return sample_skill(params, jax.random.key(args.seed), args.sample)


def run_skill(args, method: str, params, clock: dict) -> dict:
    """Roll out the models of ``--via``/``--sample`` under the skill's clock and write the CSV; the summary."""
    from gdmp_jax.primitives import get, reproduce
    from gdmp_jax.primitives.gdmp import via_distances

    models = _models(args, method, params)
    via = np.zeros((0, 4)) if args.via is None else np.asarray(args.via, dtype=float)
    rows, on_path, closest = [], [0.0], [0.0]
    for k, model in enumerate(models):
        traj = reproduce(get("gdmp"), model, args.start, args.goal, **clock)
        y = np.asarray(traj.y)
        cols = trajectory_columns(traj)
        rows.append(np.column_stack(([np.full(y.shape[0], k)] if args.sample is not None else []) + cols))
        if len(via):
            a, b = via_distances(model, y, via[:, 0], via[:, 1:])
            on_path.append(float(np.max(a)))
            closest.append(float(np.max(b)))
    header = (["sample"] if args.sample is not None else []) + list(TRAJECTORY_HEADER)
    table = np.concatenate(rows)
    write_csv(args.output, header, table.T)
    return {"output": args.output, "method": method, "steps": int(rows[0].shape[0]),
            "duration_s": float(traj.t[-1] - traj.t[0]), "orientation": False,
            "samples": len(models) if args.sample else 0, "via_points": len(via),
            "via_path_error_m": max(on_path), "via_closest_m": max(closest)}
