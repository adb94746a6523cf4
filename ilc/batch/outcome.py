"""What one experiment of a batch produced: the record the coordinator stores."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["STATUSES", "Outcome"]

#: ``done``: ran to the end; ``diverged``: stopped by the divergence guard (its completed
#: trials kept); ``refused``: refused before its first trial (e.g. a sampled loop unstable at
#: its step); ``failed``: an FMU call failed, it raised, crashed its worker or ran out of time
STATUSES = ("done", "diverged", "refused", "failed")
#: the statuses a resumed batch does not run again (the others may be transient)
FINISHED = ("done", "diverged", "refused")


@dataclass(frozen=True)
class Outcome:
    """One finished experiment of a batch (plain data: it travels from a worker).

    Attributes
    ----------
    id : str
        The planned experiment's stable id (:attr:`ilc.batch.plan.PlannedExperiment.id`).
    name : str
    status : {"done", "diverged", "refused", "failed"}
    experiment : dict
        :meth:`ilc.Experiment.to_dict` of the experiment.
    values : dict
        The swept values ``{dotted key: value}``.
    error : str or None
        Why it stopped or failed (None when done).
    wall_time : float
        Seconds the experiment took on its worker.
    trials : list of dict
        One per completed trial: :meth:`ilc.experiment.TrialMetrics.to_dict`
        (``trial``, ``max_abs_error``, ``rms_error``, ``max_tau``, ``reached``).
    traces : str or None
        File of the traces, when kept (written by the coordinator).
    arrays : dict or None
        The traces themselves (``u_ff``, ``tau``, ``disturbance``, ``y``,
        ``y_ref``, ``error`` stacked over trials, and ``t``) on their way from a
        worker to the coordinator, when kept; never stored in the database.
    """

    id: str
    name: str
    status: str
    experiment: dict
    values: dict
    error: str | None = None
    wall_time: float = 0.0
    trials: list = field(default_factory=list)
    traces: str | None = None
    arrays: dict | None = None
