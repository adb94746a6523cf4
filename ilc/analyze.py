"""``ilc analyze``: the linear convergence analysis report.

With no experiment options: the paper's three laws and gains in both
actuation readings, a norm-optimal law and the single-motor
configurations (see :mod:`ilc.analysis_report`).  ``--config FILE`` (the
same TOML as ``ilc run``) or ``--scenario NAME`` analyses that one
experiment instead; the other options override it.  Writes ``report.md``,
PNG figures and ``analysis.json`` into ``--out``.
"""

from pathlib import Path

__all__ = ["add_parser"]


def add_parser(subparsers):
    p = subparsers.add_parser("analyze", help="linear convergence analysis report "
                              "(linearisation, conditions, lifted norms, predictions vs runs)")
    p.add_argument("--out", default="out/analyze", help="output folder (default out/analyze)")
    p.add_argument("--config", help="experiment file (TOML or JSON, as for 'ilc run')")
    p.add_argument("--scenario", help="analyse one named scenario (d-type, pd-type, "
                   "exp-d-type, single-motor, ...)")
    p.add_argument("--trials", type=int, help="trials per run")
    p.add_argument("--horizon", type=float, help="trial length T (s)")
    p.add_argument("--step", type=float, help="communication step h (s)")
    p.add_argument("--interpolation", type=int, help="input polynomial order 0, 1 or 2")
    p.add_argument("--placement", help="where the current-cycle feedback runs: fmu or master")
    p.add_argument("--no-run", dest="run", action="store_false",
                   help="conditions only, do not run the laws through the FMU")
    p.add_argument("--quiet", action="store_true", help="no progress messages")
    p.set_defaults(func=_cmd)


def _cmd(args):
    from .analysis_report import analyze

    say = None if args.quiet else (lambda s: print(f"[analyze] {s}", flush=True))
    overrides = {k: getattr(args, k) for k in ("trials", "horizon", "step")}
    experiments = None
    if args.config or args.scenario or args.interpolation is not None or args.placement:
        from .run import base_experiment

        exp = base_experiment(args.config, args.scenario)
        if exp is None:
            raise ValueError("--interpolation/--placement need --config or --scenario")
        changes = {k: v for k, v in overrides.items() if v is not None}
        for k in ("interpolation", "placement"):
            if getattr(args, k) is not None:
                changes[k] = getattr(args, k)
        experiments = [exp.replace(**changes) if changes else exp]
        overrides = {}
    analyze(experiments, out=Path(args.out), run=args.run, progress=say, **overrides)
    print(f"wrote {Path(args.out) / 'report.md'}")
    return 0
