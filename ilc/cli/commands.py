"""The sub-commands of ``ilc``: each takes the parsed options and returns an exit code."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

from ..batch.coordinator import run_batch
from ..batch.store import Store
from ..errors import EXIT_STOPPED, ConfigurationError, Terminated
from ..experiment.config import Experiment, experiment_fmu, load_experiment
from ..experiment.metrics import summary
from ..experiment.run import ExperimentResult, build_law, run_experiment
from ..experiment.scenarios import scenario
from ..experiment.traces import TRACE_FORMATS, TraceWriter
from ..fmi.access3 import FMI3_FOLDER, export_fmus3, fmi_version, fmu3_path
from ..fmi.build import build_fmus, export_fmus, fmu_path
from ..laws.record import TraceSelection
from ..master.loop import RunResult
from ..master.native import default_loop
from ..plant.vocabulary import MODEL_NAMES
from ..reports.progress import trial_printer
from .results import PathRewritingStream, ResultFolder, signals_deferred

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
    exp = exp.replace(**changes) if changes else exp
    return _with_fmi_version(exp, getattr(args, "fmi", None))


def _with_fmi_version(exp: Experiment, version: str | None) -> Experiment:
    """``--fmi 3``: the FMI 3.0 variant of the FMU the experiment runs on (``--fmi 2``: as is)."""
    if version is None:
        return exp
    if exp.fmu is not None:
        found = fmi_version(exp.fmu)
        if found is not None and found != f"{version}.0":
            raise ConfigurationError(f"--fmi {version}: the FMU {exp.fmu} is an FMI {found} FMU")
        return exp
    if version == "3":
        return exp.replace(fmu=str(fmu3_path(Path(experiment_fmu(exp)).stem)))
    return exp


def cmd_build_fmu(args) -> int:
    """Build the FMUs with CMake: FMI 2.0 into build/fmus/, FMI 3.0 into build/fmus/fmi3/."""
    versions = (args.fmi,) if getattr(args, "fmi", None) else ("2", "3")
    out = build_fmus(build_type="Debug" if args.debug_build else "Release",
                     extra_args=[f"-DILC_FMI_VERSIONS={';'.join(versions)}"])
    for version in versions:
        for name in MODEL_NAMES:
            print(out / (f"{name}.fmu" if version == "2" else f"{FMI3_FOLDER}/{name}.fmu"))
    return 0


def cmd_fmu(args) -> int:
    """Print where the FMUs are, or copy them into a folder for use in other FMI tools.

    'ilc fmu path [NAME]' prints the path of each FMU (or of NAME); 'ilc fmu
    export DIR' copies them into DIR.  With --fmi 3: the FMI 3.0 variants.
    """
    fmi3 = getattr(args, "fmi", "2") == "3"
    if args.action == "export":
        if not args.arg:
            raise ConfigurationError("ilc fmu export needs the folder to copy the FMUs into")
        paths = export_fmus3(args.arg) if fmi3 else export_fmus(args.arg)
        for path in paths:
            print(path)
        return 0
    for name in ([args.arg] if args.arg else MODEL_NAMES):
        print(fmu3_path(name) if fmi3 else fmu_path(name))
    return 0


def cmd_demo(args) -> int:
    """A short ILC demo on the ClosedLoop FMU, with a plot."""
    if args.trials < 1:
        raise ConfigurationError(f"--trials must be positive, got {args.trials}")
    from ..reports.demo import run_demo  # each report's modules load with its command

    folder = ResultFolder(args.out, "demo", args.force, ("demo.png", "demo.txt"),
                          legacy=("demo.txt",))
    with _written_or_discarded(folder), \
            contextlib.redirect_stdout(PathRewritingStream(sys.stdout, folder)):
        res = run_demo(folder.path, trials=args.trials)
        with signals_deferred():
            folder.commit(completed_trials=res.run.completed, stopped=res.run.stopped)
    return EXIT_STOPPED if res.run.stopped else 0


def cmd_run(args) -> int:
    """Run one experiment from options or a TOML file; write traces, config and metrics.

    The experiment starts from --config FILE (TOML or JSON) or --scenario NAME
    or the defaults; options given on the command line override it. Output
    folder: config.json (the validated configuration), metrics.json (per-trial
    max/RMS errors, summary, timings; every trial), traces.npz or traces.csv
    (the trials of --keep-traces, by default the first and the last, written
    as they complete) and manifest.json (written last). The folder is written
    beside --out and renamed into place at the end; an existing result is
    replaced only with --force. A diverging run stops with a message, keeps
    its completed trials and exits with status 3; an interrupted one (SIGINT,
    SIGTERM) keeps its completed trials in a folder marked partial and exits
    with 130 or 143.
    """
    exp = experiment_from_args(args)
    problem = exp.resolve()
    law = build_law(problem)
    problem.check_continuous_loop(law.feedback)     # refusals before the folder is touched
    problem.check_sampled_loop(law.feedback)
    keep = TraceSelection.parse(getattr(args, "keep_traces", None))
    trace_file = f"traces.{args.format}"
    folder = ResultFolder(args.out, "run", args.force,
                          ("config.json", "metrics.json")
                          + tuple(f"traces.{f}" for f in TRACE_FORMATS),
                          legacy=("config.json", "metrics.json"))
    out = folder.shown
    completed = []      # metrics of every completed trial (an interrupted run writes them)
    printer = None if args.quiet else trial_printer(exp.name, exp.trials)
    traces = TraceWriter(folder.path / trace_file, args.format)   # the kept trials, streamed

    try:
        folder.write_json("config.json", exp.to_dict())
        with default_loop(getattr(args, "trial_loop", None)):
            res = run_experiment(problem, progress=printer, law=law, keep_traces=keep,
                                 trace_sink=traces.add, metrics=completed)
    except KeyboardInterrupt as exc:
        with signals_deferred():
            if completed:
                part = _result_of(problem, law, completed, f"interrupted ({_signal_name(exc)})")
                traces.close(upto=len(completed))     # no traces of a trial without metrics
                folder.write_json("metrics.json", part.to_json())
                folder.commit(partial=True, completed_trials=len(completed),
                              planned_trials=exp.trials, stopped=part.run.stopped)
                exc.ilc_note = (f"kept the {len(completed)} completed trial(s) of {exp.trials} "
                                f"in {out} (manifest.json: partial)")
            else:
                traces.discard()
                folder.discard()
                exc.ilc_note = f"no trial completed; {out} left as it was"
        raise
    except BaseException:
        traces.discard()
        folder.discard()
        raise
    with _written_or_discarded(folder), signals_deferred():
        traces.close()
        folder.write_json("metrics.json", res.to_json())
        folder.commit(completed_trials=res.run.completed, planned_trials=exp.trials,
                      stopped=res.run.stopped)
    s = res.summary
    if res.run.completed:
        print(f"{res.run.completed} trials in {res.run.wall_time:.2f} s; last trial max "
              f"position error {s.get('max_position', float('nan')):.3g} rad, max velocity "
              f"error {s.get('max_velocity', float('nan')):.3g} rad/s; wrote {out}")
    else:
        print(f"no trial completed; wrote {out}")
    if res.run.stopped:
        print(f"ilc run: stopped: {res.run.stopped} (kept {res.run.completed} completed "
              f"trials)", file=sys.stderr)
        return EXIT_STOPPED
    return 0


def _signal_name(exc: BaseException) -> str:
    return "SIGTERM" if isinstance(exc, Terminated) else "SIGINT"


def _result_of(problem, law, metrics, stopped: str) -> ExperimentResult:
    """The result of the trials completed before an interruption (their metrics)."""
    e = problem.experiment
    run = RunResult(stopped=stopped, trials_completed=len(metrics))
    return ExperimentResult(problem, run, metrics,
                            summary(metrics, problem.error_channels, e.threshold,
                                    tuple(e.target)), law.describe())


class _written_or_discarded:
    """On any exception inside, discard the folder's temporary copy (``out`` untouched)
    and say so on an interruption."""

    def __init__(self, folder: ResultFolder):
        self.folder = folder

    def __enter__(self):
        return self.folder

    def __exit__(self, kind, exc, tb):
        if exc is None:
            return False
        committed = self.folder.path is None
        if not committed:
            self.folder.discard()
        if isinstance(exc, KeyboardInterrupt) and not hasattr(exc, "ilc_note"):
            # a signal held back during the final write arrives once the folder is in place
            exc.ilc_note = (f"the complete result is in {self.folder.shown}" if committed
                            else f"{self.folder.shown} left as it was")
        return False


def cmd_reproduce(args) -> int:
    """Run the paper's three scenarios (20 trials, T = 3 s, 1 ms steps) through the
    ClosedLoop FMU and write the figures, Table 2 and the report."""
    from ..reports.reproduce import reproduce

    folder = ResultFolder(args.out, "reproduce", args.force,
                          ("report.md", "report.html", "summary.json"),
                          legacy=("report.md", "summary.json"))
    with _written_or_discarded(folder):
        rep = reproduce(folder.path, trials=args.trials, horizon=args.horizon, step=args.step,
                        keys=args.keys, tolerance=args.tolerance, verify=not args.no_verify,
                        extras=args.extras, stream=PathRewritingStream(sys.stdout, folder))
        with signals_deferred():
            folder.commit(stopped=rep.summary["stopped"])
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
    _batch_folder(Path(args.out))
    try:
        store = run_batch(args.target, out=args.out, workers=args.workers,
                          scheduler=args.scheduler, traces=args.traces, quiet=args.quiet,
                          time_limit=args.time_limit)
    except KeyboardInterrupt as exc:
        # each finished experiment is its own committed transaction: the store stays whole
        exc.ilc_note = (f"the experiments finished so far are kept in "
                        f"{Path(args.out) / 'results.sqlite'}; rerun the plan to resume")
        raise
    store.close()
    print(f"wrote {Path(args.out) / 'report.md'}")
    return 0


def _batch_folder(out: Path) -> None:
    """Create a batch folder (resumable: reused as it is); its defects as one-line errors."""
    if out.exists() and not out.is_dir():
        raise ConfigurationError(f"--out {out} is a file, not a folder")
    store = out / "results.sqlite"
    if store.exists() and not store.is_file():
        raise ConfigurationError(f"--out {out}: {store} is not a regular file (a folder?); "
                                 f"remove it or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigurationError(f"--out {out}: cannot create the folder: "
                                 f"{exc.strerror}") from None


def cmd_analyze(args) -> int:
    """The linear convergence analysis report.

    With no experiment options: the paper's three laws and gains in both
    actuation readings, a norm-optimal law and the single-motor
    configurations. --config FILE (the same TOML as 'ilc run') or --scenario
    NAME analyses that one experiment instead; the other options override it.
    Writes report.md, report.html, PNG figures and analysis.json into --out.
    """
    from ..reports.analysis import analyze  # the analyses import scipy: only this command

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
    folder = ResultFolder(args.out, "analyze", args.force,
                          ("report.md", "report.html", "analysis.json"),
                          legacy=("report.md", "analysis.json"))
    with _written_or_discarded(folder):
        analyze(experiments, out=folder.path, run=args.run, hardware=args.hardware,
                progress=None if say is None else (lambda m: say(folder.rewrite(m))),
                **overrides)
        with signals_deferred():
            folder.commit()
    print(f"wrote {folder.shown / 'report.md'}")
    return 0
