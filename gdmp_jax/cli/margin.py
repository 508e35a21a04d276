"""``gdmp margin``: phase margin, delay margin and crossover of the HIL loop (eq. 41)."""

from __future__ import annotations

from gdmp_jax.cli._common import subcommand


def add_parser(subparsers) -> None:
    """Add ``gdmp margin`` to ``subparsers``."""
    p = subcommand(subparsers, "margin", run, "phase margin, delay margin and crossover of the HIL loop (eq. 41)")
    p.add_argument("--m", type=float, required=True, help="admittance mass [kg]")
    p.add_argument("--b", type=float, required=True, help="admittance damping [N s/m]")
    p.add_argument("--t0", type=float, default=0.0, help="robot delay [s]")
    p.add_argument("--kh", type=float, default=300.0, help="human stiffness [N/m]")
    p.add_argument("--bh", type=float, default=10.0, help="human damping [N s/m]")


def run(args) -> dict:
    """The margins of :func:`gdmp_jax.stability.margins` at the loop of ``args``."""
    from gdmp_jax.stability import margins

    r = margins(args.m, args.b, args.t0, args.kh, args.bh)
    return {
        "m": args.m, "b": args.b, "t0": args.t0, "k_h": args.kh, "b_h": args.bh,
        "phase_margin_deg": float(r.phase_margin),
        "phase_margin_no_delay_deg": float(r.phase_margin_no_delay),
        "crossover_rad_s": float(r.crossover),
        "delay_margin_s": float(r.delay_margin),
    }
