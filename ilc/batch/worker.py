"""The work of one batch experiment, on whichever process runs it.

Each process keeps its FMUs: extracted once into a folder of its own (from
the FMU's bytes, so a remote worker needs no shared file system) and
instantiated once, the instance reset between experiments
(:class:`WorkerFMUs`).  :func:`run_task` runs one resolved problem there and
returns an :class:`~ilc.batch.outcome.Outcome` whatever happens: a
configuration refusal becomes a ``refused`` outcome, an FMU failure, an
exception or the time limit a ``failed`` one, with its message; a stop of
the divergence guard a ``diverged`` one.
"""

from __future__ import annotations

import atexit
import fcntl
import hashlib
import io
import os
import shutil
import tempfile
import threading
import time
import traceback
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigurationError, FMUError
from ..experiment.problem import Problem
from ..experiment.run import build_law, run_experiment
from ..fmi.access import FMU, CoSimulation
from ..fmi.access3 import FMU3, fmi_version
from .outcome import Outcome

__all__ = ["FMUPackage", "Task", "WorkerFMUs", "worker_fmus", "close_worker_fmus",
           "remove_stale_folders", "run_task", "fmu_package", "TRACES", "FOLDER_PREFIX",
           "LOCK_NAME"]

#: the trace arrays kept per experiment (stacked over its trials)
TRACES = ("u_ff", "tau", "disturbance", "y", "y_ref", "error")


@dataclass(frozen=True)
class FMUPackage:
    """An FMU as bytes and their SHA-256: what travels to a worker once."""

    sha256: str
    data: bytes


def fmu_package(path) -> FMUPackage:
    """Read an FMU file into an :class:`FMUPackage`.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    FMUPackage
    """
    data = Path(path).read_bytes()
    return FMUPackage(hashlib.sha256(data).hexdigest(), data)


@dataclass(frozen=True)
class Task:
    """One planned experiment, resolved: plain data for a worker.

    Attributes
    ----------
    id, name : str
    values : dict
        The swept values.
    problem : Problem
    fmu_sha256 : str
        Which :class:`FMUPackage` the problem runs on.
    time_limit : float or None
        Wall-time budget (s).
    keep_traces : bool
        Return the traces with the outcome (the coordinator writes them).
    """

    id: str
    name: str
    values: dict
    problem: Problem
    fmu_sha256: str
    time_limit: float | None = None
    keep_traces: bool = False


#: prefix of a worker's extraction folder; the owning process id follows
FOLDER_PREFIX = "ilc-worker-"


#: the file each worker keeps locked (``flock``) in its folder while it runs
LOCK_NAME = ".owner.lock"


def _locked_by_another(folder: Path) -> bool:
    """Whether a running process holds the folder's owner lock (False: no lock file)."""
    try:
        fd = os.open(folder / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)            # closing releases a lock taken here
    return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:         # another user's live process
        return True
    return True


