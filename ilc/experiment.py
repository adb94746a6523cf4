"""Experiment configuration: dataclasses, TOML loading, validation, assembly.

An :class:`Experiment` says which plant reading (``configuration``), which
learning law and gains, which reference, disturbance and plant/model
mismatch, and how to simulate (horizon, step, tolerance, interpolation,
where the current-cycle feedback runs).  It is validated up front: a bad
value raises ``ValueError`` naming the field.  :func:`run_experiment`
builds the FMU trial runner and the law from it and runs the trials.

Configurations
--------------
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
    type = "current"      # current | previous | combined | paper-steps
    Kd = 400              # scalar, [d1, d2] or [[..], [..]]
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
"""

import copy
import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["LawConfig", "ReferenceConfig", "DisturbanceConfig", "Experiment",
           "load_experiment", "ExperimentResult", "build_law", "run_experiment",
           "CONFIGURATIONS", "LAW_TYPES"]

CONFIGURATIONS = ("fully-actuated", "single-motor")
LAW_TYPES = ("current", "previous", "combined", "paper-steps", "none")
FEEDBACK_KINDS = ("pd", "lqr", "none")
PLACEMENTS = ("fmu", "master")
REFERENCE_KINDS = ("paper", "sine")
DISTURBANCE_KINDS = ("none", "repeating", "varying")
PARAMETER_NAMES = ("m1", "m2", "l1", "l2", "i1", "i2", "g")


