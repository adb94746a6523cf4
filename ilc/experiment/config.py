"""Experiment configuration: dataclasses, TOML loading, validation.

An :class:`Experiment` says which plant reading (``configuration``), which
learning law and gains, which reference, disturbance and plant/model
mismatch, and how to simulate (horizon, step, tolerance, interpolation,
where the current-cycle feedback runs).  It is validated up front: a bad
value raises :class:`~ilc.errors.ConfigurationError` naming the field.
:meth:`Experiment.resolve` turns it into a :class:`~ilc.experiment.problem.Problem`.

Configurations (:class:`~ilc.plant.vocabulary.Actuation`)
----------------------------------------------------------
``"fully-actuated"``
    The paper's reading: ``tau_pivot`` and ``tau_motor`` both actuated,
    2x2 gains.
``"single-motor"``
    The real pendulum: only ``tau_motor``; ``tau_pivot`` is a disturbance.

Example TOML (``ilc run --config FILE``)::

    name = "d-type"
    configuration = "fully-actuated"
    trials = 20
    horizon = 3.0
    step = 0.001
    placement = "fmu"

    [law]
    type = "current"      # any registered law: ilc.laws.law_types()
    Kd = 400              # feedback gain: number, [pivot, motor] or [[..], [..]]
    rate = 0.0            # n of lambda(t) = exp(n t)

    [reference]
    kind = "paper"        # paper | sine

The real pendulum with its LQR loop running inside the ClosedLoop FMU::

    name = "single-motor-fmu"
    configuration = "single-motor"
    trials = 10
    placement = "fmu"     # continuous lqr; "master": dlqr sampled at the step
    mismatch = { i1 = 1.1, i2 = 1.1 }

    [law]
    type = "current"
    feedback = "lqr"
    lqr_q = [1e4, 1.0]    # on [theta1, omega1]
    lqr_r = 1e-2

    [reference]
    kind = "sine"         # theta1 = 0.2 sin 3t, wheel free

The rig as hardware (``ilc run --scenario hardware`` is this, with its law)::

    configuration = "single-motor"
    placement = "master"
    interpolation = 0     # the DAC holds each sample

    [hardware]
    enabled = true
    sample_period = 0.001 # s; zero-order hold, one-sample computation delay
    delay = 1
    counts_theta1 = 65536 # encoder counts per revolution (0: exact)
    counts_theta2 = 4096
    noise = [1e-4, 0.0, 2e-3, 0.0]  # sigma on [theta1, theta2, omega1, omega2], new each trial
    motor_torque_limit = 0.3
    wheel_speed_limit = 600.0
    x0_policy = "reset"   # or "random" with x0_sigma
    actuator = true       # the FMU's actuator model (limit, back-EMF, friction)

A law's own keys sit in ``[law]`` beside the feedback's (``learn_Kp``,
``learn_Kd``, ``learn_rate``, ``shift`` for ``previous``; ``q``, ``r``,
``torque_limits`` for ``norm-optimal``; see each law's ``options``).
"""

from __future__ import annotations

import copy
import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigurationError, FMUError
from ..fmi.access3 import read_model_any
from ..fmi.build import fmu_path
from ..fmi.interpolation import ORDERS
from ..laws.base import law_class
from ..master.runner import ACTUATOR_TORQUE_LIMIT, PLACEMENTS, TOLERANCE_RANGE, time_grid
from ..plant.vocabulary import (
    ACTUATOR_SWITCH,
    CLOSED_LOOP,
    CLOSED_LOOP_INPUTS,
    CLOSED_LOOP_TORQUES,
    GAIN_RATE_NAME,
    INPUT_NAMES,
    N_STATES,
    PARAMETER_NAMES,
    PLANT,
    STATE_NAMES,
    Actuation,
)
from ..validate import choice, number, order, read_table, reject_booleans
from .design import feedback_gain
from .law_config import FEEDBACK_KINDS, LawConfig
from .problem import Problem, frozen_array
from .signals import pivot_sine, reference

__all__ = ["LawConfig", "ReferenceConfig", "DisturbanceConfig", "Experiment",
           "load_experiment", "resolve", "experiment_fmu", "CONFIGURATIONS", "FEEDBACK_KINDS",
           "REFERENCE_KINDS", "DISTURBANCE_KINDS", "RECORD_COLUMNS", "field_defaults",
           "memory_limit", "run_memory", "check_run_size", "HardwareConfig", "X0_POLICIES"]

