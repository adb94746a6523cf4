"""Run a plan: resolve its experiments, hand them to workers, store each result as it lands.

One code path from a laptop to a cluster: Dask distributed.  By default a
local cluster of processes, one per core; ``scheduler="tcp://HOST:PORT"``
runs the same plan on an existing Dask cluster; ``workers=0`` runs in this
process (debugging).  Problems and FMU bytes are shipped, never instances;
each worker extracts and instantiates its FMU once (:mod:`ilc.batch.worker`).
The coordinator alone writes the store, one transaction per finished
experiment, so an interrupted batch resumes where it stopped: experiments
already ``done``, ``diverged`` or ``refused`` are skipped.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import sys
import time
from pathlib import Path

from ..errors import ConfigurationError, ILCError
from ..experiment.config import experiment_fmu
from ..version import __version__
from .outcome import STATUSES, Outcome
from .plan import Plan, PlannedExperiment, load_plan
from .store import Store, atomic_savez, remove_partial
from .worker import FMUPackage, Task, fmu_package, run_task

__all__ = ["run_batch", "BatchProgress"]


class BatchProgress:
    """Experiments done/failed/total, trials per second and ETA: a bar on a terminal
    (tqdm), a plain line per experiment otherwise, nothing when quiet.

    Parameters
    ----------
    total : int
        Experiments to run.
    skipped : int
        Experiments already in the store.
    stream : file, optional
        Default: standard error.
    quiet : bool
    """

    def __init__(self, total: int, skipped: int = 0, stream=None, quiet: bool = False):
        self.total, self.skipped, self.quiet = total, skipped, quiet
        self.stream = sys.stderr if stream is None else stream
        self.counts = dict.fromkeys(STATUSES, 0)
        self.trials = 0
        self.startup = 0.0     # seconds to start the cluster and set its workers up
        self.t0 = time.perf_counter()
        self._bar = None
        if not quiet and total and getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm  # optional nicety: only on a terminal

            self._bar = tqdm(total=total, file=self.stream, unit="exp")

    def line(self) -> str:
        """The current state in one line."""
        n = sum(self.counts.values())
        spent = time.perf_counter() - self.t0
        rate = self.trials / spent if spent > 0 else 0.0
        eta = spent / n * (self.total - n) if n else float("nan")
        counts = ", ".join(f"{v} {k}" for k, v in self.counts.items())
        return (f"[batch] {n}/{self.total} ({counts}; {self.skipped} already stored), "
                f"{rate:.1f} trials/s, ETA {eta:.0f} s")

    def update(self, outcome: Outcome) -> None:
        """Count one finished experiment.

        Parameters
        ----------
        outcome : Outcome
        """
        self.counts[outcome.status] += 1
        self.trials += len(outcome.trials)
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.set_postfix_str(f"{self.counts['failed']} failed, "
                                      f"{self.trials / (time.perf_counter() - self.t0):.1f} "
                                      f"trials/s", refresh=False)
            self._bar.update(1)
        else:
            print(self.line(), file=self.stream, flush=True)

    def close(self) -> None:
        """Finish the bar."""
        if self._bar is not None:
            self._bar.close()


class _Tasks:
    """The planned experiments as tasks, resolved one at a time as they are handed out
    (memory stays flat in the number of experiments), and the FMUs they need."""

    def __init__(self, planned: list[PlannedExperiment], time_limit, traces):
        self.planned, self.time_limit, self.traces = planned, time_limit, traces
        self.packages: dict[str, FMUPackage] = {}
        self._sha: dict[str, str] = {}
        for p in planned:                      # every FMU first: the workers get them once
            self._sha_of(experiment_fmu(p.experiment))

    def _sha_of(self, path: str) -> str:
        if path not in self._sha:
            pkg = fmu_package(path)
            self._sha[path], self.packages[pkg.sha256] = pkg.sha256, pkg
        return self._sha[path]

    def __len__(self) -> int:
        return len(self.planned)

    def task(self, p: PlannedExperiment) -> Task | Outcome:
        """The task of ``p``, or the outcome of its refusal when it does not resolve."""
        try:
            problem = p.experiment.resolve()
        except ILCError as exc:
            return Outcome(id=p.id, name=p.experiment.name, status="refused",
                           experiment=p.experiment.to_dict(), values=dict(p.values),
                           error=str(exc))
        return Task(p.id, p.experiment.name, p.values, problem, self._sha_of(problem.fmu_path),
                    self.time_limit, self.traces)


def _lost(task: Task, exc: BaseException) -> Outcome:
    """The outcome of a task whose worker died (a crash in the FMU, a kill)."""
    return Outcome(id=task.id, name=task.name, status="failed",
                   experiment=task.problem.experiment.to_dict(), values=dict(task.values),
                   error=f"worker lost: {type(exc).__name__}: {exc}")


def _local_client(workers: int):
    import dask
    from dask.distributed import Client, LocalCluster

    # a task whose worker dies is not retried by the scheduler: the coordinator runs it
    # again alone (see _run_dask), so a crashing FMU takes down two workers, not four
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _run_dask(tasks: _Tasks, finish, workers, scheduler) -> float:
    """Run the tasks on Dask; return the seconds spent setting the cluster up."""
    from dask.distributed import Client, as_completed

    from .dask_plugin import ShipFMUs

    t0 = time.perf_counter()
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        client, cluster = _local_client(workers)
    try:
        client.register_plugin(ShipFMUs(tasks.packages))
        startup = time.perf_counter() - t0
        pending = list(reversed(tasks.planned))
        running = {}
        suspects = []
        done = as_completed()

        def submit(slots):
            while pending and len(running) < slots:
                task = pending.pop()
                if isinstance(task, PlannedExperiment):
                    task = tasks.task(task)
                    if isinstance(task, Outcome):      # refused while resolving
                        finish(task)
                        continue
                fut = client.submit(run_task, task, key=f"ilc-{task.id}-{len(suspects)}",
                                    pure=False)
                running[fut] = task
                done.add(fut)

        def collect(fut):
            task = running.pop(fut)
            try:
                outcome = fut.result()
            except Exception as exc:   # KilledWorker and the like
                fut.release()
                return task, exc
            fut.release()
            finish(outcome)
            return task, None

        # two tasks per worker thread: one running, one queued, so that no worker waits
        # for the coordinator, and the coordinator holds no more than it is about to store
        slots = max(1, 2 * sum(client.nthreads().values()))
        submit(slots)
        for fut in done:
            task, exc = collect(fut)
            if exc is not None:
                suspects.append(task)  # its worker died: maybe its fault, maybe a neighbour's
            submit(slots)
        # each suspect alone: a task that crashes its worker again failed; the others, lost
        # only because they sat on a crashing worker, now run to their end
        for task in suspects:
            pending.append(task)
            submit(1)
            task, exc = collect(next(done))
            if exc is not None:
                finish(_lost(task, exc))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return startup


def run_batch(plan: Plan | str | os.PathLike, out="out/batch", workers: int | None = None,
              scheduler: str | None = None, traces: bool = False, quiet: bool = False,
              time_limit: float | None = None, stream=None, report: bool = True) -> Store:
    """Run every experiment of a plan not yet in the results store of ``out``.

    Parameters
    ----------
    plan : Plan or path
        The plan, or its TOML file.
    out : str or Path
        Folder of ``results.sqlite``, the traces and the report.
    workers : int, optional
        Local worker processes (default: one per core); 0 runs in this process.
        Ignored with ``scheduler``.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:PORT``).
    traces : bool
        Keep every trial's traces (``OUT/traces/ID.npz``).
    quiet : bool
        No progress.
    time_limit : float, optional
        Wall-time budget per experiment (s), checked between trials; an
        experiment over it is ``failed``.
    stream : file, optional
        Where progress goes (default: standard error).
    report : bool
        Write ``OUT/report.md`` and ``report.html`` at the end.

    Returns
    -------
    Store
        The results store (open; the caller closes it).

    Raises
    ------
    ConfigurationError
        Before anything runs, for an invalid plan.
    """
    plan = plan if isinstance(plan, Plan) else load_plan(plan)
    if workers is not None and workers < 0:
        raise ConfigurationError(f"workers must be 0 or more, got {workers}")
    if time_limit is not None and not time_limit > 0:
        raise ConfigurationError(f"time_limit must be positive, got {time_limit}")
    planned = plan.expand()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = Store(out / "results.sqlite")
    if (out / "traces").is_dir():
        remove_partial(out / "traces")       # temporary files of a killed run
    batch_id = store.start_batch(plan.name, plan.to_dict(), __version__)
    finished = store.finished_ids()
    todo = [p for p in planned if p.id not in finished]
    try:
        tasks = _Tasks(todo, time_limit, traces)
    except Exception:
        store.close()
        raise
    progress = BatchProgress(len(tasks), len(planned) - len(todo), stream, quiet)

    def finish(outcome: Outcome) -> None:
        if outcome.arrays is not None:
            path = out / "traces" / f"{outcome.id}.npz"
            path.parent.mkdir(exist_ok=True)
            atomic_savez(path, **outcome.arrays)
            outcome = dataclasses.replace(outcome, traces=str(path), arrays=None)
        store.record(outcome, batch_id)
        progress.update(outcome)

    try:
        if workers == 0 and not scheduler:
            for p in tasks.planned:
                task = tasks.task(p)
                finish(task if isinstance(task, Outcome)
                       else run_task(task, tasks.packages[task.fmu_sha256]))
        elif len(tasks):
            progress.startup = _run_dask(tasks, finish, workers or os.cpu_count() or 1,
                                         scheduler)
    except BaseException:
        store.close()          # what is stored stays: a rerun resumes from there
        raise
    finally:
        progress.close()
    if report:
        from .report import write_report  # the renderer needs matplotlib: only when asked

        write_report(store, out)
    if not quiet:
        print(progress.line(), file=progress.stream, flush=True)
    return store
