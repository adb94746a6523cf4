"""Batches of experiments: plans, workers on Dask, a resumable SQLite results store, reports."""

from .coordinator import BatchProgress, run_batch
from .outcome import STATUSES, Outcome
from .plan import Plan, PlannedExperiment, experiment_id, load_plan
from .store import Store

__all__ = ["Plan", "PlannedExperiment", "load_plan", "experiment_id", "run_batch",
           "BatchProgress", "Store", "Outcome", "STATUSES"]
