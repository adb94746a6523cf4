"""The sub-commands of ``ilc``: each takes the parsed options and returns an exit code."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..batch.coordinator import run_batch
from ..batch.store import Store
from ..errors import EXIT_STOPPED, ConfigurationError
from ..experiment.config import Experiment, load_experiment
from ..experiment.run import run_experiment
from ..experiment.scenarios import scenario
from ..fmi.build import build_fmus, export_fmus, fmu_path
from ..plant.vocabulary import MODEL_NAMES
from ..reports.analysis import analyze
from ..reports.demo import run_demo
from ..reports.progress import trial_printer
from ..reports.reproduce import reproduce
from ..reports.traces import save_traces

__all__ = ["cmd_build_fmu", "cmd_fmu", "cmd_demo", "cmd_run", "cmd_reproduce", "cmd_analyze",
           "cmd_batch", "experiment_from_args"]

LAW_OPTIONS = {"law": "type", "feedback": "feedback", "Kp": "Kp", "Kd": "Kd", "rate": "rate",
               "learn_Kp": "learn_Kp", "learn_Kd": "learn_Kd", "learn_rate": "learn_rate",
               "shift": "shift", "q_cutoff": "q_cutoff"}
TOP_OPTIONS = ("name", "configuration", "trials", "horizon", "step", "placement", "fmu",
               "tolerance", "interpolation", "torque_limit", "mismatch")


def base_experiment(config=None, scenario_name=None) -> Experiment | None:
    """The experiment of a ``--config`` file or a ``--scenario`` name (None if neither)."""
    if config and scenario_name:
        raise ConfigurationError("give either --config or --scenario, not both")
    if config:
        return load_experiment(config)
    if scenario_name:
        return scenario(scenario_name)
    return None


def experiment_from_args(args) -> Experiment:
    """The :class:`~ilc.experiment.Experiment` described by parsed ``ilc run`` options."""
    exp = base_experiment(args.config, args.scenario) or Experiment()
    changes = {k: getattr(args, k) for k in TOP_OPTIONS if getattr(args, k) is not None}
    law = {field: getattr(args, opt) for opt, field in LAW_OPTIONS.items()
           if getattr(args, opt) is not None}
    law.update(dict(args.law_options or ()))
    if law:
        changes["law"] = law
    if args.disturbance is not None:
        changes["disturbance"] = {"kind": args.disturbance}
    return exp.replace(**changes) if changes else exp


def cmd_build_fmu(args) -> int:
    """Build both FMUs with CMake into build/fmus/."""
    out = build_fmus(build_type="Debug" if args.debug_build else "Release")
    for name in MODEL_NAMES:
        print(out / f"{name}.fmu")
    return 0


def cmd_fmu(args) -> int:
    """Print where the FMUs are, or copy them into a folder for use in other FMI tools.

    'ilc fmu path [NAME]' prints the path of each FMU (or of NAME); 'ilc fmu
    export DIR' copies them into DIR.
    """
    if args.action == "export":
        if not args.arg:
            raise ConfigurationError("ilc fmu export needs the folder to copy the FMUs into")
        for path in export_fmus(args.arg):
            print(path)
        return 0
    for name in ([args.arg] if args.arg else MODEL_NAMES):
        print(fmu_path(name))
    return 0


def cmd_demo(args) -> int:
    """A short ILC demo on the ClosedLoop FMU, with a plot."""
    if args.trials < 1:
        raise ConfigurationError(f"--trials must be positive, got {args.trials}")
    res = run_demo(args.out, trials=args.trials)
    return EXIT_STOPPED if res.run.stopped else 0


def cmd_run(args) -> int:
    """Run one experiment from options or a TOML file; write traces, config and metrics.

    The experiment starts from --config FILE (TOML or JSON) or --scenario NAME
    or the defaults; options given on the command line override it. Output
    folder: config.json (the validated configuration), metrics.json (per-trial
    max/RMS errors, summary, timings) and traces.npz or traces.csv (every
    completed trial). A diverging run stops with a message, keeps its
    completed trials and exits with status 3.
    """
    exp = experiment_from_args(args)
    problem = exp.resolve()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(exp.to_dict(), indent=2))

    progress = None if args.quiet else trial_printer(exp.name, exp.trials)
    res = run_experiment(problem, progress=progress)
    save_traces(out / f"traces.{args.format}", res.records, args.format)
    (out / "metrics.json").write_text(json.dumps(res.to_json(), indent=2))
    s = res.summary
    print(f"{res.run.completed} trials in {res.run.wall_time:.2f} s; last trial max position "
          f"error {s.get('max_position', float('nan')):.3g} rad, max velocity error "
          f"{s.get('max_velocity', float('nan')):.3g} rad/s; wrote {out}")
    if res.run.stopped:
        print(f"ilc run: stopped: {res.run.stopped} (kept {res.run.completed} completed "
              f"trials)", file=sys.stderr)
        return EXIT_STOPPED
    return 0


def cmd_reproduce(args) -> int:
    """Run the paper's three scenarios (20 trials, T = 3 s, 1 ms steps) through the
    ClosedLoop FMU and write the figures, Table 2 and the report."""
    rep = reproduce(args.out, trials=args.trials, horizon=args.horizon, step=args.step,
                    keys=args.keys, tolerance=args.tolerance, verify=not args.no_verify,
                    extras=args.extras)
    stopped = rep.summary["stopped"]
    return EXIT_STOPPED if any(k in stopped for k in ("d-type", "pd-type", "exp-d-type")) else 0


def cmd_batch(args) -> int:
    """Run a plan of experiments, or report on a batch folder.

    'ilc batch PLAN.toml' expands the plan (grid and random samples), skips
    the experiments already in OUT/results.sqlite and runs the rest on Dask
    workers (a local cluster, or --scheduler), storing each as it finishes;
    then writes OUT/report.md and report.html. 'ilc batch status DIR' prints
    the counts; 'ilc batch export DIR --format csv|parquet' writes tables.
    """
    if args.target in ("status", "export"):
        if not args.folder:
            raise ConfigurationError(f"ilc batch {args.target} needs the batch folder")
        path = Path(args.folder) / "results.sqlite"
        if not path.is_file():
            raise ConfigurationError(f"no batch results in {args.folder} (no results.sqlite)")
        with Store(path, readonly=True) as store:
            if args.target == "export":
                for f in store.export(args.folder, args.format):
                    print(f)
                return 0
            counts = store.counts()
            print(", ".join(f"{k} {v}" for k, v in counts.items())
                  + f", pending {store.pending_count()} (of {store.planned_count()} planned)")
        return 0
    if args.folder:
        raise ConfigurationError(f"unexpected argument {args.folder!r} after the plan")
    store = run_batch(args.target, out=args.out, workers=args.workers,
                      scheduler=args.scheduler, traces=args.traces, quiet=args.quiet,
                      time_limit=args.time_limit)
    store.close()
    print(f"wrote {Path(args.out) / 'report.md'}")
    return 0


def cmd_analyze(args) -> int:
    """The linear convergence analysis report.

    With no experiment options: the paper's three laws and gains in both
    actuation readings, a norm-optimal law and the single-motor
    configurations. --config FILE (the same TOML as 'ilc run') or --scenario
    NAME analyses that one experiment instead; the other options override it.
    Writes report.md, report.html, PNG figures and analysis.json into --out.
    """
    say = None if args.quiet else (lambda s: print(f"[analyze] {s}", flush=True))
    overrides = {k: getattr(args, k) for k in ("trials", "horizon", "step")}
    experiments = None
    if args.config or args.scenario or args.interpolation is not None or args.placement:
        exp = base_experiment(args.config, args.scenario)
        if exp is None:
            raise ConfigurationError("--interpolation/--placement need --config or --scenario")
        changes = {k: v for k, v in overrides.items() if v is not None}
        for k in ("interpolation", "placement"):
            if getattr(args, k) is not None:
                changes[k] = getattr(args, k)
        experiments = [exp.replace(**changes) if changes else exp]
        overrides = {}
    analyze(experiments, out=Path(args.out), run=args.run, progress=say, **overrides)
    print(f"wrote {Path(args.out) / 'report.md'}")
    return 0
