"""Iterative learning control of an inertia wheel inverted pendulum.

The plant is a C-source FMI 2.0 FMU (``fmu/``); this package drives it
through fmpy (the ILC master), designs stabilising loops and checks the
learning laws' convergence conditions with python-control.

The public API for master scripts::

    import ilc
    exp = ilc.scenario("pd-type").replace(trials=3, **{"law.Kd": 200})
    problem = exp.resolve()                 # frozen, picklable
    result = ilc.run_experiment(problem)
    result.metrics[-1].max_abs_error        # Errors 1-4 (eq. 18-19) of the last trial

Sub-packages, bottom to top: :mod:`ilc.plant` (vocabulary from the FMU
specs, equations), :mod:`ilc.fmi` (build, open and linearise the FMUs),
:mod:`ilc.analysis` (lifted models, sampled loops, convergence conditions),
:mod:`ilc.laws` (operators, the law protocol and registry), :mod:`ilc.master`
(trial runner and loop), :mod:`ilc.experiment` (configuration, resolved
problem, scenarios, runs), :mod:`ilc.reports` (renderer, reproduction,
analysis report), :mod:`ilc.batch` (plans, Dask workers, the results store) and
:mod:`ilc.cli`.

``import ilc`` imports neither scipy nor matplotlib: the laws and analyses
that need scipy (``ilc.NormOptimal``, the lifted models) load on first use,
matplotlib where a figure is drawn.
"""

from .batch import Plan, load_plan, run_batch
from .errors import BuildError, ConfigurationError, FMUError, ILCError, SolverError
from .experiment import (
    Experiment,
    ExperimentResult,
    LawConfig,
    Problem,
    TrialMetrics,
    load_experiment,
    run_experiment,
    scenario,
)
from .experiment.scenarios import SCENARIOS
from .laws import (
    LAWS,
    PD,
    Combined,
    CurrentCycle,
    D,
    Gain,
    LearningLaw,
    LiftedParts,
    P,
    PaperSteps,
    PreviousCycle,
    QFilter,
    Repeat,
    TrialRecord,
    law_class,
    register_law,
)
from .master import TrialRunner, run_ilc
from .plant import Actuation, upright_model
from .version import __version__

__all__ = ["Plan", "load_plan", "run_batch", "Experiment", "LawConfig", "Problem",
           "ExperimentResult", "TrialMetrics",
           "load_experiment", "scenario", "SCENARIOS", "run_experiment", "Actuation",
           "upright_model", "TrialRunner", "run_ilc", "TrialRecord", "Gain", "P", "D", "PD",
           "QFilter", "LearningLaw", "LiftedParts", "LAWS", "register_law", "law_class",
           "CurrentCycle", "PreviousCycle", "Combined", "PaperSteps", "Repeat", "NormOptimal",
           "ILCError", "ConfigurationError", "FMUError", "BuildError", "SolverError",
           "__version__"]


def __getattr__(name):
    if name == "NormOptimal":   # its module imports scipy: loaded on first use
        from .laws import NormOptimal

        globals()[name] = NormOptimal
        return NormOptimal
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