def _num(name, value, positive=False, nonneg=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if nonneg and v < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    if integer:
        if v != int(v):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        return int(v)
    return v


def _choice(name, value, options):
    if value not in options:
        raise ValueError(f"{name} must be one of {', '.join(options)}; got {value!r}")
    return value


def _gain(name, value):
    """Scalar, 2-vector (diagonal) or 2x2 nested list -> validated 2x2 list."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, a [pivot, motor] pair or a 2x2 matrix, "
                         f"got {value!r}") from None
    if arr.ndim == 0:
        arr = arr * np.eye(2)
    elif arr.shape == (2,):
        arr = np.diag(arr)
    elif arr.shape != (2, 2):
        raise ValueError(f"{name} must be a number, a [pivot, motor] pair or a 2x2 matrix, "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def _from_dict(cls, data, prefix):
    if not isinstance(data, dict):
        raise ValueError(f"{prefix or 'configuration'} must be a table, got {data!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        where = f"[{prefix}] " if prefix else ""
        raise ValueError(f"unknown field(s) {where}{', '.join(unknown)}; "
                         f"known: {', '.join(sorted(names))}")
    return cls(**data)


@dataclass
class LawConfig:
    """Learning law and its gains.

    Attributes
    ----------
    type : {"current", "previous", "combined", "paper-steps", "none"}
        ``current``: current-cycle ILC (eq. 8-10), the applied feedback is
        stored; ``previous``: previous-cycle ``u + L e(t + shift h)`` (eq. 6)
        with the feedback as a non-learning stabiliser; ``combined``: both;
        ``paper-steps``: the paper's Step 1-3 algorithm as written (``Kp``,
        ``Kd`` of the learning); ``none``: repeat the first feedforward.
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
    learn_Kp, learn_Kd, learn_rate : gain, gain, float
        Previous-cycle learning operator (``previous``, ``combined``,
        ``paper-steps``).
    shift : int
        Previous-cycle time shift in steps (eq. 6: 1).
    q_cutoff : float or None
        Zero-phase Q-filter cut-off (rad/s); None: no filter.
    q_order : int
    lqr_q : [float, float]
    lqr_r : float
    """

    type: str = "current"
    feedback: str = "pd"
    Kp: object = 0.0
    Kd: object = 400.0
    rate: float = 0.0
    learn_Kp: object = 0.0
    learn_Kd: object = 0.0
    learn_rate: float = 0.0
    shift: int = 1
    q_cutoff: float = None
    q_order: int = 2
    lqr_q: list = field(default_factory=lambda: [1e4, 1.0])
    lqr_r: float = 1e-2

    def validate(self):
        p = "law."
        _choice(p + "type", self.type, LAW_TYPES)
        _choice(p + "feedback", self.feedback, FEEDBACK_KINDS)
        for name in ("Kp", "Kd", "learn_Kp", "learn_Kd"):
            _gain(p + name, getattr(self, name))
        _num(p + "rate", self.rate)
        _num(p + "learn_rate", self.learn_rate)
        _num(p + "shift", self.shift, nonneg=True, integer=True)
        if self.q_cutoff is not None:
            _num(p + "q_cutoff", self.q_cutoff, positive=True)
        _num(p + "q_order", self.q_order, positive=True, integer=True)
        if len(self.lqr_q) != 2:
            raise ValueError(f"{p}lqr_q must be two weights [theta1, omega1], got {self.lqr_q!r}")
        for w in self.lqr_q:
            _num(p + "lqr_q", w, nonneg=True)
        _num(p + "lqr_r", self.lqr_r, positive=True)
        if self.type in ("current", "combined") and self.feedback == "none":
            raise ValueError(f"{p}feedback: a {self.type} law needs a current-cycle feedback")
        if self.feedback == "pd" and not (np.any(_gain("Kp", self.Kp)) or
                                          np.any(_gain("Kd", self.Kd))):
            if self.type in ("current", "combined"):
                raise ValueError(f"{p}Kp, {p}Kd: the current-cycle feedback gains are all zero")
        if self.type in ("previous", "combined", "paper-steps") and not (
                np.any(_gain("learn_Kp", self.learn_Kp)) or
                np.any(_gain("learn_Kd", self.learn_Kd))):
            raise ValueError(f"{p}learn_Kp, {p}learn_Kd: the learning gains are all zero")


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

    def validate(self):
        _choice("reference.kind", self.kind, REFERENCE_KINDS)
        _num("reference.amplitude", self.amplitude)
        _num("reference.frequency", self.frequency, positive=True)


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

    def validate(self):
        _choice("disturbance.kind", self.kind, DISTURBANCE_KINDS)
        _num("disturbance.amplitude", self.amplitude)
        _num("disturbance.frequency", self.frequency, nonneg=True)
        _num("disturbance.phase", self.phase)
        _num("disturbance.variation", self.variation, nonneg=True)
        _num("disturbance.seed", self.seed, nonneg=True, integer=True)


@dataclass
class Experiment:
    """One ILC experiment.

    Attributes
    ----------
    name : str
    configuration : {"fully-actuated", "single-motor"}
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
    configuration: str = "fully-actuated"
    law: LawConfig = field(default_factory=LawConfig)
    trials: int = 20
    horizon: float = 3.0
    step: float = 1e-3
    placement: str = "fmu"
    fmu: str = None
    tolerance: float = 1e-8
    interpolation: int = 2
    torque_limit: float = 1e3
    growth: float = 10.0
    parameters: dict = field(default_factory=dict)
    mismatch: dict = field(default_factory=dict)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    x0: list = None
    threshold: float = 1e-4
    target: list = field(default_factory=lambda: [1e-6, 1e-6])

    def __post_init__(self):
        if isinstance(self.law, dict):
            self.law = _from_dict(LawConfig, self.law, "law")
        if isinstance(self.reference, dict):
            self.reference = _from_dict(ReferenceConfig, self.reference, "reference")
        if isinstance(self.disturbance, dict):
            self.disturbance = _from_dict(DisturbanceConfig, self.disturbance, "disturbance")
        self.validate()

    # ------------------------------------------------------------- validation
    def validate(self):
        """Check every field; raise ``ValueError`` naming the bad one."""
        from .master import time_grid

        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        _choice("configuration", self.configuration, CONFIGURATIONS)
        _choice("placement", self.placement, PLACEMENTS)
        _num("trials", self.trials, positive=True, integer=True)
        _num("horizon", self.horizon, positive=True)
        _num("step", self.step, positive=True)
        try:
            time_grid(self.horizon, self.step)
        except ValueError as exc:
            raise ValueError(f"horizon/step: {exc}") from None
        tol = _num("tolerance", self.tolerance, positive=True)
        if tol > 1e-2:  # the FMUs' fmi2SetupExperiment range
            raise ValueError(f"tolerance must be at most 1e-2, got {tol}")
        if self.interpolation not in (0, 1, 2):
            raise ValueError(f"interpolation must be 0, 1 or 2, got {self.interpolation!r}")
        _num("torque_limit", self.torque_limit, positive=True)
        _num("growth", self.growth, positive=True)
        _num("threshold", self.threshold, positive=True)
        if len(self.target) != 2:
            raise ValueError(f"target must be [position, velocity] tolerances, got {self.target!r}")
        for v in self.target:
            _num("target", v, positive=True)
        for key, table in (("parameters", self.parameters), ("mismatch", self.mismatch)):
            if not isinstance(table, dict):
                raise ValueError(f"{key} must be a table, got {table!r}")
            for name, v in table.items():
                if name not in PARAMETER_NAMES:
                    raise ValueError(f"{key}.{name}: unknown plant parameter; known: "
                                     f"{', '.join(PARAMETER_NAMES)}")
                _num(f"{key}.{name}", v, positive=True)
        if self.x0 is not None:
            if len(self.x0) != 4:
                raise ValueError(f"x0 must be 4 values [theta1, theta2, omega1, omega2], "
                                 f"got {self.x0!r}")
            for v in self.x0:
                _num("x0", v)
        if self.fmu is not None and not isinstance(self.fmu, (str, Path)):
            raise ValueError(f"fmu must be a path, got {self.fmu!r}")
        self.law.validate()
        self.reference.validate()
        self.disturbance.validate()
        law = self.law
        if self.configuration == "single-motor":
            used = (("Kp", "Kd") if law.feedback == "pd" else ()) + (
                ("learn_Kp", "learn_Kd") if law.type in ("previous", "combined",
                                                         "paper-steps") else ())
            for name in used:
                if np.any(_gain(name, getattr(law, name))[0]):
                    raise ValueError(f"law.{name}: the single-motor pendulum has no pivot "
                                     f"actuator, the pivot row of the gain must be zero")
            if self.reference.kind == "paper":
                raise ValueError("reference.kind: the paper's references need both joints "
                                 "actuated; use 'sine' with configuration 'single-motor'")
        else:
            if law.feedback == "lqr":
                raise ValueError("law.feedback: 'lqr' is the single-motor stabiliser; "
                                 "use 'pd' for the fully actuated reading")
            if self.disturbance.kind != "none":
                raise ValueError("disturbance.kind: tau_pivot is actuated in the fully "
                                 "actuated reading; disturbances belong to 'single-motor'")

    # ----------------------------------------------------------- conversions
    def to_dict(self):
        """Plain dict (JSON/TOML-compatible) of the configuration."""
        d = dataclasses.asdict(self)

        def clean(v):
            if isinstance(v, np.ndarray):
                return v.tolist()
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items() if x is not None}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            if isinstance(v, Path):
                return str(v)
            return v

        return clean(d)

    @classmethod
    def from_dict(cls, data):
        """Build and validate from a dict (e.g. parsed TOML)."""
        return _from_dict(cls, copy.deepcopy(data), "")

    def replace(self, **changes):
        """A validated copy with some fields changed (``law``: a dict of law fields)."""
        d = self.to_dict()
        for k, v in changes.items():
            if k in ("law", "reference", "disturbance") and isinstance(v, dict):
                d[k].update(v)
            else:
                d[k] = v
        return Experiment.from_dict(d)

    # ----------------------------------------------------------- derived data
    @property
    def actuated(self):
        """Actuated torque channels ``[tau_pivot, tau_motor]``."""
        return (self.configuration == "fully-actuated", True)

    @property
    def error_channels(self):
        """Error channels that count: all four, or the pendulum's for the single motor."""
        return (0, 1, 2, 3) if self.configuration == "fully-actuated" else (0, 2)

    def design_parameters(self):
        """Design-model parameters (FMU defaults updated with ``parameters``)."""
        from .fmus import PLANT, default_parameters

        p = {k: v for k, v in default_parameters(PLANT).items() if k in PARAMETER_NAMES}
        p.update({k: float(v) for k, v in self.parameters.items()})
        return p

    def fmu_parameters(self, design=None):
        """Parameters given to the FMU: the design values times ``mismatch``."""
        p = dict(design or self.design_parameters())
        for k, f in self.mismatch.items():
            p[k] = p[k] * float(f)
        return p

    def time_grid(self):
        from .master import time_grid

        return time_grid(self.horizon, self.step)


