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

``import ilc`` imports nothing but this file: every name below (and every
sub-package) loads on first use, so a command starts, and answers Ctrl-C,
before the package's dependencies are imported; scipy comes with the laws
and analyses that need it (``ilc.NormOptimal``, the lifted models),
matplotlib where a figure is drawn.
"""

from ._lazy import lazy_exports

#: where each exported name lives (a sub-package or module of ``ilc``)
_EXPORTS = {
    **dict.fromkeys(("Plan", "load_plan", "run_batch"), "batch"),
    **dict.fromkeys(("BuildError", "ConfigurationError", "FMUError", "ILCError",
                     "SolverError"), "errors"),
    **dict.fromkeys(("Experiment", "ExperimentResult", "LawConfig", "Problem", "TrialMetrics",
                     "load_experiment", "run_experiment", "scenario"), "experiment"),
    "SCENARIOS": "experiment.scenarios",
    **dict.fromkeys(("LAWS", "PD", "Combined", "CurrentCycle", "D", "Gain", "LearningLaw",
                     "LiftedParts", "P", "PaperSteps", "PreviousCycle", "QFilter", "Repeat",
                     "TrialRecord", "law_class", "register_law", "NormOptimal"), "laws"),
    **dict.fromkeys(("TrialRunner", "run_ilc"), "master"),
    **dict.fromkeys(("Actuation", "upright_model"), "plant"),
    "__version__": "version",
}
#: the sub-packages and modules reachable as ``ilc.<name>`` before they are imported
_SUBMODULES = ("plant", "fmi", "analysis", "laws", "master", "experiment", "reports", "batch",
               "cli", "errors", "validate", "version")

__all__ = ["Plan", "load_plan", "run_batch", "Experiment", "LawConfig", "Problem",
           "ExperimentResult", "TrialMetrics",
           "load_experiment", "scenario", "SCENARIOS", "run_experiment", "Actuation",
           "upright_model", "TrialRunner", "run_ilc", "TrialRecord", "Gain", "P", "D", "PD",
           "QFilter", "LearningLaw", "LiftedParts", "LAWS", "register_law", "law_class",
           "CurrentCycle", "PreviousCycle", "Combined", "PaperSteps", "Repeat", "NormOptimal",
           "ILCError", "ConfigurationError", "FMUError", "BuildError", "SolverError",
           "__version__"]

__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS, _SUBMODULES)
