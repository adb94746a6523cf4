"""Run a resolved problem on its FMU: the runner, the law, the trials, the metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..laws.base import LearningLaw, law_class
from ..laws.record import TraceSelection
from ..master.loop import RunResult, run_ilc
from ..master.runner import TrialRunner
from .config import Experiment
from .metrics import TrialMetrics, summary, trial_metrics
from .problem import Problem

__all__ = ["ExperimentResult", "build_law", "make_runner", "run_experiment",
           "verify_feedforward"]


def build_law(problem: Problem) -> LearningLaw:
    """The learning law of a problem, found in the law registry by ``law.type``."""
    return law_class(problem.law.type).from_problem(problem)


def make_runner(problem: Problem, feedback="problem", tolerance: float | None = None,
                fmu_path=None, instance=None) -> TrialRunner:
    """The :class:`~ilc.master.TrialRunner` of a problem (the caller closes it).

    Parameters
    ----------
    problem : Problem
    feedback : Gain or None, optional
        Overrides the problem's feedback (e.g. a law's own).
    tolerance : float, optional
        Overrides the experiment's FMU tolerance.
    fmu_path : str or Path, optional
        The same FMU elsewhere (a batch worker's extracted copy).
    instance : CoSimulation, optional
        An instance of that FMU to reuse (see :class:`~ilc.master.TrialRunner`).

    Returns
    -------
    TrialRunner
    """
    fb = problem.feedback if feedback == "problem" else feedback
    return TrialRunner(problem.fmu_path if fmu_path is None else fmu_path, problem.t, problem.x0,
                       parameters=problem.fmu_parameters, feedback=fb,
                       placement=problem.placement, actuation=problem.actuation,
                       tolerance=problem.tolerance if tolerance is None else tolerance,
                       interpolation=problem.interpolation, instance=instance,
                       sampling=problem.sampling)


@dataclass
class ExperimentResult:
    """A problem, its run and its per-trial metrics.

    Attributes
    ----------
    problem : Problem
    run : RunResult
        The kept records (the trace selection's trials), why it stopped, timings.
    metrics : list of TrialMetrics
        One per completed trial, kept or not: ``max_abs_error`` (Errors 1-4 of eq.
        18-19), ``rms_error``, ``max_tau``, ``reached``.
    summary : dict
        Convergence summary (:func:`ilc.experiment.metrics.summary`).
    law : str
        Description of the law that ran.
    """

    problem: Problem
    run: RunResult
    metrics: list[TrialMetrics]
    summary: dict
    law: str

    @property
    def experiment(self) -> Experiment:
        return self.problem.experiment

    @property
    def records(self):
        """The kept trials' records (``run.records``; see ``run.kept_trials``)."""
        return self.run.records

    def to_json(self) -> dict:
        """JSON-ready metrics (``metrics.json`` of ``ilc run``)."""
        return {"name": self.problem.name, "law": self.law, "stopped": self.run.stopped,
                "completed_trials": self.run.completed,
                "wall_time_s": self.run.wall_time, "step_time_s": self.run.step_time,
                "summary": self.summary, "per_trial": [m.to_dict() for m in self.metrics]}


def run_experiment(experiment: Experiment | Problem, progress=None,
                   law: LearningLaw | None = None, time_limit: float | None = None,
                   fmu_path=None, instance=None, keep_traces: str | TraceSelection | None = None,
                   trace_sink=None, metrics: list | None = None) -> ExperimentResult:
    """Run an experiment (or a resolved problem) on its FMU.

    Parameters
    ----------
    experiment : Experiment or Problem
        An experiment is resolved first.
    progress : callable(record), optional
        Called after each completed trial.
    law : LearningLaw, optional
        Overrides the law built from the problem; its ``feedback`` is the one
        applied.
    time_limit : float, optional
        Wall-time budget of the run (s), checked between trials.
    fmu_path, instance : optional
        Run on another copy of the problem's FMU, or on an existing instance of
        it (:func:`make_runner`).
    keep_traces : str or TraceSelection, optional
        Which trials keep their records: ``"first,last"`` (default),
        ``"every:K"``, ``"all"``, ``"none"`` or a combination
        (:meth:`ilc.laws.TraceSelection.parse`).  Metrics are taken of every
        trial as it completes.
    trace_sink : callable(record), optional
        Receives the kept records instead of ``run.records`` (e.g. a
        :class:`ilc.experiment.traces.TraceWriter`'s ``add``: traces streamed
        to disk).
    metrics : list, optional
        Receives each trial's :class:`TrialMetrics` as the trial completes,
        before ``progress`` is called (the result's ``metrics`` is this list):
        a caller that must keep the metrics of an interrupted run reads them
        here instead of computing them again.

    Returns
    -------
    ExperimentResult

    Raises
    ------
    ConfigurationError
        Before any trial, when the current-cycle loop's linearisation grows
        beyond what a trial can show (:meth:`Problem.check_continuous_loop`),
        or a feedback sampled in the master is unstable at the step
        (:meth:`Problem.check_sampled_loop`).
    """
    problem = experiment if isinstance(experiment, Problem) else experiment.resolve()
    if law is None:
        law = build_law(problem)
    problem.check_continuous_loop(law.feedback)
    problem.check_sampled_loop(law.feedback)
    e = problem.experiment
    selection = TraceSelection.parse(keep_traces)      # a bad selection fails before the FMU
    metrics = [] if metrics is None else metrics

    def on_trial(rec):
        metrics.append(trial_metrics(rec, tuple(e.target), problem.error_channels))
        if progress is not None:
            progress(rec)

    with make_runner(problem, law.feedback, fmu_path=fmu_path, instance=instance) as runner:
        run = run_ilc(runner, law, problem.reference, problem.trials,
                      disturbance=problem.disturbance_signal, guard=problem.guard(),
                      progress=on_trial, time_limit=time_limit, keep_traces=selection,
                      trace_sink=trace_sink, **_rig(problem))
    summ = summary(metrics, problem.error_channels, e.threshold, tuple(e.target))
    return ExperimentResult(problem, run, metrics, summ, law.describe())


def _rig(problem: Problem) -> dict:
    """The hardware configuration's per-trial noise, initial states and sensors for run_ilc."""
    if problem.hardware is None:
        return {}
    return {"noise": problem.noise, "initial_state": problem.initial_state,
            "measure": problem.measure}


def verify_feedforward(problem: Problem, u_ff: ArrayLike, tolerance: float = 1e-12,
                       instance=None) -> list[float]:
    """Max |Error 1..4| of one trial of ``u_ff`` re-simulated at a tight tolerance.

    The problem's current-cycle feedback is active, as during learning: this
    is the accuracy of the learned input independent of the learning runs'
    integrator tolerance.

    Parameters
    ----------
    problem : Problem
    u_ff : array_like, shape (N+1, 2)
        The feedforward to check (e.g. ``run.u_next`` or a record's ``u_ff``).
    tolerance : float, optional
        FMU integrator relative tolerance of the check.
    instance : CoSimulation, optional
        An instance of the problem's FMU to reuse (reset first; see
        :func:`make_runner`).

    Returns
    -------
    list of 4 floats
        ``max_t |Error j|`` for Errors 1-4.
    """
    with make_runner(problem, tolerance=tolerance, instance=instance) as runner:
        rec = runner.run_trial(u_ff, problem.reference, problem.disturbance_signal(1))
    return np.max(np.abs(rec.error), axis=0).tolist()
