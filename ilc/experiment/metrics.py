"""Per-trial error metrics (eq. 18-19) and convergence summaries.

Error 1, 2 are the position errors ``theta_ref - theta`` and Error 3, 4
the velocity errors ``omega_ref - omega`` of the pendulum (1, 3) and the
wheel (2, 4), i.e. the columns of ``TrialRecord.error``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ..laws.record import TrialRecord
from ..master.loop import column_max_abs
from ..plant.vocabulary import ERROR_NAMES, ERROR_UNITS, N_STATES

__all__ = ["ERROR_NAMES", "ERROR_UNITS", "TrialMetrics", "trial_metrics", "error_history",
           "first_below", "summary"]


@dataclass(frozen=True)
class TrialMetrics:
    """Metrics of one trial.

    Attributes
    ----------
    trial : int
    max_abs_error : tuple of 4 floats
        ``max_t |Error j|`` for Errors 1-4 (eq. 18-19).
    rms_error : tuple of 4 floats
        RMS of each error over the nodes.
    max_tau : tuple of 2 floats
        Largest |applied torque| per channel.
    reached : bool or None
        Whether the position and velocity tolerances are both met.
    """

    trial: int
    max_abs_error: tuple
    rms_error: tuple
    max_tau: tuple
    reached: bool | None = None

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"trial": self.trial, "max_abs_error": list(self.max_abs_error),
                "rms_error": list(self.rms_error), "max_tau": list(self.max_tau),
                "reached": self.reached}


def trial_metrics(record: TrialRecord, tolerance=None, channels=(0, 1, 2, 3)) -> TrialMetrics:
    """Max |error| and RMS error of one trial, per error channel.

    Parameters
    ----------
    record : TrialRecord
    tolerance : (float, float), optional
        Position and velocity tolerance; sets ``reached``.
    channels : sequence of int
        The error channels ``reached`` counts (``(0, 2)``: the pendulum's, with
        the wheel free).
    """
    e = record.error
    m = column_max_abs(e)
    reached = None
    if tolerance is not None:
        pos, vel = tolerance
        reached = bool(all(m[c] <= (pos if c < 2 else vel) for c in channels))
    return TrialMetrics(trial=int(record.trial), max_abs_error=tuple(map(float, m)),
                        rms_error=tuple(map(float, np.sqrt(np.mean(e**2, axis=0)))),
                        max_tau=tuple(map(float, column_max_abs(record.tau))),
                        reached=reached)


def error_history(metrics: Iterable[TrialMetrics | TrialRecord]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Max |error| and RMS per trial from :class:`TrialMetrics` (or records).

    Parameters
    ----------
    metrics : iterable of TrialMetrics or TrialRecord
        One per trial, in order; records are turned into metrics first.

    Returns
    -------
    max_abs, rms : ndarray, shape (n_trials, 4)
    """
    metrics = [m if isinstance(m, TrialMetrics) else trial_metrics(m) for m in metrics]
    if not metrics:
        return np.zeros((0, N_STATES)), np.zeros((0, N_STATES))
    return (np.array([m.max_abs_error for m in metrics]),
            np.array([m.rms_error for m in metrics]))


def first_below(values, threshold: float) -> int | None:
    """First trial (counted from 1) whose value is below ``threshold``, else None."""
    values = np.asarray(values, dtype=float)
    idx = np.nonzero(values < threshold)[0]
    return int(idx[0]) + 1 if idx.size else None


def summary(metrics: Sequence[TrialMetrics | TrialRecord],
            channels: Sequence[int] = (0, 1, 2, 3), threshold: float = 1e-4,
            tolerance: tuple[float, float] = (1e-6, 1e-6)) -> dict:
    """Convergence summary of a run.

    Parameters
    ----------
    metrics : list of TrialMetrics (or TrialRecord)
        One per trial, in order.
    channels : sequence of int
        Error channels that count (e.g. ``(0, 2)`` for the pendulum only).
    threshold : float
        For the first trial at which the position (velocity) error falls
        below it.
    tolerance : (float, float)
        Position and velocity tolerance for ``reached``.

    Returns
    -------
    dict
        ``trials``, ``final_max_abs``, ``final_rms`` (4 each), ``max_position``
        / ``max_velocity`` of the last trial over ``channels``,
        ``first_position_below`` / ``first_velocity_below`` (trial or None),
        ``reached`` and ``first_reached``.
    """
    max_abs, rms = error_history(metrics)
    pos = [c for c in channels if c < 2]
    vel = [c for c in channels if c >= 2]
    out = {"trials": len(max_abs), "channels": [int(c) for c in channels],
           "threshold": threshold, "tolerance": list(tolerance)}
    if not len(max_abs):
        return out
    n = len(max_abs)
    pos_hist = max_abs[:, pos].max(axis=1) if pos else np.zeros(n)
    vel_hist = max_abs[:, vel].max(axis=1) if vel else np.zeros(n)
    reached = (pos_hist <= tolerance[0]) & (vel_hist <= tolerance[1])
    out.update(
        final_max_abs=max_abs[-1].tolist(),
        final_rms=rms[-1].tolist(),
        max_position=float(pos_hist[-1]),
        max_velocity=float(vel_hist[-1]),
        first_position_below=first_below(pos_hist, threshold) if pos else None,
        first_velocity_below=first_below(vel_hist, threshold) if vel else None,
        reached=bool(reached[-1]),
        first_reached=first_below(~reached, 0.5),
    )
    return out