def load_experiment(path):
    """Read an :class:`Experiment` from a TOML (or JSON) file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no experiment file {path}")
    text = path.read_bytes()
    try:
        if path.suffix == ".json":
            data = json.loads(text)
        else:
            data = tomllib.loads(text.decode())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    return Experiment.from_dict(data)


def build_feedback(exp, design=None):
    """The current-cycle feedback :class:`~ilc.laws.Gain` of an experiment (or None)."""
    from .laws import PD
    from .scenarios import single_motor_lqr

    law = exp.law
    if law.feedback == "none":
        return None
    if law.feedback == "lqr":
        step = exp.step if exp.placement == "master" else None   # None: continuous lqr
        return single_motor_lqr(design or exp.design_parameters(), step,
                                q=law.lqr_q, r=law.lqr_r)
    return PD(_gain("Kp", law.Kp), _gain("Kd", law.Kd), law.rate)


def build_law(exp, design=None):
    """The :class:`~ilc.laws.LearningLaw` of an experiment."""
    from .laws import (PD, CurrentCycle, Combined, LearningLaw, PaperSteps,
                       PreviousCycle, QFilter)

    law = exp.law
    fb = build_feedback(exp, design)
    q = QFilter(law.q_cutoff, law.q_order) if law.q_cutoff is not None else None
    learning = PD(_gain("learn_Kp", law.learn_Kp), _gain("learn_Kd", law.learn_Kd),
                  law.learn_rate)
    if law.type == "current":
        return CurrentCycle(fb, q_filter=q)
    if law.type == "previous":
        return PreviousCycle(learning, shift=law.shift, q_filter=q, stabilizer=fb)
    if law.type == "combined":
        return Combined(learning, fb, shift=law.shift, q_filter=q)
    if law.type == "paper-steps":
        return PaperSteps(_gain("learn_Kp", law.learn_Kp), _gain("learn_Kd", law.learn_Kd),
                          stabilizer=fb)
    repeat = LearningLaw()
    repeat.feedback = fb
    repeat.update = lambda record: record.u_ff.copy()
    repeat.name = "repeat"
    return repeat


@dataclass
class ExperimentResult:
    """An experiment, its run and its metrics."""

    experiment: Experiment
    run: object
    summary: dict
    per_trial: list

    @property
    def records(self):
        return self.run.records

    def metrics(self):
        """JSON-ready metrics."""
        return {"name": self.experiment.name, "stopped": self.run.stopped,
                "completed_trials": self.run.completed,
                "wall_time_s": self.run.wall_time, "step_time_s": self.run.step_time,
                "summary": self.summary, "per_trial": self.per_trial}


def make_runner(exp, design=None, feedback=None):
    """The :class:`~ilc.master.TrialRunner` of an experiment (caller closes it)."""
    from .fmus import CLOSED_LOOP, PLANT, fmu_path
    from .master import TrialRunner
    from .scenarios import initial_state, reference

    design = design or exp.design_parameters()
    if feedback is None:
        feedback = build_feedback(exp, design)
    t = exp.time_grid()
    in_fmu = feedback is not None and exp.placement == "fmu"
    path = exp.fmu or fmu_path(CLOSED_LOOP if in_fmu else PLANT)
    x0 = exp.x0 if exp.x0 is not None else initial_state(reference(exp, t, design))
    return TrialRunner(path, t, x0, parameters=exp.fmu_parameters(design), feedback=feedback,
                       placement=exp.placement, actuated=exp.actuated,
                       tolerance=exp.tolerance, interpolation=exp.interpolation)


def check_experiment(exp, design=None, feedback=None):
    """Refuse a sampled feedback that its step destabilises (python-control)."""
    if exp.placement != "master":
        return None
    design = design or exp.design_parameters()
    feedback = feedback if feedback is not None else build_feedback(exp, design)
    if feedback is None:
        return None
    from .linearize import upright_model
    from .master import check_sampled_loop

    actuation = "both" if exp.configuration == "fully-actuated" else "motor"
    sys = upright_model(design, actuation=actuation)
    try:
        return check_sampled_loop(sys, feedback, exp.step, exp.horizon,
                                  actuation=[0, 1] if actuation == "both" else [1])
    except ValueError as exc:
        raise ValueError(f"{exp.name}: {exc}") from None


def run_experiment(exp, progress=None, law=None):
    """Run an experiment on its FMU.

    Parameters
    ----------
    exp : Experiment
    progress : callable(record), optional
    law : LearningLaw, optional
        Overrides the law built from ``exp.law`` (e.g. a norm-optimal law);
        its ``feedback`` is the one applied.

    Returns
    -------
    ExperimentResult
    """
    from .master import DivergenceGuard, run_ilc
    from .metrics import summary, trial_metrics
    from .scenarios import disturbance_signal, reference

    design = exp.design_parameters()
    if law is None:
        law = build_law(exp, design)
    check_experiment(exp, design, law.feedback)
    t = exp.time_grid()
    y_ref = reference(exp, t, design)
    dist = disturbance_signal(exp, t)
    guard = DivergenceGuard(torque_limit=exp.torque_limit, growth=exp.growth,
                            channels=exp.error_channels)
    with make_runner(exp, design, law.feedback) as runner:
        run = run_ilc(runner, law, y_ref, exp.trials, disturbance=dist, guard=guard,
                      progress=progress)
    per_trial = [trial_metrics(r, tuple(exp.target)) for r in run.records]
    summ = summary(run.records, exp.error_channels, exp.threshold, tuple(exp.target))
    return ExperimentResult(exp, run, summ, per_trial)
