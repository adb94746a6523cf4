"""The one progress printer: a line per completed trial."""

from __future__ import annotations

import sys

from ..master.loop import column_max_abs

__all__ = ["trial_printer"]


def trial_printer(label: str, n_trials: int, stream=None):
    """A ``progress(record)`` callback printing ``[label] trial k/n  max|E1..E4| = ...``."""
    stream = stream if stream is not None else sys.stdout
    width = len(str(n_trials))

    def progress(rec):
        m = column_max_abs(rec.error)
        print(f"[{label}] trial {rec.trial:{width}d}/{n_trials}  max|E1..E4| = "
              + " ".join(f"{v:.2e}" for v in m), file=stream, flush=True)

    return progress