def remove_stale_folders(parent: str | Path | None = None) -> list[Path]:
    """Remove the extraction folders of worker processes that no longer run.

    A worker that is killed (a crashed FMU, SIGKILL, a Dask nanny's
    restart) runs no exit handler, so its folder stays; the next worker on
    the machine removes it.
    Only folders named ``ilc-worker-<pid>-*`` of this user are touched, and
    only when no process holds their owner lock (:data:`LOCK_NAME`, which a
    worker keeps while it runs: a process id alone can be another
    container's) and no process of that id runs here.

    Parameters
    ----------
    parent : path, optional
        Where the folders are (default: the temporary directory).

    Returns
    -------
    list of Path
        The folders removed.
    """
    parent = Path(tempfile.gettempdir() if parent is None else parent)
    removed = []
    for folder in parent.glob(f"{FOLDER_PREFIX}*-*"):
        pid = folder.name[len(FOLDER_PREFIX):].split("-", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid() or _alive(int(pid)):
            continue
        if _locked_by_another(folder):
            continue
        try:
            if folder.stat().st_uid != os.getuid():
                continue
        except OSError:
            continue
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(folder)
    return removed


class WorkerFMUs:
    """The FMUs of one process: extracted once, instantiated once per thread.

    The folder is removed by :meth:`close` (the Dask plugin's teardown, or at
    exit); one left by a killed process is removed by the next
    (:func:`remove_stale_folders`).
    """

    def __init__(self):
        remove_stale_folders()
        self._root = Path(tempfile.mkdtemp(prefix=f"{FOLDER_PREFIX}{os.getpid()}-"))
        # held until the process ends: tells a live worker from a dead one's leftovers
        self._owner_lock = os.open(self._root / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o600)
        fcntl.flock(self._owner_lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._fmus: dict[str, FMU] = {}
        self._instances: dict[tuple[str, int], CoSimulation] = {}
        self._lock = threading.RLock()
        self._packages: dict[str, FMUPackage] = {}
        atexit.register(self.close)

    def add(self, package: FMUPackage) -> None:
        """Keep ``package`` and extract it now (a worker's set-up), if not done yet.

        Instantiation waits for the first task that runs it: a broken FMU then
        fails that task, not the worker's set-up.

        Parameters
        ----------
        package : FMUPackage
        """
        self._packages[package.sha256] = package
        self._extract(package)

    def _extract(self, package: FMUPackage) -> FMU | FMU3:
        sha = package.sha256
        with self._lock:
            return self._extract_locked(package, sha)

    def _extract_locked(self, package: FMUPackage, sha: str) -> FMU | FMU3:
        if sha not in self._fmus:
            folder = self._root / sha[:16]
            with zipfile.ZipFile(io.BytesIO(package.data)) as z:
                z.extractall(folder)
            # FMI 2.0 or 3.0: both give .dir and .cosimulation(instance_name=...)
            self._fmus[sha] = FMU3(folder) if fmi_version(folder) == "3.0" else FMU(folder)
        return self._fmus[sha]

    def package(self, sha256: str) -> FMUPackage:
        """The package added under ``sha256``.

        Parameters
        ----------
        sha256 : str

        Returns
        -------
        FMUPackage
        """
        try:
            return self._packages[sha256]
        except KeyError:
            raise FMUError(f"FMU {sha256[:16]} was not shipped to this worker") from None

    def instance(self, package: FMUPackage) -> tuple[str, CoSimulation]:
        """The extracted folder and the instance of ``package`` (made on first use).

        Parameters
        ----------
        package : FMUPackage

        Returns
        -------
        folder : str
        instance : CoSimulation
        """
        fmu = self._extract(package)
        key = (package.sha256, threading.get_ident())   # an instance is not thread-safe
        with self._lock:
            if key not in self._instances:
                self._instances[key] = fmu.cosimulation(instance_name="ilc-batch")
            return fmu.dir, self._instances[key]

    def close(self) -> None:
        """Free the instances and remove the folders."""
        for inst in self._instances.values():
            inst.close()
        self._instances.clear()
        self._fmus.clear()
        shutil.rmtree(self._root, ignore_errors=True)
        if self._owner_lock is not None:
            os.close(self._owner_lock)
            self._owner_lock = None


_FMUS: WorkerFMUs | None = None


def worker_fmus() -> WorkerFMUs:
    """This process's :class:`WorkerFMUs` (made on first use).

    Returns
    -------
    WorkerFMUs
    """
    global _FMUS
    if _FMUS is None:
        _FMUS = WorkerFMUs()
    return _FMUS


def close_worker_fmus() -> None:
    """Close this process's :class:`WorkerFMUs`, if any (its folder removed)."""
    global _FMUS
    if _FMUS is not None:
        _FMUS.close()
        _FMUS = None


def run_task(task: Task, package: FMUPackage | None = None) -> Outcome:
    """Run one task on this process's instance of its FMU.

    Parameters
    ----------
    task : Task
    package : FMUPackage, optional
        The task's FMU (``package.sha256 == task.fmu_sha256``); default: the one
        a worker's set-up added (:class:`ilc.batch.dask_plugin.ShipFMUs`).

    Returns
    -------
    Outcome
    """
    t0 = time.perf_counter()
    problem = task.problem
    base = dict(id=task.id, name=task.name, experiment=problem.experiment.to_dict(),
                values=dict(task.values))
    try:
        fmus = worker_fmus()
        folder, instance = fmus.instance(package or fmus.package(task.fmu_sha256))
        law = build_law(problem)
        res = run_experiment(problem, law=law, time_limit=task.time_limit, fmu_path=folder,
                             instance=instance, keep_traces="all" if task.keep_traces else "none")
    except ConfigurationError as exc:      # e.g. a sampled loop refused at its step
        return Outcome(status="refused", error=str(exc),
                       wall_time=time.perf_counter() - t0, **base)
    except Exception as exc:               # reported, the batch goes on
        last = traceback.extract_tb(exc.__traceback__)[-1]
        return Outcome(status="failed", error=f"{type(exc).__name__}: {exc} "
                       f"({Path(last.filename).name}:{last.lineno})",
                       wall_time=time.perf_counter() - t0, **base)
    run = res.run
    status = ("failed" if run.timed_out or run.fmu_failed else
              "diverged" if run.stopped else "done")
    arrays = None
    if task.keep_traces and run.records:
        arrays = {name: np.stack([getattr(r, name) for r in run.records]) for name in TRACES}
        arrays["t"] = run.records[0].t
    return Outcome(status=status, error=run.stopped, wall_time=time.perf_counter() - t0,
                   trials=[m.to_dict() for m in res.metrics], arrays=arrays, **base)
