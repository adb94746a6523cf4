"""The resolved ILC problem: everything a run, a law and the analysis need, as plain data.

:meth:`Experiment.resolve <ilc.experiment.config.Experiment.resolve>` reads
the FMU's model description once (Table 1 defaults), designs the
current-cycle feedback and samples the reference and the initial state; the
result is frozen and picklable (numbers, numpy arrays, small frozen
dataclasses), so it can be shipped to another process.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..analysis.sampled import check_sampled_loop, gain_weights, zoh
from ..errors import ConfigurationError
from ..laws.operators import Gain
from ..master.loop import DivergenceGuard
from ..master.runner import SampledFeedback
from ..plant.model import jacobian, upright_model
from ..plant.vocabulary import N_STATES, Actuation

if TYPE_CHECKING:   # the lifted model imports scipy: only when a trial model is built
    from ..analysis.lifted import TrialModel

__all__ = ["Problem", "frozen_array", "GROWTH_LIMIT", "continuous_loop_growth"]

#: largest growth over a trial allowed of the continuous closed loop's linearisation: 1/eps
#: of float64 (2**52), see :func:`continuous_loop_growth`
GROWTH_LIMIT = 1.0 / float(np.finfo(float).eps)


def continuous_loop_growth(sys, feedback: Gain, horizon: float,
                           actuation: Actuation) -> tuple[float, float]:
    """Growth over a trial of the continuous current-cycle loop's fastest-growing mode.

    The loop ``x' = (A - lambda(t) B K) x`` of the linearisation at the
    upright, at the smallest and the largest gain weight ``lambda = exp(n t)``
    met on the trial (as :mod:`ilc.analysis.sampled` does).

    The bound it is checked against (:data:`GROWTH_LIMIT`): a mode growing
    like ``exp(Re(s) t)`` multiplies whatever excites it, at the least the
    float64 round-off of the state (relative size ``eps = 2**-52``), by
    ``exp(Re(s) T)`` over the trial.  Up to ``1/eps`` the grown round-off
    stays below the state itself, so a trial still shows the instability in
    its traces (and the divergence guard can stop on it); beyond, every trial
    is amplified round-off, and the FMUs' L-stable integrator may even damp the
    mode and report bounded states (issue 14).  Slow instabilities are
    allowed, as the sampled criterion allows them: the paper's D-type loop
    (gravity's pole near +5e-3 1/s, growth 1.016 over 3 s), weak gains, even
    the open-loop plant (+6.9 1/s, 1e9 over 3 s).

    Parameters
    ----------
    sys : control.StateSpace
        Continuous model, the actuated torques as inputs (``upright_model``).
    feedback : Gain
        ``exp(n t) K``.
    horizon : float
        Trial length ``T`` (s).
    actuation : Actuation

    Returns
    -------
    rate : float
        Largest real part of the closed-loop poles over the weights (1/s).
    weight : float
        The gain weight where it is reached.
    """
    A, B = np.asarray(sys.A, float), np.asarray(sys.B, float)
    K = actuation.restrict(np.asarray(feedback.K, float))
    worst = None
    with np.errstate(over="ignore", invalid="ignore"):
        for w in gain_weights(float(feedback.rate), horizon):
            M = A - w * B @ K
            # a loop matrix that overflows float64 has no trial to show it: unbounded growth
            rate = float(np.max(np.linalg.eigvals(M).real)) if np.isfinite(M).all() else np.inf
            if worst is None or rate > worst[0]:
                worst = (rate, w)
    return worst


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
        The designed current-cycle feedback (with ``hardware``: the dlqr on
        the held, delayed model, :func:`ilc.laws.hardware.delayed_dlqr`).
    hardware : HardwareConfig or None
        The rig (:class:`ilc.experiment.config.HardwareConfig`) when enabled:
        :attr:`sampling`, :meth:`noise`, :meth:`measure` and
        :meth:`initial_state` give its controller, sensors and resets.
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
    hardware: Any = None       # HardwareConfig (frozen) or None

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
        """The divergence guard of the experiment (with ``hardware``: its motor limits)."""
        e = self.experiment
        hw = self.hardware
        if hw is None:
            return DivergenceGuard(torque_limit=e.torque_limit, growth=e.growth,
                                   channels=self.error_channels)
        return DivergenceGuard(torque_limit=e.torque_limit, growth=e.growth,
                               channels=self.error_channels, speed_limit=hw.wheel_speed_limit,
                               motor_limit=hw.motor_torque_limit)

    # ------------------------------------------------------------ hardware
    @property
    def sampling(self) -> SampledFeedback | None:
        """The sampled controller of the rig (period, delay, encoder quanta), or None."""
        hw = self.hardware
        if hw is None:
            return None
        return SampledFeedback(period=int(round(hw.sample_period / self.step)), delay=hw.delay,
                               quantum=hw.quantum())

    def controller(self) -> dict | None:
        """The rig's sampled controller as plain data (for certificates), or None.

        Returns
        -------
        dict or None
            ``Ad``, ``Bd``: the upright linearisation of the design model
            (4 states, the motor torque as input) held over one controller
            period; ``K`` (1x4), ``K_prev`` (1x1): ``c_i = K (r_i - y_meas_i) -
            K_prev c_{i-1}`` on the motor; ``period_s``,
            ``step``, ``delay`` (samples), ``quantum`` (4 encoder steps, 0:
            exact), ``noise_sigma`` (4 standard deviations).
        """
        hw = self.hardware
        if hw is None:
            return None
        A, B = jacobian(self.design, actuation=self.actuation)
        Ad, Bd = zoh(A, B, hw.sample_period)
        motor = self.actuation.channels[0]
        return {"Ad": Ad, "Bd": Bd, "K": np.array(self.feedback.K[motor:motor + 1]),
                "K_prev": np.array(self.feedback.K_prev[motor:motor + 1, motor:motor + 1]),
                "period_s": float(hw.sample_period), "step": self.step, "delay": int(hw.delay),
                "quantum": np.array(hw.quantum()), "noise_sigma": np.array(hw.noise, float)}

    def noise(self, trial: int) -> np.ndarray | None:
        """Measurement noise of trial ``trial`` on the node grid, shape (N+1, 4), or None.

        A new realisation per trial, reproducible from ``hardware.noise_seed``
        (``numpy.random.default_rng([seed, trial])``); the same sensor reading
        feeds the controller and the error the law learns from.
        """
        hw = self.hardware
        if hw is None or not any(hw.noise):
            return None
        rng = np.random.default_rng([int(hw.noise_seed), int(trial)])
        return rng.standard_normal((self.t.size, len(hw.noise))) * np.asarray(hw.noise, float)

    def measure(self, y, trial: int) -> np.ndarray:
        """What the rig's sensors read of the states ``y`` in trial ``trial``.

        Each state rounded to its encoder step (half up, as the controller
        does), plus the trial's noise (:meth:`noise`).

        Parameters
        ----------
        y : ndarray, shape (N+1, 4)
        trial : int

        Returns
        -------
        ndarray, shape (N+1, 4)
        """
        y = np.asarray(y, dtype=float)
        if self.hardware is None:
            return y
        q = np.asarray(self.hardware.quantum())
        safe = np.where(q > 0, q, 1.0)
        ym = np.where(q > 0, np.floor(y / safe + 0.5) * safe, y)
        n = self.noise(trial)
        return ym if n is None else ym + n

    def initial_state(self, trial: int) -> np.ndarray:
        """The state trial ``trial`` starts from (the x0 policy between trials).

        ``reset``: :attr:`x0` every trial; ``random``: :attr:`x0` plus an error
        drawn per trial with ``hardware.x0_sigma`` (``default_rng([seed, trial, 1])``).
        """
        hw = self.hardware
        if hw is None or hw.x0_policy == "reset":
            return np.array(self.x0)
        rng = np.random.default_rng([int(hw.noise_seed), int(trial), 1])
        return np.array(self.x0) + rng.standard_normal(N_STATES) * np.asarray(hw.x0_sigma)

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
        from ..analysis.lifted import TrialModel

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
        hw = self.hardware    # the rig's controller: its own period and delay (and K_prev)
        step, delay = (self.step, 0) if hw is None else (float(hw.sample_period), int(hw.delay))
        try:
            return check_sampled_loop(upright_model(self.design, self.actuation), fb,
                                      step, self.horizon, self.actuation, delay)
        except ConfigurationError as exc:
            raise ConfigurationError(f"{self.name}: {exc}") from None

    def check_continuous_loop(self, feedback: Gain | None | str = "problem") -> float | None:
        """Refuse a current-cycle loop whose continuous linearisation grows beyond a trial.

        Both placements: the sampled criterion measures sampling against this
        continuous loop, so the continuous loop itself is checked first.  The
        criterion and its bound are :func:`continuous_loop_growth`'s.

        Parameters
        ----------
        feedback : Gain, None or "problem"
            The feedback applied (default: the problem's).

        Returns
        -------
        float or None
            ``exp(max Re(s) T)`` (None without a feedback).

        Raises
        ------
        ConfigurationError
            When that growth exceeds :data:`GROWTH_LIMIT`; the message gives
            the pole's real part, the gain weight and the growth.
        """
        fb = self.feedback if feedback == "problem" else feedback
        if fb is None:
            return None
        # the analytic Jacobian (A, B): a python-control model would import matplotlib
        A, B = jacobian(self.design, actuation=self.actuation)
        rate, weight = continuous_loop_growth(SimpleNamespace(A=A, B=B), fb, self.horizon,
                                              self.actuation)
        exponent = rate * self.horizon
        if not np.isfinite(rate):
            raise ConfigurationError(
                f"{self.name}: the current-cycle loop's linearisation at the upright "
                f"overflows float64 (gain weight {weight:.4g}): no trial can show what it "
                f"does; lower the gains or the rate n")
        if exponent > np.log(GROWTH_LIMIT):
            raise ConfigurationError(
                f"{self.name}: the current-cycle loop is unstable beyond what a trial can "
                f"show: its linearisation at the upright has a pole with real part "
                f"{rate:.4g} 1/s (gain weight {weight:.4g}), growth exp({exponent:.4g}) over "
                f"the {self.horizon:g} s trial, more than the 2^52 (1/eps of float64) allowed; "
                f"check the gains' signs or lower them")
        return float(np.exp(max(exponent, 0.0)))

    def replace(self, **changes) -> Problem:
        """The problem of ``experiment.replace(**changes)`` (resolved again)."""
        return self.experiment.replace(**changes).resolve()
