"""The resolved ILC problem: everything a run, a law and the analysis need, as plain data.

:meth:`Experiment.resolve <ilc.experiment.config.Experiment.resolve>` reads
the FMU's model description once (Table 1 defaults), designs the
current-cycle feedback and samples the reference and the initial state; the
result is frozen and picklable (numbers, numpy arrays, small frozen
dataclasses), so it can be shipped to another process.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..analysis.lifted import TrialModel
from ..analysis.sampled import check_sampled_loop
from ..errors import ConfigurationError
from ..laws.operators import Gain
from ..master.loop import DivergenceGuard
from ..plant.model import upright_model
from ..plant.vocabulary import Actuation

__all__ = ["Problem", "frozen_array"]


def frozen_array(a) -> np.ndarray:
    """A read-only float copy of ``a``.

    Parameters
    ----------
    a : array_like

    Returns
    -------
    ndarray
    """
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Problem:
    """A resolved experiment.

    Attributes
    ----------
    experiment : Experiment
        What it was resolved from (a copy; for reports and ``config.json``).
    actuation : Actuation
    t : ndarray, shape (N+1,)
        Node grid ``t_i = i h``.
    design : dict
        Design-model parameters (Table 1 from the FMU, overridden by
        ``experiment.parameters``).
    fmu_parameters : dict
        What the FMU is given: the design values times ``experiment.mismatch``.
    fmu_path : str
        The FMU the runs use (the ClosedLoop FMU when the feedback runs
        inside it, else the plant FMU).
    reference : ndarray, shape (N+1, 4)
        ``[theta1, theta2, omega1, omega2]`` reference (and its derivatives).
    x0 : ndarray, shape (4,)
        Initial state of every trial.
    disturbance : DisturbanceConfig
        The experiment's (frozen) disturbance; :meth:`disturbance_signal` samples it.
    feedback : Gain or None
        The designed current-cycle feedback.
    """

    experiment: Any            # the Experiment (its module imports this one)
    actuation: Actuation
    t: np.ndarray
    design: dict
    fmu_parameters: dict
    fmu_path: str
    reference: np.ndarray
    x0: np.ndarray
    disturbance: Any           # DisturbanceConfig (frozen): its signal(t, trial)
    feedback: Gain | None

    # --------------------------------------------------------------- views
    @property
    def name(self) -> str:
        return self.experiment.name

    @property
    def law(self):
        """The law configuration (``experiment.law``)."""
        return self.experiment.law

    @property
    def trials(self) -> int:
        return int(self.experiment.trials)

    @property
    def step(self) -> float:
        return float(self.experiment.step)

    @property
    def horizon(self) -> float:
        return float(self.experiment.horizon)

    @property
    def n_steps(self) -> int:
        return self.t.size - 1

    @property
    def placement(self) -> str:
        return self.experiment.placement

    @property
    def tolerance(self) -> float:
        return float(self.experiment.tolerance)

    @property
    def interpolation(self) -> int:
        return int(self.experiment.interpolation)

    @property
    def error_channels(self) -> tuple[int, ...]:
        return self.actuation.error_channels

    # ------------------------------------------------------------- derived
    def disturbance_signal(self, trial: int = 1) -> np.ndarray | None:
        """The disturbance torque of trial ``trial`` (None without one)."""
        return self.disturbance.signal(self.t, trial)

    def guard(self) -> DivergenceGuard:
        """The divergence guard of the experiment."""
        e = self.experiment
        return DivergenceGuard(torque_limit=e.torque_limit, growth=e.growth,
                               channels=self.error_channels)

    def trial_model(self, feedback: Gain | None | str = "problem") -> TrialModel:
        """The linear trial model on the design model, as the master runs the trials.

        Parameters
        ----------
        feedback : Gain, None or "problem"
            The current-cycle feedback the model applies: ``"problem"`` (the
            default) for the problem's own, a law's own gain, or None.

        Returns
        -------
        TrialModel
            With the problem's step, steps, placement, interpolation and actuation.
        """
        fb = self.feedback if feedback == "problem" else feedback
        return TrialModel(upright_model(self.design, self.actuation), self.step, self.n_steps,
                          fb, self.placement, self.interpolation, actuation=self.actuation)

    def check_sampled_loop(self, feedback: Gain | None | str = "problem") -> float | None:
        """Refuse a feedback sampled in the master that its step destabilises.

        The same criterion as the critical step of ``ilc analyze``
        (:mod:`ilc.analysis.sampled`), on the design model.
        """
        fb = self.feedback if feedback == "problem" else feedback
        if self.placement != "master" or fb is None:
            return None
        try:
            return check_sampled_loop(upright_model(self.design, self.actuation), fb,
                                      self.step, self.horizon, self.actuation)
        except ConfigurationError as exc:
            raise ConfigurationError(f"{self.name}: {exc}") from None

    def replace(self, **changes) -> Problem:
        """The problem of ``experiment.replace(**changes)`` (resolved again)."""
        return self.experiment.replace(**changes).resolve()
