"""The Dask side of a batch: a worker plugin that ships the FMUs and sets each worker up.

Imported only when a batch runs on Dask (dask is a heavy import).  The plugin
travels to every worker (and to workers that join later) with the FMUs'
bytes, so a cluster needs no shared file system; its set-up extracts and
imports the package and extracts each FMU once in that worker process, before any
task; the first task on an FMU instantiates it (once per worker).
"""

from __future__ import annotations

from distributed import WorkerPlugin

from .worker import FMUPackage, close_worker_fmus, worker_fmus

__all__ = ["ShipFMUs"]


class ShipFMUs(WorkerPlugin):
    """Worker plugin: ship the batch's FMUs and extract them on each worker at set-up.

    Parameters
    ----------
    packages : dict
        ``{sha256: FMUPackage}``.
    """

    name = "ilc-fmus"

    def __init__(self, packages: dict[str, FMUPackage]):
        self.packages = dict(packages)

    def setup(self, worker) -> None:
        """Called by Dask on each worker (``worker``: the ``distributed.Worker``)."""
        fmus = worker_fmus()
        for package in self.packages.values():
            fmus.add(package)

    def teardown(self, worker) -> None:
        """Called by Dask when the worker closes: free the instances, remove the folder.

        Now rather than at the interpreter's exit, which a worker that is then
        killed never reaches.
        """
        close_worker_fmus()
