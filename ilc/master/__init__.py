"""The ILC master: the trial runner over an FMU and the trial loop."""

from .loop import DivergenceGuard, RunResult, run_ilc
from .runner import PLACEMENTS, TrialError, TrialRunner, closed_loop_parameters, time_grid

__all__ = ["TrialRunner", "TrialError", "time_grid", "closed_loop_parameters", "PLACEMENTS",
           "DivergenceGuard", "RunResult", "run_ilc"]