CONFIGURATIONS = tuple(a.value for a in Actuation)
REFERENCE_KINDS = ("paper", "sine", "swing")
X0_POLICIES = ("reset", "random")
DISTURBANCE_KINDS = ("none", "repeating", "varying")


def _from_dict(cls, data, prefix):
    if not isinstance(data, dict):
        raise ConfigurationError(f"{prefix or 'configuration'} must be a table, got {data!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        where = f"[{prefix}] " if prefix else ""
        raise ConfigurationError(f"unknown field(s) {where}{', '.join(unknown)}; "
                                 f"known: {', '.join(sorted(names))}")
    reject_booleans(f"{prefix}." if prefix else "", data, field_defaults(cls))
    return cls(**data)


def field_defaults(cls) -> dict:
    """``{field: default}`` of a configuration dataclass (factories called).

    Parameters
    ----------
    cls : dataclass type

    Returns
    -------
    dict
    """
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


@dataclass(frozen=True)
class ReferenceConfig:
    """Reference trajectory.

    Attributes
    ----------
    kind : {"paper", "sine", "swing"}
        ``paper``: ``theta1 = sin 3t, theta2 = cos 3t`` (eq. 16-17);
        ``sine``: ``theta1 = amplitude sin(frequency t)`` with the wheel free
        (its reference follows from the design model's inverse dynamics and
        is not tracked); ``swing``: one swing out and back over the trial,
        ``theta1 = amplitude sin(2 pi t/T) sin^2(pi t/T)`` (at rest at both
        ends, zero mean: the wheel ends the trial near rest), wheel free.
    amplitude : float
        Of the ``sine`` and ``swing`` references (rad).
    frequency : float
        Of the ``sine`` reference (rad/s).
    """

    kind: str = "paper"
    amplitude: float = 0.2
    frequency: float = 3.0

    def validate(self) -> None:
        choice("reference.kind", self.kind, REFERENCE_KINDS)
        number("reference.amplitude", self.amplitude)
        number("reference.frequency", self.frequency, positive=True)


@dataclass(frozen=True)
class DisturbanceConfig:
    """Disturbance torque on ``tau_pivot``: ``amplitude sin(frequency t + phase)``.

    Attributes
    ----------
    kind : {"none", "repeating", "varying"}
        ``none``: no disturbance; ``repeating``: the same every trial;
        ``varying``: amplitude and phase drawn per trial (amplitude scaled
        by ``1 + variation N(0, 1)``, phase uniform), from ``seed``.
    amplitude : float
        Torque amplitude (N m).
    frequency : float
        Angular frequency (rad/s).
    phase : float
        Phase (rad) of the ``repeating`` disturbance, offset of the ``varying`` one.
    variation : float
        Relative standard deviation of the ``varying`` amplitude.
    seed : int
        Seed of the ``varying`` draws (reproducible per trial).
    """

    kind: str = "none"
    amplitude: float = 0.05
    frequency: float = 5.0
    phase: float = 0.0
    variation: float = 0.2
    seed: int = 0

    def validate(self) -> None:
        choice("disturbance.kind", self.kind, DISTURBANCE_KINDS)
        number("disturbance.amplitude", self.amplitude)
        number("disturbance.frequency", self.frequency, nonneg=True)
        number("disturbance.phase", self.phase)
        number("disturbance.variation", self.variation, nonneg=True)
        number("disturbance.seed", self.seed, nonneg=True, integer=True)

    def signal(self, t, trial: int = 1) -> np.ndarray | None:
        """The torque of trial ``trial`` on the grid ``t``.

        Parameters
        ----------
        t : array_like, shape (N+1,)
        trial : int
            Trial index (counted from 1): the ``varying`` draws depend on it.

        Returns
        -------
        ndarray, shape (N+1, 2), or None
            None when ``kind`` is ``"none"``.
        """
        if self.kind == "none":
            return None
        if self.kind == "repeating":
            return pivot_sine(t, self.amplitude, self.frequency, self.phase)
        rng = np.random.default_rng([self.seed, trial])
        amp = self.amplitude * (1.0 + self.variation * rng.standard_normal())
        return pivot_sine(t, amp, self.frequency, self.phase + rng.uniform(0, 2 * np.pi))


@dataclass(frozen=True)
class HardwareConfig:
    """The single-motor rig as hardware: sampled controller, sensors, limits, trial resets.

    Attributes
    ----------
    enabled : bool
        Off: today's ideal digital controller (every field below ignored).
    sample_period : float
        Controller period (s), a multiple of the step; the output is held
        (zero-order hold) between samples.
    delay : {0, 1}
        Computation delay in controller samples (1: a value computed at
        ``t_i`` is applied from ``t_{i+1}``).
    counts_theta1, counts_theta2 : int
        Encoder counts per revolution of the pendulum and the wheel (0: exact).
    noise : list of 4 floats
        Standard deviations of the white measurement noise on ``[theta1,
        theta2, omega1, omega2]`` (rad, rad/s), a new realisation each trial.
    noise_seed : int
        Seed of the noise and of the random initial-state errors.
    motor_torque_limit : float
        Largest torque the motor may apply (N m): the learning projects the
        feedforward below it and a trial applying more stops the run.
    wheel_speed_limit : float
        Largest wheel speed (rad/s) allowed: a trial exceeding it stops the run.
    x0_policy : {"reset", "random"}
        Between trials the rig is reset to ``x0`` (``reset``), or to ``x0``
        plus a random error drawn per trial with ``x0_sigma`` (``random``).
    x0_sigma : list of 4 floats
        Standard deviations of that error.
    wheel_prespin : float
        Wheel speed at the start of every trial (rad/s).
    actuator : bool
        Switch the FMU's actuator model on (``actuator_model = 1``: torque
        limit ``motor_torque_limit``, back-EMF envelope, wheel and pivot
        friction with the FMU's defaults); the FMU must declare it.
    """

    enabled: bool = False
    sample_period: float = 1e-3
    delay: int = 1
    counts_theta1: int = 65536
    counts_theta2: int = 4096
    noise: list = field(default_factory=lambda: [0.0] * N_STATES)
    noise_seed: int = 0
    motor_torque_limit: float = 0.3
    wheel_speed_limit: float = 600.0
    x0_policy: str = "reset"
    x0_sigma: list = field(default_factory=lambda: [0.0] * N_STATES)
    wheel_prespin: float = 0.0
    actuator: bool = False

    def validate(self) -> None:
        p = "hardware."
        for name in ("enabled", "actuator"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigurationError(f"{p}{name} must be true or false, got "
                                         f"{getattr(self, name)!r}")
        number(p + "sample_period", self.sample_period, positive=True)
        order(p + "delay", self.delay, (0, 1))
        for name in ("counts_theta1", "counts_theta2", "noise_seed"):
            number(p + name, getattr(self, name), nonneg=True, integer=True)
        number(p + "motor_torque_limit", self.motor_torque_limit, positive=True)
        number(p + "wheel_speed_limit", self.wheel_speed_limit, positive=True)
        choice(p + "x0_policy", self.x0_policy, X0_POLICIES)
        for name in ("noise", "x0_sigma"):
            v = getattr(self, name)
            if not isinstance(v, (list, tuple)) or len(v) != N_STATES:
                raise ConfigurationError(f"{p}{name} must be 4 standard deviations [theta1, "
                                         f"theta2, omega1, omega2], got {v!r}")
            for x in v:
                number(p + name, x, nonneg=True)
        number(p + "wheel_prespin", self.wheel_prespin)

    def quantum(self) -> tuple[float, ...]:
        """Measurement steps of ``[theta1, theta2, omega1, omega2]`` (0: exact)."""
        return tuple(2 * np.pi / c if c else 0.0
                     for c in (self.counts_theta1, self.counts_theta2)) + (0.0, 0.0)


_TABLES = {"law": LawConfig, "reference": ReferenceConfig, "disturbance": DisturbanceConfig,
           "hardware": HardwareConfig}


@dataclass
class Experiment:
    """One ILC experiment.

    Attributes
    ----------
    name : str
    configuration : {"fully-actuated", "single-motor"}
        The :class:`~ilc.plant.vocabulary.Actuation` (see :attr:`actuation`).
    law : LawConfig
    trials : int
    horizon : float
        Trial length T (s).
    step : float
        Communication step h (s); ``horizon`` must be a multiple.
    placement : {"fmu", "master"}
        Where the current-cycle feedback runs: continuously in the
        ClosedLoop FMU (any 2x4 gain, through its diagonal and cross
        gains) or sampled in the master (plant FMU).
    fmu : str or None
        FMU path (default: the built plant or ClosedLoop FMU).
    tolerance : float
        FMU integrator relative tolerance (``fmi2SetupExperiment``).
    interpolation : {0, 1, 2}
        Order of the input polynomials sent per step.
    torque_limit : float
        Divergence: largest admissible |applied torque| (N m).
    growth : float
        Divergence: error growth factor over the best earlier trial.
    parameters : dict
        Design-model parameters overriding the FMU's Table 1 defaults.
    mismatch : dict
        ``{parameter: factor}``: the FMU's value is the design value times
        the factor (e.g. ``{"i1": 1.1}`` is a 10 % inertia mismatch).
    reference, disturbance : ReferenceConfig, DisturbanceConfig
    x0 : list of 4 floats or None
        Initial state; None: the reference's initial state.
    x0_error : list of 4 floats
        Added to the initial state: the rig starting off the reference (the
        same error every trial; ``"x0_error.0"`` is its theta1 entry).
    hardware : HardwareConfig
        The rig (``[hardware]``, off by default): the sampled controller with
        its hold and delay, encoders, noise, limits and the trial resets.
    threshold : float
        Report the first trial each error falls below it.
    target : [float, float]
        Position and velocity tolerance for "reached".
    """

    name: str = "experiment"
    configuration: str = Actuation.FULL.value
    law: LawConfig = field(default_factory=LawConfig)
    trials: int = 20
    horizon: float = 3.0
    step: float = 1e-3
    placement: str = "fmu"
    fmu: str | None = None
    tolerance: float = 1e-8
    interpolation: int = 2
    torque_limit: float = 1e3
    growth: float = 10.0
    parameters: dict = field(default_factory=dict)
    mismatch: dict = field(default_factory=dict)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    x0: list | None = None
    x0_error: list = field(default_factory=lambda: [0.0] * N_STATES)
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    threshold: float = 1e-4
    target: list = field(default_factory=lambda: [1e-6, 1e-6])

    def __post_init__(self):
        if isinstance(self.law, dict):
            self.law = LawConfig.from_dict(self.law)
        if isinstance(self.reference, dict):
            self.reference = _from_dict(ReferenceConfig, self.reference, "reference")
        if isinstance(self.disturbance, dict):
            self.disturbance = _from_dict(DisturbanceConfig, self.disturbance, "disturbance")
        if isinstance(self.hardware, dict):
            self.hardware = _from_dict(HardwareConfig, self.hardware, "hardware")
        for name, cls in _TABLES.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigurationError(f"{name} must be a table, got {getattr(self, name)!r}")
        self.validate()

    # ------------------------------------------------------------- validation
    def validate(self) -> None:
        """Check every field; raise :class:`~ilc.errors.ConfigurationError` naming the bad one."""
        if not isinstance(self.name, str) or not self.name:
            raise ConfigurationError(f"name must be a non-empty string, got {self.name!r}")
        act = Actuation.parse(self.configuration)
        choice("placement", self.placement, PLACEMENTS)
        number("trials", self.trials, positive=True, integer=True)
        number("horizon", self.horizon, positive=True)
        number("step", self.step, positive=True)
        check_run_size(self.horizon, self.step, self.trials)
        try:
            time_grid(self.horizon, self.step)
        except ConfigurationError as exc:
            raise ConfigurationError(f"horizon/step: {exc}") from None
        tol = number("tolerance", self.tolerance, positive=True)
        if tol > TOLERANCE_RANGE[1]:  # the FMUs' fmi2SetupExperiment range
            raise ConfigurationError(f"tolerance must be at most {TOLERANCE_RANGE[1]:g}, "
                                     f"got {tol}")
        order("interpolation", self.interpolation, ORDERS)
        number("torque_limit", self.torque_limit, positive=True)
        number("growth", self.growth, positive=True)
        number("threshold", self.threshold, positive=True)
        if not isinstance(self.target, (list, tuple)) or len(self.target) != 2:
            raise ConfigurationError(f"target must be [position, velocity] tolerances, "
                                     f"got {self.target!r}")
        for v in self.target:
            number("target", v, positive=True)
        for key, table in (("parameters", self.parameters), ("mismatch", self.mismatch)):
            if not isinstance(table, dict):
                raise ConfigurationError(f"{key} must be a table, got {table!r}")
            for name, v in table.items():
                if name not in PARAMETER_NAMES:
                    raise ConfigurationError(f"{key}.{name}: unknown plant parameter; known: "
                                             f"{', '.join(PARAMETER_NAMES)}")
                number(f"{key}.{name}", v, positive=True)
        if self.x0 is not None:
            if not isinstance(self.x0, (list, tuple)) or len(self.x0) != N_STATES:
                raise ConfigurationError(f"x0 must be 4 values [theta1, theta2, omega1, "
                                         f"omega2], got {self.x0!r}")
            for v in self.x0:
                number("x0", v)
        if not isinstance(self.x0_error, (list, tuple)) or len(self.x0_error) != N_STATES:
            raise ConfigurationError(f"x0_error must be 4 values [theta1, theta2, omega1, "
                                     f"omega2], got {self.x0_error!r}")
        for v in self.x0_error:
            number("x0_error", v)
        if self.fmu is not None and (not isinstance(self.fmu, (str, Path))
                                     or not str(self.fmu).strip()):
            raise ConfigurationError(f"fmu must be the path of an FMU file, got {self.fmu!r}")
        self.law.validate(act)
        self.reference.validate()
        self.disturbance.validate()
        self.hardware.validate()
        if self.hardware.enabled:
            self._validate_hardware(act)
        if act is Actuation.MOTOR and self.reference.kind == "paper":
            raise ConfigurationError("reference.kind: the paper's references need both joints "
                                     "actuated; use 'sine' with configuration 'single-motor'")
        if act is Actuation.FULL and self.disturbance.kind != "none":
            raise ConfigurationError("disturbance.kind: tau_pivot is actuated in the fully "
                                     "actuated reading; disturbances belong to 'single-motor'")

    def _validate_hardware(self, act: Actuation) -> None:
        hw = self.hardware
        if act is not Actuation.MOTOR:
            raise ConfigurationError("hardware.enabled: the hardware configuration is the "
                                     "single-motor rig; set configuration = 'single-motor'")
        if self.placement != "master" or self.law.feedback == "none":
            raise ConfigurationError("hardware.enabled: the rig's stabiliser is a sampled "
                                     "controller: placement = 'master' with a feedback")
        if self.interpolation != 0:
            raise ConfigurationError("hardware.enabled: a DAC holds its samples; set "
                                     "interpolation = 0 (no inter-sample polynomial)")
        period = hw.sample_period / self.step
        if round(period) < 1 or abs(period - round(period)) > 1e-9 * period:
            raise ConfigurationError(f"hardware.sample_period {hw.sample_period:g} s must be a "
                                     f"multiple of the step {self.step:g} s")

    # ----------------------------------------------------------- conversions
    @property
    def actuation(self) -> Actuation:
        """The reading as an :class:`~ilc.plant.vocabulary.Actuation`."""
        return Actuation.parse(self.configuration)

    def to_dict(self) -> dict:
        """Plain dict (JSON/TOML-compatible) of the configuration."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["law"] = self.law.to_dict()
        d["reference"] = dataclasses.asdict(self.reference)
        d["disturbance"] = dataclasses.asdict(self.disturbance)
        if self.hardware != HardwareConfig():   # the ideal rig: absent (ids and files unchanged)
            d["hardware"] = dataclasses.asdict(self.hardware)
        else:
            d.pop("hardware")
        return _clean(d)

    @classmethod
    def from_dict(cls, data: dict) -> Experiment:
        """Build and validate from a dict (e.g. parsed TOML)."""
        return _from_dict(cls, copy.deepcopy(data), "")

    def replace(self, **changes) -> Experiment:
        """A validated copy with some fields changed.

        Keys are field names, or dotted keys into the tables (``"law.Kd"``,
        ``"reference.amplitude"``, ``"mismatch.i1"``) and lists
        (``"x0_error.0"``).  A dict given for ``law``, ``reference`` or
        ``disturbance`` updates that table; one given for ``parameters`` or
        ``mismatch`` replaces it (``mismatch={}``: no mismatch; a dotted key
        changes one entry).  When ``law.type`` changes, the old law's own
        options that the new law does not have are dropped.

        Examples
        --------
        >>> from ilc import scenario
        >>> scenario("pd-type").replace(trials=3, **{"law.Kd": 200}).law.Kd
        200
        """
        d = self.to_dict()
        old_type = d["law"]["type"]
        for key, value in changes.items():
            head, _, rest = key.partition(".")
            if rest and isinstance(d.get(head), list):      # "x0_error.0": one entry
                entries = list(d[head])
                if not rest.isdigit() or int(rest) >= len(entries):
                    raise ConfigurationError(f"{key}: {head} has entries 0 to "
                                             f"{len(entries) - 1}")
                entries[int(rest)] = value
                d[head] = entries
            elif rest:
                if head in _TABLES and head not in d:
                    d[head] = {}
                if not isinstance(d.get(head), dict) and head not in ("parameters", "mismatch"):
                    raise ConfigurationError(f"{key}: {head} is not a table")
                d.setdefault(head, {})
                d[head] = dict(d[head] or {})
                d[head][rest] = value
            elif key in _TABLES and isinstance(value, dict):
                d[key] = {**d.get(key, {}), **value}
            else:
                d[key] = value
        law = d.get("law")
        if isinstance(law, dict) and law.get("type", old_type) != old_type:
            keep = set(LawConfig.COMMON) | set(law_class(law["type"]).options)
            stale = set(law_class(old_type).options) - keep
            d["law"] = {k: v for k, v in law.items() if k not in stale}
        return Experiment.from_dict(d)

    # ----------------------------------------------------------- derived data
    def resolve(self) -> Problem:
        """The frozen, picklable :class:`~ilc.experiment.problem.Problem` of this experiment."""
        return resolve(self)


def _clean(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    return v


#: float64 columns a kept trial stores per node: t, u_ff (2), tau (2), y, y_ref, error (4 each)
RECORD_COLUMNS = 17
LIVE_TRIALS = 3     # first, previous and current trial (run_memory)
METRICS_BYTES = 1024    # a TrialMetrics with its small arrays, rounded up


def memory_limit() -> int | None:
    """This machine's physical memory in bytes (None when the system does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"


def run_memory(horizon: float, step: float, trials: int) -> float:
    """Bytes a run keeps at least: the live trials' traces and every trial's metrics.

    The live trials are the kept first trial, the previous one (the law's
    memory) and the current one, ``RECORD_COLUMNS`` float64 per node each; the
    other kept traces go to the trace file as they complete. Every trial's
    metrics stay in memory (``METRICS_BYTES`` each).

    Parameters
    ----------
    horizon, step : float
        Trial length and communication step (s).
    trials : int

    Returns
    -------
    float
        A lower bound (the runner's buffers, the law's memory and the trace
        file's copy come on top).
    """
    nodes = float(horizon) / float(step) + 1.0
    return (8.0 * RECORD_COLUMNS * nodes * float(min(trials, LIVE_TRIALS))
            + METRICS_BYTES * float(trials))


def check_run_size(horizon: float, step: float, trials: int) -> None:
    """Refuse, before anything is allocated, a run whose traces cannot fit in memory.

    Parameters
    ----------
    horizon, step : float
        Trial length and communication step (s), already checked positive.
    trials : int

    Raises
    ------
    ConfigurationError
        Naming the steps, the memory the run would keep (:func:`run_memory`)
        and this machine's memory (:func:`memory_limit`).
    """
    need, limit = run_memory(horizon, step, trials), memory_limit()
    if limit is not None and need > limit:
        raise ConfigurationError(
            f"horizon/step/trials: {horizon:g} s / {step:g} s is {horizon / step:.3g} steps per "
            f"trial; {trials:g} trials would keep at least {_bytes(need)} of traces and "
            f"metrics, more than this machine's "
            f"{_bytes(limit)} of memory")


def load_experiment(path: str | Path) -> Experiment:
    """Read an :class:`Experiment` from a TOML (or JSON) file.

    Parameters
    ----------
    path : str or Path
        The experiment file; a ``.json`` suffix is read as JSON, anything
        else as TOML (see the module docstring for the layout).

    Returns
    -------
    Experiment
        Validated.

    Raises
    ------
    ConfigurationError
        When the file is missing, does not parse, or a field is invalid.
    """
    return Experiment.from_dict(read_table(path, "experiment"))


def experiment_fmu(exp: Experiment) -> str:
    """The FMU an experiment runs on: its ``fmu``, else the built ClosedLoop FMU when the
    feedback runs inside it, the plant FMU otherwise.

    Parameters
    ----------
    exp : Experiment

    Returns
    -------
    str
    """
    if exp.fmu is not None:
        return str(exp.fmu)
    in_fmu = exp.law.feedback != "none" and exp.placement == "fmu"
    return str(fmu_path(CLOSED_LOOP if in_fmu else PLANT))


def resolve(exp: Experiment) -> Problem:
    """Resolve an experiment into a :class:`Problem` (reads the FMU's model description once).

    Parameters
    ----------
    exp : Experiment
        A validated experiment (copied into the problem).

    Returns
    -------
    Problem

    Raises
    ------
    FMUError
        When the FMU is missing or declares no Table 1 parameter of the plant.
    """
    act = exp.actuation
    t = time_grid(exp.horizon, exp.step)
    law = exp.law
    path = experiment_fmu(exp)
    info = read_model_any(path)   # FMI 2.0 or 3.0
    missing = [k for k in PARAMETER_NAMES if k not in info.parameters]
    if missing:
        raise FMUError(f"{path} declares no parameter(s) {', '.join(missing)}")
    in_fmu = law.feedback != "none" and exp.placement == "fmu"
    needed = STATE_NAMES + ((CLOSED_LOOP_INPUTS + CLOSED_LOOP_TORQUES + (GAIN_RATE_NAME,))
                            if in_fmu else INPUT_NAMES)
    missing = [k for k in needed if k not in info.value_references]
    if missing:
        what = ("the ClosedLoop FMU the feedback runs in with placement 'fmu'" if in_fmu
                else "a plant FMU with the inputs " + ", ".join(INPUT_NAMES))
        raise FMUError(f"{path} ({info.model_description.modelName}) is not {what}: it has no "
                       f"variable(s) {', '.join(missing)}")
    design = {k: info.parameters[k] for k in PARAMETER_NAMES}
    design.update({k: float(v) for k, v in exp.parameters.items()})
    fmu_params = dict(design)
    for k, f in exp.mismatch.items():
        fmu_params[k] = fmu_params[k] * float(f)
    hw = exp.hardware if exp.hardware.enabled else None
    if hw is not None and hw.actuator:
        if ACTUATOR_SWITCH not in info.parameters:
            raise FMUError(f"{path} has no actuator model (parameter {ACTUATOR_SWITCH}) for "
                           f"hardware.actuator; rebuild the FMUs ('ilc build-fmu')")
        fmu_params[ACTUATOR_SWITCH] = 1.0
        fmu_params[ACTUATOR_TORQUE_LIMIT] = float(hw.motor_torque_limit)
    if hw is not None and law.feedback == "lqr":
        from ..laws.hardware import delayed_dlqr  # imports scipy: only for the rig's loop

        feedback = delayed_dlqr(design, hw.sample_period, hw.delay, law.lqr_q, law.lqr_r)
    else:
        feedback = feedback_gain(law, design, exp.step if exp.placement == "master" else None)
    ref = exp.reference
    y_ref = reference(ref.kind, t, design, ref.amplitude, ref.frequency)
    x0 = (y_ref[0] if exp.x0 is None else np.asarray(exp.x0, float)) + np.asarray(exp.x0_error,
                                                                               float)
    if hw is not None:
        x0[STATE_NAMES.index("omega2")] += hw.wheel_prespin
    return Problem(experiment=copy.deepcopy(exp), actuation=act, t=frozen_array(t), design=design,
                   fmu_parameters=fmu_params, fmu_path=path, reference=frozen_array(y_ref),
                   x0=frozen_array(x0), disturbance=exp.disturbance, feedback=feedback,
                   hardware=hw)
