"""The ILC loop: trials with a learning law, a divergence guard, the selected trials kept.

Every completed trial goes through ``progress`` (metrics are taken there);
its record is kept, or handed to a ``trace_sink``, only when the run's
trace selection asks for it (:class:`ilc.laws.record.TraceSelection`:
by default the first and the last trial), so memory does not grow with the
number of trials.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ConfigurationError
from ..laws.base import LearningLaw
from ..laws.record import TraceSelection, TrialRecord
from ..plant.vocabulary import INPUT_NAMES, N_INPUTS, STATE_NAMES
from .runner import TrialError, TrialRunner

__all__ = ["DivergenceGuard", "RunResult", "run_ilc", "column_max_abs"]

_OMEGA2 = STATE_NAMES.index("omega2")
_MOTOR = INPUT_NAMES.index("tau_motor")


def column_max_abs(trace: ArrayLike) -> np.ndarray:
    """``np.max(np.abs(trace), axis=0)``, bit for bit, for a trace of nodes by channels.

    The reduction down a column of a C-ordered (N+1, k) trace steps through memory k
    values at a time, one call of numpy's inner loop per node; a transposed copy
    (made absolute in place: one new array) reduces each channel in one contiguous
    sweep, several times faster at k = 2..4, which counts when it runs for every one
    of thousands of trials.

    Parameters
    ----------
    trace : array_like, shape (N+1, k)

    Returns
    -------
    ndarray, shape (k,)
    """
    columns = np.array(np.transpose(trace), order="C")      # always a copy
    return np.abs(columns, out=columns).max(axis=1)


@dataclass
class DivergenceGuard:
    """Stops a run whose trials diverge.

    Parameters
    ----------
    torque_limit : float
        Largest admissible applied torque magnitude (N m).
    growth : float
        Stop when a trial's largest error exceeds ``growth`` times the
        smallest largest-error of the earlier trials ...
    floor : float
        ... and is above ``floor`` (errors at round-off level may wobble).
    channels : tuple of int
        Error channels watched for growth (e.g. ``(0, 2)``: the pendulum
        only, when the wheel is free).
    speed_limit : float or None
        Largest admissible wheel speed ``|omega2|`` (rad/s); None: unchecked.
    motor_limit : float or None
        Largest admissible ``|tau_motor|`` (N m), the motor's own limit
        (the pivot channel may carry a larger disturbance); None: unchecked.
    """

    torque_limit: float = 1e3
    growth: float = 10.0
    floor: float = 1e-6
    channels: tuple = (0, 1, 2, 3)
    speed_limit: float | None = None
    motor_limit: float | None = None

    def __post_init__(self):
        for name in ("torque_limit", "growth"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ConfigurationError(f"{name} must be positive, got {v}")
        if not (self.floor >= 0):
            raise ConfigurationError(f"floor must be non-negative, got {self.floor}")

    def check(self, record: TrialRecord, previous_max_errors: Sequence[float],
              max_error: float | None = None) -> str | None:
        """A message when ``record`` shows divergence, else None.

        Parameters
        ----------
        record : TrialRecord
            The trial just run.
        previous_max_errors : sequence of float
            :meth:`max_error` of each earlier trial of the run (or only the
            smallest of them: the growth test compares with that).
        max_error : float, optional
            :meth:`max_error` of ``record``, when the caller has it already.

        Returns
        -------
        str or None
            Why the run should stop (non-finite outputs or torques, a torque
            above ``torque_limit``, or error growth), else None.
        """
        err = self.max_error(record) if max_error is None else max_error
        k = record.trial
        # whole-trace tests first (a NaN or Inf makes its column's max |tau| one): where
        # and when, node by node, only for a trial that fails them
        tau_max = column_max_abs(record.tau)
        if not (np.isfinite(record.y).all() and np.isfinite(tau_max).all()
                and (tau_max <= self.torque_limit).all()):
            finite = np.isfinite(record.y).all(axis=1) & np.isfinite(record.tau).all(axis=1)
            if not finite.all():
                i = int(np.argmin(finite))
                return (f"trial {k}: NaN/Inf in the outputs or torques from "
                        f"t={record.t[i]:.4g} s")
            big = np.abs(record.tau) > self.torque_limit
            i, j = np.argwhere(big)[0]
            return (f"trial {k}: applied torque {record.tau[i, j]:.4g} N m on channel "
                    f"{INPUT_NAMES[j]} at t={record.t[i]:.4g} s exceeds the "
                    f"limit {self.torque_limit:g} N m")
        if self.motor_limit is not None:
            over = np.abs(record.tau[:, _MOTOR]) > self.motor_limit
            if over.any():
                i = int(np.argmax(over))
                return (f"trial {k}: motor torque {record.tau[i, _MOTOR]:.4g} N m at "
                        f"t={record.t[i]:.4g} s exceeds the motor's limit "
                        f"{self.motor_limit:g} N m")
        if self.speed_limit is not None:
            fast = np.abs(record.y[:, _OMEGA2]) > self.speed_limit
            if fast.any():
                i = int(np.argmax(fast))
                return (f"trial {k}: wheel speed {record.y[i, _OMEGA2]:.4g} rad/s at "
                        f"t={record.t[i]:.4g} s exceeds the limit {self.speed_limit:g} rad/s")
        if len(previous_max_errors):
            best = float(np.min(previous_max_errors))
            if err > self.growth * best and err > self.floor:
                return (f"trial {k}: the error is growing over trials (max |error| {err:.3g}, "
                        f"more than {self.growth:g}x the best earlier trial's {best:.3g})")
        return None

    def max_error(self, record: TrialRecord) -> float:
        """Largest |error| of a trial over the watched channels.

        Parameters
        ----------
        record : TrialRecord

        Returns
        -------
        float
        """
        return float(np.max(column_max_abs(record.error)[list(self.channels)]))


@dataclass
class RunResult:
    """Outcome of :func:`run_ilc`.

    Attributes
    ----------
    records : list of TrialRecord
        The completed trials the trace selection kept, in order (none when
        they went to a ``trace_sink``).
    stopped : str or None
        Why the run stopped early (divergence or FMU failure), else None.
    u_next : ndarray or None
        The feedforward the law proposes after the last trial.
    wall_time : float
        Wall time of the whole run (s).
    step_time : float
        Wall time spent inside the stepping loops (s).
    timed_out : bool
        Whether the run stopped at its time limit.
    fmu_failed : bool
        Whether it stopped because an FMU call failed (not the divergence guard).
    trials_completed : int or None
        Number of completed trials (None: ``len(records)``, all kept).
    kept_trials : list of int
        The trial numbers whose records were kept or sent to the sink.
    """

    records: list = field(default_factory=list)
    stopped: str = None
    u_next: np.ndarray = None
    wall_time: float = 0.0
    step_time: float = 0.0
    timed_out: bool = False
    fmu_failed: bool = False
    trials_completed: int | None = None
    kept_trials: list = field(default_factory=list)

    @property
    def completed(self):
        """Number of completed trials (kept or not)."""
        return len(self.records) if self.trials_completed is None else self.trials_completed


def run_ilc(runner: TrialRunner, law: LearningLaw, y_ref: ArrayLike, n_trials: int,
            u0: ArrayLike | None = None,
            disturbance: ArrayLike | Callable[[int], np.ndarray | None] | None = None,
            guard: DivergenceGuard | None = None,
            progress: Callable[[TrialRecord], object] | None = None,
            time_limit: float | None = None,
            keep_traces: str | TraceSelection | None = None,
            trace_sink: Callable[[TrialRecord], object] | None = None,
            noise: Callable[[int], np.ndarray | None] | None = None,
            initial_state: Callable[[int], np.ndarray] | None = None,
            measure: Callable[[np.ndarray, int], np.ndarray] | None = None) -> RunResult:
    """Iterate trials: run, check, update the feedforward.

    Parameters
    ----------
    runner : TrialRunner
    law : LearningLaw
        Its ``feedback`` must be the one the runner applies.
    y_ref : ndarray, shape (N+1, 4)
        Reference outputs ``[theta1, theta2, omega1, omega2]`` on the node grid.
    n_trials : int
        Number of trials (fewer when the run stops early).
    u0 : ndarray, shape (N+1, 2), optional
        Feedforward of the first trial (zeros by default).
    disturbance : ndarray (N+1, 2) or callable(trial) -> ndarray, optional
        Disturbance torque; a callable gives a (possibly different) one
        per trial.
    guard : DivergenceGuard, optional
        Default: ``DivergenceGuard()``.
    progress : callable(record), optional
        Called after each completed trial.
    time_limit : float, optional
        Wall-time budget (s): no trial starts after it is spent (the run stops
        with ``timed_out`` set, its completed trials kept).
    keep_traces : str or TraceSelection, optional
        Which trials' records to keep: ``"first,last"`` (default),
        ``"every:K"``, ``"all"``, ``"none"`` or a comma-separated combination
        (:meth:`TraceSelection.parse`).  Every trial still goes through
        ``progress``.
    trace_sink : callable(record), optional
        Receives the kept records in order instead of ``RunResult.records``
        (e.g. :meth:`ilc.experiment.traces.TraceWriter.add`).  The last trial
        is sent when the run ends, also when it ends by an exception.
    noise : callable(trial) -> ndarray (N+1, 4) or None, optional
        The measurement noise of each trial's sampled controller
        (``TrialRunner.run_trial(noise=...)``).
    initial_state : callable(trial) -> ndarray (4,), optional
        The state each trial starts from (default: the runner's ``x0``).
    measure : callable(y, trial) -> ndarray (N+1, 4), optional
        The sensors: the record gets ``measured_error = y_ref - measure(y, k)``,
        the error a law on real hardware learns from (with the trial's noise).

    Returns
    -------
    RunResult
    """
    if int(n_trials) != n_trials or n_trials < 1:
        raise ConfigurationError(f"trials must be a positive integer, got {n_trials}")
    if law.feedback != runner.feedback:
        raise ConfigurationError("the runner does not apply the law's current-cycle feedback")
    selection = TraceSelection.parse(keep_traces)
    guard = guard or DivergenceGuard()
    rows = runner.n + 1
    u = np.zeros((rows, N_INPUTS)) if u0 is None else np.asarray(u0, dtype=float)
    law.reset()
    result = RunResult()
    t_start = time.perf_counter()
    step0 = runner.step_time
    best_error = ()     # the smallest max_error of the trials so far: all the guard compares with
    result.trials_completed = 0
    keep = result.records.append if trace_sink is None else trace_sink
    latest = None       # the newest record, kept until the next one in case it is the last

    def kept(rec):
        keep(rec)
        result.kept_trials.append(rec.trial)

    try:
        for k in range(1, int(n_trials) + 1):
            d = disturbance(k) if callable(disturbance) else disturbance
            try:
                x0 = None if initial_state is None else initial_state(k)
                rec = runner.run_trial(u, y_ref, d, trial=k,
                                       noise=None if noise is None else noise(k), x0=x0)
            except TrialError as exc:
                result.stopped = f"trial {k}: {exc}"
                result.fmu_failed = True
                break
            err = guard.max_error(rec)
            msg = guard.check(rec, best_error, max_error=err)
            if msg is not None and not np.isfinite(rec.y).all():
                result.stopped = msg   # an unusable trial is not kept
                break
            if measure is not None:
                rec.measured_error = rec.y_ref - measure(rec.y, k)
            result.trials_completed = k
            latest = None
            if selection.wants(k):
                kept(rec)
            elif selection.last:
                latest = rec
            best_error = (err,) if not best_error else (min(best_error[0], err),)
            if progress is not None:
                progress(rec)
            if msg is not None:
                result.stopped = msg
                break
            u = runner.actuation.apply(law.update(rec))
            result.u_next = u
            spent = time.perf_counter() - t_start
            if time_limit is not None and spent > time_limit and k < n_trials:
                result.stopped = (f"time limit of {time_limit:g} s reached after trial {k} "
                                  f"({spent:.3g} s)")
                result.timed_out = True
                break
    finally:
        if latest is not None:
            kept(latest)
        result.wall_time = time.perf_counter() - t_start
        result.step_time = runner.step_time - step0
    return result
