"""The signals of an experiment: reference trajectories and disturbance torques."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import cumulative_trapezoid

from ..plant.model import derived_constants
from ..plant.vocabulary import N_INPUTS

__all__ = ["reference", "free_wheel", "Disturbance"]


def reference(kind: str, t: ArrayLike, design: dict, amplitude: float = 0.2,
              frequency: float = 3.0) -> np.ndarray:
    """Reference outputs ``[theta1, theta2, omega1, omega2]`` on the grid ``t``.

    Parameters
    ----------
    kind : {"paper", "sine"}
        ``paper``: ``theta1 = sin 3t, theta2 = cos 3t`` (eq. 16-17);
        ``sine``: ``theta1 = amplitude sin(frequency t)``, the wheel free
        (:func:`free_wheel`).
    t : ndarray, shape (N+1,)
        Node grid.
    design : dict
        Design-model parameters (for the wheel reference of ``sine``).
    amplitude : float, optional
        ``sine``: amplitude of ``theta1`` (rad).
    frequency : float, optional
        ``sine``: angular frequency (rad/s).

    Returns
    -------
    ndarray, shape (N+1, 4)
    """
    t = np.asarray(t, dtype=float)
    if kind == "paper":
        return np.column_stack([np.sin(3 * t), np.cos(3 * t), 3 * np.cos(3 * t),
                                -3 * np.sin(3 * t)])
    th1 = amplitude * np.sin(frequency * t)
    om1 = amplitude * frequency * np.cos(frequency * t)
    th2, om2 = free_wheel(t, th1, om1, design)
    return np.column_stack([th1, th2, om1, om2])


def free_wheel(t, th1, om1, design: dict) -> tuple[np.ndarray, np.ndarray]:
    """Wheel trajectory of the design model when theta1 follows (th1, om1), tau_pivot = 0.

    From eq. 15 with ``tau_motor = mgl sin(theta1) - I theta1''``:
    ``theta2'' = (mgl sin(theta1) - (I + i2) theta1'') / i2``, wheel at rest at t = 0.
    """
    inertia, mgl, i2 = derived_constants(design)
    gravity = cumulative_trapezoid(mgl * np.sin(th1) / i2, t, initial=0.0)
    om2 = gravity - (inertia + i2) / i2 * (om1 - om1[0])
    th2 = cumulative_trapezoid(om2, t, initial=0.0)
    return th2, om2


@dataclass(frozen=True)
class Disturbance:
    """Disturbance torque on ``tau_pivot``: ``amplitude sin(frequency t + phase)``.

    ``kind`` ``"none"``: no disturbance; ``"repeating"``: the same every
    trial; ``"varying"``: amplitude scaled by ``1 + variation N(0, 1)`` and
    a uniform phase drawn per trial from ``seed`` (reproducible).
    """

    kind: str = "none"
    amplitude: float = 0.05
    frequency: float = 5.0
    phase: float = 0.0
    variation: float = 0.2
    seed: int = 0

    def _signal(self, t, amplitude, phase):
        out = np.zeros((t.size, N_INPUTS))
        out[:, 0] = amplitude * np.sin(self.frequency * t + phase)
        return out

    def signal(self, t, trial: int = 1) -> np.ndarray | None:
        """The torque ``(N+1, 2)`` of trial ``trial`` on the grid ``t`` (None without one)."""
        t = np.asarray(t, dtype=float)
        if self.kind == "none":
            return None
        if self.kind == "repeating":
            return self._signal(t, self.amplitude, self.phase)
        rng = np.random.default_rng([self.seed, trial])
        amp = self.amplitude * (1.0 + self.variation * rng.standard_normal())
        return self._signal(t, amp, self.phase + rng.uniform(0, 2 * np.pi))
