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

A law's own keys sit in ``[law]`` beside the feedback's (``learn_Kp``,
``learn_Kd``, ``learn_rate``, ``shift`` for ``previous``; ``q``, ``r``,
``torque_limits`` for ``norm-optimal``; see each law's ``options``).
"""

from __future__ import annotations

import copy
import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from ..errors import ConfigurationError
from ..fmi.interpolation import ORDERS
from ..laws.base import law_class
from ..laws.operators import QFilter, gain_matrix
from ..master.runner import PLACEMENTS, TOLERANCE_RANGE, time_grid
from ..plant.vocabulary import N_STATES, PARAMETER_NAMES, Actuation
from ..validate import choice, number
from .problem import Problem, resolve

__all__ = ["LawConfig", "ReferenceConfig", "DisturbanceConfig", "Experiment",
           "load_experiment", "CONFIGURATIONS", "FEEDBACK_KINDS", "REFERENCE_KINDS",
           "DISTURBANCE_KINDS"]

CONFIGURATIONS = tuple(a.value for a in Actuation)
FEEDBACK_KINDS = ("pd", "lqr", "none")
REFERENCE_KINDS = ("paper", "sine")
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
    return cls(**data)


@dataclass
class LawConfig:
    """Learning law, its current-cycle feedback, its Q-filter and its own options.

    Attributes
    ----------
    type : str
        A registered law (:func:`ilc.laws.law_types`): ``current``
        (current-cycle ILC, eq. 8-10, the applied feedback is stored),
        ``previous`` (``u + L e(t + shift h)``, eq. 6, over the feedback as a
        non-learning stabiliser), ``combined``, ``paper-steps`` (the paper's
        Step 1-3 as written), ``none`` (repeat), ``norm-optimal``.
    feedback : {"pd", "lqr", "none"}
        Current-cycle feedback: PD with ``Kp``, ``Kd``, ``rate``; ``lqr``: the
        single-motor stabiliser designed on the design model (weights
        ``lqr_q`` on ``[theta1, omega1]``, ``lqr_r``), by ``dlqr`` at the
        step when sampled in the master, by continuous ``lqr`` when it runs
        inside the ClosedLoop FMU (its cross gains ``Kp21``, ``Kd21``).
    Kp, Kd : gain
        Feedback gains (number, ``[pivot, motor]`` or 2x2, the off-diagonal
        entries being cross-coupling gains); the defaults are the paper's
        D-type law (``Kd = 400``).
    rate : float
        ``n`` of the exponential variable gain ``exp(n t)`` (eq. 10).
    lqr_q : [float, float]
    lqr_r : float
    q_cutoff : float or None
        Zero-phase Q-filter cut-off (rad/s); None: no filter.
    q_order : int
    options : dict
        The law's own keys (its class's ``options``), completed with their
        defaults; in TOML they sit directly in ``[law]``.
    """

    type: str = "current"
    feedback: str = "pd"
    Kp: Any = 0.0
    Kd: Any = 400.0
    rate: float = 0.0
    lqr_q: list = field(default_factory=lambda: [1e4, 1.0])
    lqr_r: float = 1e-2
    q_cutoff: float | None = None
    q_order: int = 2
    options: dict = field(default_factory=dict)

    COMMON = ("type", "feedback", "Kp", "Kd", "rate", "lqr_q", "lqr_r", "q_cutoff", "q_order")

    def __post_init__(self):
        cls = law_class(self.type)
        unknown = sorted(set(self.options) - set(cls.options))
        if unknown:
            raise ConfigurationError(
                f"unknown field(s) [law] {', '.join(unknown)} for law type {self.type!r}; "
                f"known: {', '.join(sorted(self.COMMON + tuple(cls.options)))}")
        self.options = {**copy.deepcopy(cls.options), **self.options}

    @classmethod
    def from_dict(cls, data) -> LawConfig:
        """From a ``[law]`` table (common keys and the law's own keys side by side)."""
        if not isinstance(data, dict):
            raise ConfigurationError(f"law must be a table, got {data!r}")
        data = dict(data)
        options = dict(data.pop("options", {}) or {})
        common = {k: data.pop(k) for k in list(data) if k in cls.COMMON}
        options.update(data)          # the rest: the law's own keys (checked in __post_init__)
        return cls(**common, options=options)

    def to_dict(self) -> dict:
        """Flat ``[law]`` table."""
        d = {k: getattr(self, k) for k in self.COMMON}
        d.update(self.options)
        return d

    def validate(self, actuation: Actuation) -> None:
        """Check every field for the given reading; raise naming the bad one."""
        p = "law."
        cls = law_class(self.type)
        choice(p + "feedback", self.feedback, FEEDBACK_KINDS)
        for name in ("Kp", "Kd"):
            gain_matrix(p + name, getattr(self, name))
        number(p + "rate", self.rate)
        if self.q_cutoff is not None:
            number(p + "q_cutoff", self.q_cutoff, positive=True)
        number(p + "q_order", self.q_order, positive=True, integer=True)
        if not isinstance(self.lqr_q, (list, tuple)) or len(self.lqr_q) != 2:
            raise ConfigurationError(f"{p}lqr_q must be two weights [theta1, omega1], "
                                     f"got {self.lqr_q!r}")
        for w in self.lqr_q:
            number(p + "lqr_q", w, nonneg=True)
        number(p + "lqr_r", self.lqr_r, positive=True)
        if cls.needs_feedback and self.feedback == "none":
            raise ConfigurationError(f"{p}feedback: a {self.type} law needs a current-cycle "
                                     f"feedback")
        if self.feedback == "pd":
            gains = [gain_matrix(p + n, getattr(self, n)) for n in ("Kp", "Kd")]
            if cls.needs_feedback and not any(np.any(G) for G in gains):
                raise ConfigurationError(f"{p}Kp, {p}Kd: the current-cycle feedback gains are "
                                         f"all zero")
            for n, G in zip(("Kp", "Kd"), gains, strict=True):
                actuation.check_gain(p + n, G)
        elif self.feedback == "lqr" and actuation is not Actuation.MOTOR:
            raise ConfigurationError("law.feedback: 'lqr' is the single-motor stabiliser; "
                                     "use 'pd' for the fully actuated reading")
        cls.validate_options(self.options, actuation.channels)

    def q_filter(self) -> QFilter | None:
        """The Q-filter, or None."""
        return None if self.q_cutoff is None else QFilter(self.q_cutoff, self.q_order)


@dataclass
class ReferenceConfig:
    """Reference trajectory.

    ``paper``: ``theta1 = sin 3t, theta2 = cos 3t`` (eq. 16-17);
    ``sine``: ``theta1 = amplitude sin(frequency t)`` with the wheel free
    (its reference follows from the design model's inverse dynamics and is
    not tracked).
    """

    kind: str = "paper"
    amplitude: float = 0.2
    frequency: float = 3.0

    def validate(self) -> None:
        choice("reference.kind", self.kind, REFERENCE_KINDS)
        number("reference.amplitude", self.amplitude)
        number("reference.frequency", self.frequency, positive=True)


@dataclass
class DisturbanceConfig:
    """Disturbance torque on ``tau_pivot``: ``amplitude sin(frequency t + phase)``.

    ``repeating``: the same every trial; ``varying``: amplitude and phase
    drawn per trial (amplitude scaled by ``1 + variation N(0, 1)``, phase
    uniform), from ``seed``.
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


_TABLES = {"law": LawConfig, "reference": ReferenceConfig, "disturbance": DisturbanceConfig}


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
    threshold: float = 1e-4
    target: list = field(default_factory=lambda: [1e-6, 1e-6])

    def __post_init__(self):
        if isinstance(self.law, dict):
            self.law = LawConfig.from_dict(self.law)
        if isinstance(self.reference, dict):
            self.reference = _from_dict(ReferenceConfig, self.reference, "reference")
        if isinstance(self.disturbance, dict):
            self.disturbance = _from_dict(DisturbanceConfig, self.disturbance, "disturbance")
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
        try:
            time_grid(self.horizon, self.step)
        except ConfigurationError as exc:
            raise ConfigurationError(f"horizon/step: {exc}") from None
        tol = number("tolerance", self.tolerance, positive=True)
        if tol > TOLERANCE_RANGE[1]:  # the FMUs' fmi2SetupExperiment range
            raise ConfigurationError(f"tolerance must be at most {TOLERANCE_RANGE[1]:g}, "
                                     f"got {tol}")
        if self.interpolation not in ORDERS:
            raise ConfigurationError(f"interpolation must be 0, 1 or 2, "
                                     f"got {self.interpolation!r}")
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
        if self.fmu is not None and not isinstance(self.fmu, (str, Path)):
            raise ConfigurationError(f"fmu must be a path, got {self.fmu!r}")
        self.law.validate(act)
        self.reference.validate()
        self.disturbance.validate()
        if act is Actuation.MOTOR and self.reference.kind == "paper":
            raise ConfigurationError("reference.kind: the paper's references need both joints "
                                     "actuated; use 'sine' with configuration 'single-motor'")
        if act is Actuation.FULL and self.disturbance.kind != "none":
            raise ConfigurationError("disturbance.kind: tau_pivot is actuated in the fully "
                                     "actuated reading; disturbances belong to 'single-motor'")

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
        return _clean(d)

    @classmethod
    def from_dict(cls, data: dict) -> Experiment:
        """Build and validate from a dict (e.g. parsed TOML)."""
        return _from_dict(cls, copy.deepcopy(data), "")

    def replace(self, **changes) -> Experiment:
        """A validated copy with some fields changed.

        Keys are field names, or dotted keys into the tables (``"law.Kd"``,
        ``"reference.amplitude"``, ``"mismatch.i1"``); a table given as a
        dict updates that table.  When ``law.type`` changes, the old law's
        own options that the new law does not have are dropped.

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
            if rest:
                if not isinstance(d.get(head), dict) and head not in ("parameters", "mismatch"):
                    raise ConfigurationError(f"{key}: {head} is not a table")
                d.setdefault(head, {})
                d[head] = dict(d[head] or {})
                d[head][rest] = value
            elif key in _TABLES and isinstance(value, dict):
                d[key] = {**d[key], **value}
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


def load_experiment(path) -> Experiment:
    """Read an :class:`Experiment` from a TOML (or JSON) file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigurationError(f"no experiment file {path}")
    text = path.read_bytes()
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text.decode())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigurationError(f"{path}: {exc}") from None
    return Experiment.from_dict(data)

