"""Trace files of a run: every completed trial, as NPZ arrays or CSV rows."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import ConfigurationError
from ..plant.vocabulary import ERROR_NAMES, INPUT_NAMES, STATE_NAMES

__all__ = ["TRACE_FORMATS", "save_traces"]

TRACE_FORMATS = ("npz", "csv")
_ARRAYS = ("u_ff", "tau", "disturbance", "y", "y_ref", "error")


def save_traces(path, records, fmt: str = "npz") -> Path:
    """Write the completed trials' traces.

    ``npz``: arrays ``t`` (N+1,), ``trial`` (K,), and ``u_ff``, ``tau``,
    ``disturbance`` (K, N+1, 2), ``y``, ``y_ref``, ``error`` (K, N+1, 4).
    ``csv``: one row per trial and node.
    """
    path = Path(path)
    if fmt not in TRACE_FORMATS:
        raise ConfigurationError(f"format must be npz or csv, got {fmt!r}")
    if fmt == "npz":
        if records:
            arrays = {name: np.stack([getattr(r, name) for r in records]) for name in _ARRAYS}
            t = records[0].t
        else:
            arrays, t = {}, np.zeros(0)
        np.savez_compressed(path, t=t, trial=np.array([r.trial for r in records]), **arrays)
        return path
    header = (["trial", "t"] + [f"u_ff_{n.split('_', 1)[1]}" for n in INPUT_NAMES]
              + list(INPUT_NAMES) + list(STATE_NAMES) + [f"{n}_ref" for n in STATE_NAMES]
              + [n.replace(" ", "").lower() for n in ERROR_NAMES])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in records:
            block = np.column_stack([np.full(r.t.size, r.trial), r.t, r.u_ff, r.tau, r.y,
                                     r.y_ref, r.error])
            w.writerows(block.tolist())
    return path
