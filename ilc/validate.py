"""Checks of configuration values: each failure names the field and the value."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np

from .errors import ConfigurationError

__all__ = ["number", "choice", "weights", "read_table"]


def number(name: str, value, positive=False, nonneg=False, integer=False):
    """``value`` as a float (an int with ``integer``), or a :class:`ConfigurationError`."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigurationError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigurationError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ConfigurationError(f"{name} must be positive, got {value!r}")
    if nonneg and v < 0:
        raise ConfigurationError(f"{name} must be non-negative, got {value!r}")
    if integer:
        if v != int(v):
            raise ConfigurationError(f"{name} must be an integer, got {value!r}")
        return int(v)
    return v


def choice(name: str, value, options):
    """``value`` if it is one of ``options``, else a :class:`ConfigurationError`."""
    if value not in options:
        raise ConfigurationError(f"{name} must be one of {', '.join(map(str, options))}; "
                                 f"got {value!r}")
    return value


def weights(name: str, value, size: int, positive=False) -> np.ndarray:
    """A number or ``size`` numbers as an array of ``size`` non-negative (positive) weights."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a number or {size} numbers, "
                                 f"got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ConfigurationError(f"{name} must be a number or {size} numbers, "
                                 f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or (positive and np.any(arr <= 0)):
        raise ConfigurationError(f"{name} must be finite and "
                                 f"{'positive' if positive else 'non-negative'}, "
                                 f"got {arr.tolist()}")
    return arr


def read_table(path, what: str) -> dict:
    """The table of a TOML file (JSON when the suffix is ``.json``).

    Parameters
    ----------
    path : str or Path
    what : str
        What the file holds, for the message (``"experiment"``, ``"plan"``).

    Returns
    -------
    dict

    Raises
    ------
    ConfigurationError
        When the file is missing or does not parse (the message names it).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigurationError(f"no {what} file {path}")
    text = path.read_bytes()
    try:
        return json.loads(text) if path.suffix == ".json" else tomllib.loads(text.decode())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigurationError(f"{path}: {exc}") from None
