"""Per-trial error metrics (eq. 18-19) and convergence summaries.

Error 1, 2 are the position errors ``theta_ref - theta`` and Error 3, 4
the velocity errors ``omega_ref - omega`` of the pendulum (1, 3) and the
wheel (2, 4), i.e. the columns of ``TrialRecord.error``.
"""

import numpy as np

__all__ = ["ERROR_NAMES", "trial_metrics", "error_history", "first_below", "summary"]

ERROR_NAMES = ("Error 1", "Error 2", "Error 3", "Error 4")
ERROR_UNITS = ("rad", "rad", "rad/s", "rad/s")


def trial_metrics(record, tolerance=None):
    """Max |error| and RMS error of one trial, per error channel.

    Parameters
    ----------
    record : TrialRecord
    tolerance : (float, float), optional
        Position and velocity tolerance; adds ``reached`` (both met on the
        channels in ``record``).

    Returns
    -------
    dict
        ``trial``, ``max_abs`` (4 floats), ``rms`` (4 floats), ``max_tau``
        (largest |applied torque| per channel) and optionally ``reached``.
    """
    e = record.error
    out = {
        "trial": int(record.trial),
        "max_abs": np.max(np.abs(e), axis=0).tolist(),
        "rms": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "max_tau": np.max(np.abs(record.tau), axis=0).tolist(),
    }
    if tolerance is not None:
        pos, vel = tolerance
        m = out["max_abs"]
        out["reached"] = bool(max(m[0], m[1]) <= pos and max(m[2], m[3]) <= vel)
    return out


def error_history(records, channels=(0, 1, 2, 3)):
    """Max |error| and RMS per trial.

    Returns
    -------
    max_abs, rms : ndarray, shape (n_trials, 4)
    """
    if not records:
        return np.zeros((0, 4)), np.zeros((0, 4))
    max_abs = np.array([np.max(np.abs(r.error), axis=0) for r in records])
    rms = np.array([np.sqrt(np.mean(r.error**2, axis=0)) for r in records])
    return max_abs, rms


def first_below(values, threshold):
    """First trial (counted from 1) whose value is below ``threshold``, else None."""
    values = np.asarray(values, dtype=float)
    idx = np.nonzero(values < threshold)[0]
    return int(idx[0]) + 1 if idx.size else None


def summary(records, channels=(0, 1, 2, 3), threshold=1e-4, tolerance=(1e-6, 1e-6)):
    """Convergence summary of a run.

    Parameters
    ----------
    records : list of TrialRecord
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
    max_abs, rms = error_history(records)
    pos = [c for c in channels if c < 2]
    vel = [c for c in channels if c >= 2]
    out = {"trials": len(records), "channels": [int(c) for c in channels],
           "threshold": threshold, "tolerance": list(tolerance)}
    if not records:
        return out
    pos_hist = max_abs[:, pos].max(axis=1) if pos else np.zeros(len(records))
    vel_hist = max_abs[:, vel].max(axis=1) if vel else np.zeros(len(records))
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
