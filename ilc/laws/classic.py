"""The classic learning laws: previous-cycle, current-cycle, both, the paper's steps.

=======================  =============================================
law (``type``)           next feedforward ``u_{k+1}``
=======================  =============================================
``previous``             ``Q(u_k + L e_k(t + s h))``  (eq. 3, 6)
``current``              ``Q(u_k + u_fb,k)``, ``u_fb = L e_k(t)``
                         applied in trial k (eq. 5, 8, 9, 10)
``combined``             ``Q(u_k + u_fb,k + L_pc e_k(t + s h))``
``paper-steps``          the paper's Step 1-3 algorithm as written
``none``                 ``u_k`` (repeat the first feedforward)
=======================  =============================================

With the current-cycle term inside the FMU, ``u_k + u_fb,k`` is exactly
the applied torque the FMU reports (minus any disturbance torque), so the
stored input of eq. 8 is ``u_{k+1}(t) = tau_applied,k(t)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ConfigurationError
from ..plant.vocabulary import Actuation
from ..validate import number
from .base import LearningLaw, LiftedParts, register_law
from .operators import PD, Gain, QFilter, gain_matrix, shifted
from .record import TrialRecord

__all__ = ["PreviousCycle", "CurrentCycle", "Combined", "PaperSteps", "Repeat"]


def _check_shift(shift) -> int:
    if int(shift) != shift or shift < 0:
        raise ConfigurationError(f"shift must be a non-negative integer number of steps, "
                                 f"got {shift}")
    return int(shift)


def _check_gain(name: str, value, allow_none=False) -> Gain | None:
    if value is None and allow_none:
        return None
    if not isinstance(value, Gain):
        raise ConfigurationError(f"{name} must be a Gain (use P, D or PD), "
                                 f"got {type(value).__name__}")
    return value


def _validate_learning(options: dict[str, Any], actuation: Actuation,
                       keys=("learn_Kp", "learn_Kd")):
    """The learning-gain options: shapes, no row on an unactuated torque, not all zero."""
    gains = [actuation.check_gain(f"law.{k}", gain_matrix(f"law.{k}", options[k]))
             for k in keys]
    if not any(np.any(G) for G in gains):
        raise ConfigurationError(f"law.{', law.'.join(keys)}: the learning gains are all zero")
    if "learn_rate" in options:
        number("law.learn_rate", options["learn_rate"])
    if "shift" in options:
        number("law.shift", options["shift"], nonneg=True, integer=True)


def _learning(options: dict[str, Any]) -> Gain:
    return PD(options["learn_Kp"], options["learn_Kd"], options.get("learn_rate", 0.0))


_LEARNING_OPTIONS = {"learn_Kp": 0.0, "learn_Kd": 0.0, "learn_rate": 0.0, "shift": 1}


@register_law
class PreviousCycle(LearningLaw):
    """Previous-cycle (open-loop) ILC, ``u_{k+1}(t) = Q(u_k(t) + L e_k(t + s h))``.

    Parameters
    ----------
    learning : Gain
        Learning operator ``L`` (options ``learn_Kp``, ``learn_Kd``, ``learn_rate``).
    shift : int, optional
        Time shift ``s`` in steps (eq. 6 uses ``e_k(t+1)``: one step).
    q_filter : QFilter, optional
    stabilizer : Gain, optional
        Feedback applied during the trials to stabilise the (unstable)
        plant but *not* learnt into the feedforward.
    """

    type = "previous"
    options = _LEARNING_OPTIONS
    name = "previous-cycle"

    def __init__(self, learning: Gain, shift: int = 1, q_filter: QFilter | None = None,
                 stabilizer: Gain | None = None):
        self.learning = _check_gain("learning", learning)
        self.shift = _check_shift(shift)
        self.q_filter = q_filter
        self.feedback = _check_gain("stabilizer", stabilizer, allow_none=True)

    @classmethod
    def validate_options(cls, options, actuation):
        _validate_learning(options, actuation)

    @classmethod
    def from_problem(cls, problem):
        o = problem.law.options
        return cls(_learning(o), o["shift"], problem.law.q_filter(), problem.feedback)

    def update(self, record: TrialRecord) -> np.ndarray:
        """``Q(u_k + L e_k(t + s h))``: the learning operator on the shifted error.

        Parameters
        ----------
        record : TrialRecord
            Traces of the trial just run (trial k).

        Returns
        -------
        ndarray, shape (N+1, 2)
            The feedforward of trial k+1.
        """
        correction = self.learning(record.t, shifted(record.error, self.shift))
        return self._finish(record, record.u_ff + correction)

    def lifted_parts(self) -> LiftedParts:
        return LiftedParts(learning=self.learning, shift=self.shift)


@register_law
class CurrentCycle(LearningLaw):
    """Current-cycle (closed-loop) ILC, eq. 5 and 8-10.

    During trial k the runner applies ``tau = u_k + L e_k(t)`` (``L`` =
    ``feedback``); the law stores it: ``u_{k+1} = Q(u_k + u_fb,k)``.

    Parameters
    ----------
    feedback : Gain
        The current-cycle operator, e.g. ``D(400)`` (eq. 8),
        ``PD(80, 400)`` (eq. 9) or ``D(400, rate=0.8)`` (eq. 10).
    q_filter : QFilter, optional
    """

    type = "current"
    name = "current-cycle"
    needs_feedback = True

    def __init__(self, feedback: Gain, q_filter: QFilter | None = None):
        self.feedback = _check_gain("feedback", feedback)
        self.q_filter = q_filter

    @classmethod
    def from_problem(cls, problem):
        return cls(problem.feedback, problem.law.q_filter())

    def update(self, record: TrialRecord) -> np.ndarray:
        """``Q(u_k + u_fb,k)``: the applied feedforward plus the applied feedback.

        Parameters
        ----------
        record : TrialRecord
            Traces of the trial just run (trial k).

        Returns
        -------
        ndarray, shape (N+1, 2)
            The feedforward of trial k+1.
        """
        return self._finish(record, record.u_ff + record.u_fb)

    def lifted_parts(self) -> LiftedParts:
        return LiftedParts(stored_feedback=self.feedback)


@register_law
class Combined(LearningLaw):
    """Previous- and current-cycle ILC combined.

    ``u_{k+1}(t) = Q(u_k(t) + u_fb,k(t) + L_pc e_k(t + s h))`` with
    ``u_fb,k = L_cc e_k`` applied during trial k.

    Parameters
    ----------
    learning : Gain
        Previous-cycle operator ``L_pc``.
    feedback : Gain
        Current-cycle operator ``L_cc``.
    shift : int, optional
    q_filter : QFilter, optional
    """

    type = "combined"
    options = _LEARNING_OPTIONS
    name = "combined"
    needs_feedback = True

    def __init__(self, learning: Gain, feedback: Gain, shift: int = 1,
                 q_filter: QFilter | None = None):
        self.learning = _check_gain("learning", learning)
        self.feedback = _check_gain("feedback", feedback)
        self.shift = _check_shift(shift)
        self.q_filter = q_filter

    @classmethod
    def validate_options(cls, options, actuation):
        _validate_learning(options, actuation)

    @classmethod
    def from_problem(cls, problem):
        o = problem.law.options
        return cls(_learning(o), problem.feedback, o["shift"], problem.law.q_filter())

    def update(self, record: TrialRecord) -> np.ndarray:
        """``Q(u_k + u_fb,k + L_pc e_k(t + s h))``: both terms.

        Parameters
        ----------
        record : TrialRecord
            Traces of the trial just run (trial k).

        Returns
        -------
        ndarray, shape (N+1, 2)
            The feedforward of trial k+1.
        """
        correction = self.learning(record.t, shifted(record.error, self.shift))
        return self._finish(record, record.u_ff + record.u_fb + correction)

    def lifted_parts(self) -> LiftedParts:
        return LiftedParts(stored_feedback=self.feedback, learning=self.learning,
                           shift=self.shift)


@register_law
class PaperSteps(LearningLaw):
    """The paper's Step 1-3 algorithm, as it is written.

    With ``e[k] = r - y[k]`` the position error measured in trial k::

        u[k] = u[k-1] + Kp e[k] + Kd (e[k] - e[k-1])

    The "derivative" term is a difference between *iterations*, not a
    time derivative; before the first trial ``e[0] = 0``.  ``u[k-1]`` is
    the stored feedforward of the trial just run.

    Parameters
    ----------
    Kp, Kd : number, ``[pivot, motor]`` or 2x2 matrix
        Gains from the position errors ``[e1, e2]`` to the torques
        (options ``learn_Kp``, ``learn_Kd``).
    stabilizer : Gain, optional
        Feedback applied during trials but not learnt.
    """

    type = "paper-steps"
    options = {"learn_Kp": 0.0, "learn_Kd": 0.0}
    name = "paper Step 1-3"

    def __init__(self, Kp, Kd, stabilizer: Gain | None = None):
        self.Kp = gain_matrix("Kp", Kp)
        self.Kd = gain_matrix("Kd", Kd)
        self.feedback = _check_gain("stabilizer", stabilizer, allow_none=True)
        self._e_prev = None

    @classmethod
    def validate_options(cls, options, actuation):
        _validate_learning(options, actuation)

    @classmethod
    def from_problem(cls, problem):
        o = problem.law.options
        return cls(o["learn_Kp"], o["learn_Kd"], stabilizer=problem.feedback)

    def reset(self) -> None:
        self._e_prev = None

    def update(self, record: TrialRecord) -> np.ndarray:
        """``u_k + Kp e[k] + Kd (e[k] - e[k-1])`` on the position errors (Step 1-3).

        Parameters
        ----------
        record : TrialRecord
            Traces of the trial just run (trial k).

        Returns
        -------
        ndarray, shape (N+1, 2)
            The feedforward of trial k+1.
        """
        e = record.error[:, :2]
        e_prev = np.zeros_like(e) if self._e_prev is None else self._e_prev
        if e_prev.shape != e.shape:
            raise ConfigurationError("trial grid changed between iterations")
        u = record.u_ff + e @ self.Kp.T + (e - e_prev) @ self.Kd.T
        self._e_prev = e.copy()
        return u


@register_law
class Repeat(LearningLaw):
    """No learning: every trial repeats the first feedforward (over the feedback, if any)."""

    type = "none"
    name = "repeat"

    def __init__(self, feedback: Gain | None = None):
        self.feedback = _check_gain("feedback", feedback, allow_none=True)

    @classmethod
    def from_problem(cls, problem):
        return cls(problem.feedback)

    def update(self, record: TrialRecord) -> np.ndarray:
        """``u_k``: the feedforward of the trial just run, unchanged.

        Parameters
        ----------
        record : TrialRecord
            Traces of the trial just run (trial k).

        Returns
        -------
        ndarray, shape (N+1, 2)
            The feedforward of trial k+1.
        """
        return record.u_ff.copy()
