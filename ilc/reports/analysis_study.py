"""The linear convergence analysis of ``ilc analyze``: computation only.

:func:`compute` linearises the plant FMU, evaluates every convergence
condition of :mod:`ilc.analysis` for each experiment's law, runs the
experiments through the master and compares the measured per-trial
contraction with the predictions.  The numbers come back as an
:class:`AnalysisResult` of typed records; :func:`ilc.reports.analysis.write_report`
renders them (``report.md``, ``report.html``, PNG figures, ``analysis.json``).

With no experiments given (:func:`default_experiments`): the paper's three
laws and gains (D-type, PD-type, exponential-gain D-type, all current-cycle)
in the fully actuated reading (run), a norm-optimal law over the paper's PD
loop, the project's two single-motor configurations, and the paper's gains
read on the motor alone (conditions only: that loop leaves the pendulum
unstable).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..analysis.conditions import (
    continuous_conditions,
    iteration_operator,
    learned_signal,
    lifted_conditions,
    trial_frequency_condition,
)
from ..analysis.lifted import TrialModel, c2d, lanczos_norm
from ..analysis.sampled import critical_step, digital_gain_limit, sampled_loop_radius
from ..errors import ConfigurationError
from ..experiment.config import Experiment
from ..experiment.problem import Problem
from ..experiment.run import ExperimentResult, build_law, run_experiment
from ..experiment.scenarios import paper_experiment, single_motor_experiment
from ..fmi.access import read_model
from ..fmi.build import fmu_path
from ..fmi.linearize import compare_jacobians
from ..laws import PD, D, Gain, LearningLaw, LiftedParts, QFilter, TrialRecord
from ..plant.model import input_to_acceleration, plant_parameters, upright_model
from ..plant.vocabulary import PLANT, Actuation
from .hardware_study import (
    FULL_HORIZON,
    HARDWARE_HORIZON,
    HARDWARE_TRIALS,
    TRADE_OFF_CUTOFFS,
    HardwareStudy,
    compute_hardware,
)

__all__ = ["Linearization", "SampledLoop", "LiftedNorms", "FrequencyCondition",
           "LawConditions", "ImplementedMap", "Prediction", "LawEntry", "AnalysisResult",
           "default_experiments", "plant_table1", "linearization", "law_conditions",
           "predictions", "compute", "implied_limit", "NORM_OPTIMAL_LANCZOS_STEPS",
           "LANCZOS_STEPS", "OFF_TOLERANCE", "FLOOR_DROP", "HARDWARE_MODES",
           "BASIC_CUTOFFS", "ROBUST_SAMPLES"]

#: Lanczos steps for the 2-norm of a law's per-trial map
LANCZOS_STEPS = 30
#: the same for a law with its own learning operator (norm-optimal): each product is a
#: PCG solve, and its dominant eigenvalue converges within ~10 steps here
NORM_OPTIMAL_LANCZOS_STEPS = 10
#: a one-step prediction further than this (relative) from the measured ratio is flagged
OFF_TOLERANCE = 0.1
#: a ratio within OFF_TOLERANCE of 1 once the error has fallen this much below the first
#: trial's is flagged "floor": the error stopped changing, which validates no prediction
FLOOR_DROP = 1e-2
#: the norm-optimal law of the default set (its trial model comes from the problem)
NORM_OPTIMAL_LAW = {"type": "norm-optimal", "q": [1.0, 1.0, 0.1, 0.1], "r": 1e-9}
#: what the hardware section computes: ``basic`` (certificates on the design model and the
#: FMU's plant, predicted against measured floor, the trade-off on the FMU's plant, all on a
#: short trial), ``full`` (the certificates and the floor on the scenario's own trial, and the
#: uncertainty set and each cut-off's robustness margin on a short one), ``none``
HARDWARE_MODES = ("basic", "full", "none")
#: Q-filter cut-offs (rad/s) of the basic trade-off curve (and the law's own)
BASIC_CUTOFFS = (100.0, 1000.0)
#: Latin-hypercube samples of the uncertainty set in the full hardware section
ROBUST_SAMPLES = 100
#: the paper's gains read on the motor alone (conditions only)
PAPER_GAINS_ON_MOTOR = (("d-type", D([0.0, 400.0])),
                        ("pd-type", PD([0.0, 80.0], [0.0, 400.0])),
                        ("exp-d-type", D([0.0, 400.0], rate=0.8)))


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class Linearization:
    """The upright linearisation in one actuation reading, checked against the FMU.

    Attributes
    ----------
    actuation : Actuation
    A, B, C, D : ndarray
        The analytic model (``C = I``, ``D = 0``).
    inputs : tuple of str
        The actuated torques.
    poles : list of float
        Real parts of the open-loop poles, ascending (rad/s).
    ranks : dict
        ``ctrb`` and ``ctrb_pendulum`` (``theta1, omega1`` from the inputs), and
        ``obsv_states``, ``obsv_velocities``, ``obsv_positions``.
    err_linearize, err_directional : dict
        Largest relative entry difference of ``A`` and ``B`` against the analytic
        Jacobian: ``control.linearize`` on the FMU, and ``fmi2GetDirectionalDerivative``.
    CB : ndarray, shape (2, m)
        Input-to-acceleration matrix.
    """

    actuation: Actuation
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...]
    poles: list[float]
    ranks: dict[str, int]
    err_linearize: dict[str, float]
    err_directional: dict[str, float]
    CB: np.ndarray


@dataclass(frozen=True)
class SampledLoop:
    """The trial loop sampled at the communication step and held (a digital controller).

    Attributes
    ----------
    h : float
    rho : float
        Spectral radius of ``A_d - B_d K`` at ``h`` (worst gain weight).
    rho_continuous : float
        ``max |exp(s h)|`` of the continuous loop.
    critical_step : float
        Largest step at which sampling keeps the continuous loop's stability
        (:func:`ilc.analysis.sampled.critical_step`, the criterion of ``placement = "master"``).
    gain_scale : float
        Largest scale of the whole gain a digital loop at ``h`` can have.
    single_channel_Kd_limit : ndarray
        ``2 / (h CB_jj)`` per actuated velocity loop.
    gain_limit : ndarray, shape (m, 4)
        ``gain_scale`` times the gain at its largest weight.
    scan : tuple of ndarray
        ``(scales, rho_digital, rho_allowed)`` of the gain-scale scan.
    """

    h: float
    rho: float
    rho_continuous: float
    critical_step: float
    gain_scale: float
    single_channel_Kd_limit: np.ndarray
    gain_limit: np.ndarray
    scan: tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class LiftedNorms:
    """Lifted (trial-domain) numbers of ``u_{k+1} = u_k + L e_k`` on the model of ``z``.

    Attributes
    ----------
    rho_previous, norm_previous : float
        ``rho(I - P L)``, ``||I - P L||``.
    rho_current, norm_current : float
        ``rho((I + P L)^-1)``, ``||(I + P L)^-1||``.
    norm_P : float
    stable_model : bool
        Whether the discrete model behind ``P`` is stable.
    """

    rho_previous: float
    rho_current: float
    norm_P: float
    norm_previous: float
    norm_current: float
    stable_model: bool


@dataclass(frozen=True)
class FrequencyCondition:
    """``sup_w s_max(Q (I - e^{jw s} L P(e^{jw})))`` at one frozen gain weight.

    Attributes
    ----------
    at : {"t=0", "t=T"}
        Where on the trial the gain weight is frozen.
    weight : float
    sup : float
    stable : bool
        Whether the trial loop's step map is stable (otherwise no certificate).
    sigma : ndarray
        The largest singular value per frequency of :attr:`LawConditions.omega`.
    """

    at: str
    weight: float
    sup: float
    stable: bool
    sigma: np.ndarray


@dataclass(frozen=True)
class LawConditions:
    """The convergence conditions of one learning gain (report sections 2-3).

    Attributes
    ----------
    name : str
    kind : {"current", "previous"}
        Which Arimoto condition applies.
    actuation : Actuation
    rate : float
        ``n`` of the gain weight ``exp(n t)``.
    h : float
        Communication step.
    K : ndarray, shape (m, 4)
        The actuated rows of the learning gain.
    Cz : ndarray, shape (m, 4)
        Learned output ``z = C_z x``.
    S : ndarray, shape (m,)
        Diagonal of the gain on ``z``.
    CB : ndarray, shape (m, m)
        ``C_z B``.
    rate_eigs : list of float
        Eigenvalues of ``CB S`` (1/s), ascending.
    continuous : dict
        Maxima over ``[0, T]`` of the continuous conditions (``max_previous``, ...).
    continuous_curve : tuple of ndarray
        ``(t, ||I - CB G(t)||, ||(I + CB G(t))^-1||)``.
    two_outputs : dict or None
        Single-motor reading: the conditions with both velocity errors as output.
    loop_poles : list of complex or None
        Poles of the continuous trial loop at the largest gain weight (by real part).
    sampled : SampledLoop or None
        The trial loop sampled at ``h`` (None without a trial loop).
    lifted : LiftedNorms
    omega : ndarray
        Frequencies (rad/sample) of :attr:`frequency`.
    frequency : list of FrequencyCondition
        At ``t = 0`` and, for an exponential gain, ``t = T``.
    """

    name: str
    kind: str
    actuation: Actuation
    rate: float
    h: float
    K: np.ndarray
    Cz: np.ndarray
    S: np.ndarray
    CB: np.ndarray
    rate_eigs: list[float]
    continuous: dict[str, float]
    continuous_curve: tuple[np.ndarray, np.ndarray, np.ndarray]
    two_outputs: dict[str, float] | None
    loop_poles: list[complex] | None
    sampled: SampledLoop | None
    lifted: LiftedNorms
    omega: np.ndarray
    frequency: list[FrequencyCondition]


@dataclass(frozen=True)
class ImplementedMap:
    """Lanczos lower bound on the 2-norm of the per-trial map as the master runs it.

    Attributes
    ----------
    space : {"error", "input"} or None
    norm_lower_bound : float or None
    error : str or None
        Why there is no map (a law without a lifted model).
    """

    space: str | None
    norm_lower_bound: float | None
    error: str | None = None


@dataclass(frozen=True)
class Prediction:
    """Measured against predicted per-trial contraction of the error norm.

    Attributes
    ----------
    norms : list of float
        Measured ``||e_k||`` per trial (Q-weighted for a law with error weights).
    measured, predicted : list of float
        Ratios ``||e_{k+1}|| / ||e_k||``: measured, and the linear trial model applied
        to the law's own update from the measured trial.
    prediction_error : list of float
        ``||e_pred - e_meas|| / ||e_meas||``.
    model_norms : list of float
        The law iterated on the linear model from the first measured trial.
    z_norms, z_measured, z_predicted : list of float or None
        The same for the learned signal ``z`` (where a lifted bound applies).
    bound : float or None
        The certified per-trial bound, if any.
    flags : list of str
        Per step: ``off`` (prediction more than :attr:`off_tolerance` away), ``bound``
        (a bound below 1 exceeded), ``floor`` (ratio 1 at an error :data:`FLOOR_DROP`
        below the first trial's: measured and predicted agree on nothing changing).
    position_norms, velocity_norms : list of float
        Unweighted 2-norms over the nodes of the experiment's position (rad) and
        velocity (rad/s) error channels, per trial (``norms`` mixes them).
    swing : float
        Largest |theta1| over the run (rad): how far the trials go from the upright
        linearisation of the trial model.
    limit_norms : list of float or None
        Per step, the limit error ``||e_inf||`` implied by the measured ratio and the
        law's predicted rate (:func:`implied_limit`; laws with a predicted rate only).
    off_tolerance : float
    stopped : str or None
        Why the run stopped early.
    wall_time : float
        Wall time of the FMU run (s).
    """

    norms: list[float]
    measured: list[float]
    predicted: list[float]
    prediction_error: list[float]
    model_norms: list[float]
    z_norms: list[float] | None
    z_measured: list[float] | None
    z_predicted: list[float] | None
    bound: float | None
    flags: list[str]
    off_tolerance: float
    stopped: str | None
    wall_time: float
    position_norms: list[float] = dataclasses.field(default_factory=list)
    velocity_norms: list[float] = dataclasses.field(default_factory=list)
    swing: float = float("nan")
    limit_norms: list[float] | None = None


@dataclass(frozen=True)
class LawEntry:
    """One analysed law: its experiment, conditions, guarantees and run.

    Attributes
    ----------
    key : str
    experiment : dict or None
        :meth:`Experiment.to_dict` (None for the conditions-only entries).
    law : str
        The law's description.
    actuation : Actuation
    conditions : LawConditions or None
        None for a law without a learning gain (norm-optimal).
    implemented : ImplementedMap or None
    norm_optimal : dict or None
        The law's guarantee on its model (:meth:`LearningLaw.model_guarantee`).
    run : Prediction or None
    max_abs_last : list of float or None
        Max |Error 1..4| of the last trial.
    """

    key: str
    experiment: dict | None
    law: str
    actuation: Actuation
    conditions: LawConditions | None = None
    implemented: ImplementedMap | None = None
    norm_optimal: dict | None = None
    run: Prediction | None = None
    max_abs_last: list[float] | None = None


@dataclass(frozen=True)
class AnalysisResult:
    """Everything ``ilc analyze`` computed.

    Attributes
    ----------
    parameters : dict
        Table 1, read from the plant FMU's model description.
    linearization : dict
        ``{Actuation: Linearization}``.
    laws : list of LawEntry
    timings : dict
        ``{computation: seconds}``, in the order computed.
    hardware : HardwareStudy or None
        The hardware configuration's certificates (issue 13), with the default set.
    """

    parameters: dict[str, float]
    linearization: dict[Actuation, Linearization]
    laws: list[LawEntry]
    timings: dict[str, float]
    hardware: HardwareStudy | None = None

    def to_json(self) -> dict:
        """The content of ``analysis.json``.

        Keys are the dataclass field names; arrays become lists, complex numbers
        ``[re, im]``, actuations their value, non-finite numbers strings.
        """
        return _jsonable(self)


def _jsonable(obj):
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, dict):
        return {(k.value if isinstance(k, enum.Enum) else str(k)): _jsonable(v)
                for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, complex):
        return [_jsonable(obj.real), _jsonable(obj.imag)]
    return obj


# -------------------------------------------------------------- experiments
def default_experiments(trials: int | None = None, horizon: float | None = None,
                        step: float | None = None) -> list[Experiment]:
    """The default analysis set, with optional overrides.

    Parameters
    ----------
    trials, horizon, step : optional
        Replace the experiments' values.

    Returns
    -------
    list of Experiment
        d-type, pd-type, exp-d-type, norm-optimal (over the paper's PD loop),
        single-motor, single-motor-previous.
    """
    changes = _changes(trials, horizon, step)
    out = [paper_experiment(key, **changes) for key in ("d-type", "pd-type", "exp-d-type")]
    out.append(paper_experiment("pd-type", **changes).replace(name="norm-optimal",
                                                              law=NORM_OPTIMAL_LAW))
    out += [single_motor_experiment(key, **changes)
            for key in ("single-motor", "single-motor-previous")]
    return out


def _changes(trials, horizon, step) -> dict:
    return {k: v for k, v in (("trials", trials), ("horizon", horizon), ("step", step))
            if v is not None}


# --------------------------------------------------------------- section 1
def plant_table1(fmu=None) -> dict[str, float]:
    """Table 1 as the plant FMU's model description declares it.

    Parameters
    ----------
    fmu : str or Path, optional
        Plant FMU (default: the built one).

    Returns
    -------
    dict
    """
    return plant_parameters(read_model(fmu if fmu is not None else fmu_path(PLANT)).parameters)


def linearization(params: dict[str, float], fmu=None) -> dict[Actuation, Linearization]:
    """Both readings' upright models, ranks and Jacobian agreement with the FMU.

    Parameters
    ----------
    params : dict
        Table 1 parameters (:func:`plant_table1`).
    fmu : str or Path, optional
        Plant FMU for the Jacobian checks.

    Returns
    -------
    dict
        ``{Actuation: Linearization}``, fully actuated first.
    """
    return {act: _linearize(params, act, fmu) for act in (Actuation.FULL, Actuation.MOTOR)}


def _rank(M) -> int:
    return int(np.linalg.matrix_rank(M))


def _linearize(p, act: Actuation, fmu) -> Linearization:
    import control  # python-control imports matplotlib: only where it is used

    sys = upright_model(p, act)
    cmp_ = compare_jacobians(fmu, p, act)
    ranks = {"ctrb": _rank(control.ctrb(sys.A, sys.B))}
    for name in ("states", "velocities", "positions"):
        s = upright_model(p, act, name)
        ranks[f"obsv_{name}"] = _rank(control.obsv(s.A, s.C))
    # pendulum part (theta1, omega1) from the inputs: what the stabiliser needs
    idx = [0, 2]
    ranks["ctrb_pendulum"] = _rank(control.ctrb(sys.A[np.ix_(idx, idx)], sys.B[idx, :]))
    return Linearization(
        actuation=act, A=np.asarray(sys.A), B=np.asarray(sys.B), C=np.asarray(sys.C),
        D=np.asarray(sys.D), inputs=tuple(sys.input_labels),
        poles=sorted(float(z.real) for z in sys.poles()), ranks=ranks,
        err_linearize=cmp_["err_linearize"], err_directional=cmp_["err_directional"],
        CB=input_to_acceleration(p, act))


# ------------------------------------------------------------ sections 2-3
def law_conditions(name: str, gain: Gain, kind: str, design: dict,
                   actuation: Actuation | str, h: float, horizon: float,
                   stabilizer: Gain | None = None, placement: str = "fmu", shift: int = 1,
                   q_filter: QFilter | None = None, interpolation: int = 0,
                   timings: dict[str, float] | None = None) -> LawConditions:
    """Sections 2-3 numbers for one learning gain.

    Parameters
    ----------
    name : str
    gain : Gain
        The learning gain (current-cycle: the feedback the law stores).
    kind : {"current", "previous"}
    design : dict
        Design-model parameters.
    actuation : Actuation or str
    h, horizon : float
        Communication step and trial length.
    stabilizer : Gain, optional
        Non-learning feedback during the trials (previous-cycle laws).
    placement : {"fmu", "master"}
    shift : int
        Time shift of a previous-cycle law.
    q_filter : QFilter, optional
    interpolation : {0, 1, 2}
    timings : dict, optional
        Receives the wall times of the lifted norms and the frequency condition.

    Returns
    -------
    LawConditions
    """
    timings = {} if timings is None else timings
    act = Actuation.parse(actuation)
    sys = upright_model(design, act)
    n = int(round(horizon / h))
    Cz, S = learned_signal(gain.K, act)
    CBz = Cz @ np.asarray(sys.B)
    cont = continuous_conditions(CBz, S, gain.rate, horizon)
    loop_poles, sampled = _trial_loop(sys, gain if kind == "current" else stabilizer, h,
                                      horizon, act)
    t0 = time.perf_counter()
    lifted = _lifted_norms(sys, gain, kind, Cz, S, h, n, stabilizer, placement, act)
    timings[f"{name}/{act.value}: lifted norms (N={n})"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    omega, frequency = _frequency(sys, gain, kind, h, horizon, placement, interpolation,
                                  stabilizer, shift, q_filter, act)
    timings[f"{name}/{act.value}: frequency condition"] = time.perf_counter() - t0
    return LawConditions(
        name=name, kind=kind, actuation=act, rate=gain.rate, h=float(h), K=act.restrict(gain.K),
        Cz=Cz, S=np.diag(S).copy(), CB=CBz,
        rate_eigs=sorted(float(v.real) for v in np.linalg.eigvals(CBz @ S)),
        continuous={k: cont[k] for k in cont if k.startswith("max_")},
        continuous_curve=(cont["t"], cont["previous"], cont["current"]),
        two_outputs=(_two_outputs(design, Cz, S, gain.rate, horizon)
                     if act is Actuation.MOTOR else None),
        loop_poles=loop_poles, sampled=sampled, lifted=lifted, omega=omega,
        frequency=frequency)


def _two_outputs(design, Cz, S, rate, horizon) -> dict[str, float]:
    """Single motor: the conditions with both velocity errors against the one input."""
    CBv = input_to_acceleration(design, Actuation.MOTOR)
    Gv = np.zeros((1, 2))
    Gv[0, 1] = S[0, 0] if Cz[0, 3] else 0.0
    if not Gv.any():
        Gv[0] = Cz[0, 2:] * S[0, 0]
    two = continuous_conditions(CBv, Gv, rate, horizon)
    return {k: two[k] for k in two if k.startswith("max_")}


def _trial_loop(sys, loop_gain, h, horizon, act) -> tuple[list[complex] | None,
                                                          SampledLoop | None]:
    """The loop during the trial: continuous poles, and sampled at ``h``."""
    if loop_gain is None:
        return None, None
    w = float(np.exp(loop_gain.rate * horizon))
    K = act.restrict(loop_gain.K)
    poles = sorted((complex(z) for z in np.linalg.eigvals(sys.A - w * sys.B @ K)),
                   key=lambda z: z.real)
    samp = sampled_loop_radius(sys, loop_gain, h, horizon, act)
    lim = digital_gain_limit(sys, loop_gain, h, horizon, act)
    CBa = np.array([np.asarray(sys.B)[2 + j, i] for i, j in enumerate(act.channels)])
    return poles, SampledLoop(
        h=float(h), rho=samp["rho"], rho_continuous=samp["rho_continuous"],
        critical_step=critical_step(sys, loop_gain, horizon, act), gain_scale=lim["scale"],
        # each velocity loop alone: x+ = (1 - h CB_jj Kd_j) x is stable for h CB_jj Kd_j < 2
        single_channel_Kd_limit=2.0 / (h * CBa), gain_limit=lim["gain"],
        scan=tuple(lim["scan"]))


def _lifted_norms(sys, gain, kind, Cz, S, h, n, stabilizer, placement, act) -> LiftedNorms:
    """Lifted, textbook form: the learned output of the model as run."""
    import control  # python-control imports matplotlib: only where it is used

    A, B = np.asarray(sys.A), np.asarray(sys.B)
    if kind == "current" or stabilizer is None:
        base = (A, B)
    else:
        Ks = act.restrict(stabilizer.K)
        base = (A - B @ Ks, B) if placement == "fmu" else None
    if base is not None:
        sysd = c2d(control.ss(base[0], base[1], Cz, 0), h)
        A_d, B_d = np.asarray(sysd.A), np.asarray(sysd.B)
    else:   # the stabiliser sampled in the master: closed after the hold
        sd = c2d(control.ss(A, B, np.eye(4), 0), h)
        A_d = np.asarray(sd.A) - np.asarray(sd.B) @ Ks
        B_d = np.asarray(sd.B)
    lam = np.exp(gain.rate * h * np.arange(1, n + 1))
    lift = lifted_conditions((A_d, B_d, Cz), lam[:, None, None] * S[None])
    return LiftedNorms(**lift,
                       stable_model=bool(np.max(np.abs(np.linalg.eigvals(A_d))) < 1.0))


def _frequency(sys, gain, kind, h, horizon, placement, interpolation, stabilizer, shift,
               q_filter, act) -> tuple[np.ndarray, list[FrequencyCondition]]:
    """Frequency-domain condition of the map the master runs (frozen gain weight)."""
    omega = np.logspace(-5, np.log10(np.pi), 600)
    q = q_filter.response(h, omega) if q_filter is not None else None
    out = []
    for at, w in (("t=0", 1.0), ("t=T", float(np.exp(gain.rate * horizon)))):
        sup, _, sig, stable = trial_frequency_condition(
            sys, gain, h, kind, placement, interpolation, stabilizer, shift, w, q, omega, act)
        out.append(FrequencyCondition(at, w, sup, stable, sig))
        if gain.rate == 0:
            break
    return omega, out


def _problem_conditions(key: str, problem: Problem, law: LearningLaw,
                        parts: LiftedParts | None, timings) -> LawConditions | None:
    if parts is None or parts.kind is None:
        return None
    return law_conditions(
        key, parts.condition_gain, parts.kind, problem.design, problem.actuation,
        problem.step, problem.horizon,
        stabilizer=None if parts.kind == "current" else law.feedback,
        placement=problem.placement, shift=parts.shift, q_filter=law.q_filter,
        interpolation=problem.interpolation, timings=timings)


def _lifted_parts(law: LearningLaw) -> LiftedParts | None:
    try:
        return law.lifted_parts()
    except ConfigurationError:   # a law without a lifted model: no conditions
        return None


def _implemented_map(model: TrialModel, law: LearningLaw, channels, steps: int
                     ) -> ImplementedMap:
    try:
        E, space = iteration_operator(model, law, channels)
    except ValueError as exc:
        return ImplementedMap(None, None, str(exc))
    return ImplementedMap(space, lanczos_norm(E, steps))


# --------------------------------------------------------------- section 6
def _frobenius(X) -> float:
    # einsum, not np.linalg.norm: OpenBLAS threads dot products of more than 1e4
    # numbers, and its woken helper thread then spins for a while (CPU, no speed)
    X = np.asarray(X, dtype=float)
    return float(np.sqrt(np.einsum("ij,ij", X, X)))


@dataclass(frozen=True)
class _TrialNorms:
    """The error norms of section 6 on one trial model."""

    model: TrialModel
    weights: np.ndarray
    channels: list[int]
    Cz: np.ndarray | None

    def norm(self, e) -> float:
        return _frobenius((e[1:] * self.weights)[:, self.channels])

    def unit_norm(self, e, velocity: bool) -> float:
        """Unweighted 2-norm of the error channels of one unit (rad or rad/s)."""
        cols = [c for c in self.channels if (c >= 2) == velocity]
        return _frobenius(e[1:, cols]) if cols else float("nan")

    def znorm(self, e) -> float:
        return _frobenius(e[1:] @ self.Cz.T)

    def step(self, e, du) -> np.ndarray:
        """``e - G du`` (the initial error is not an output of the model)."""
        return np.vstack([e[:1], e[1:] - self.model.simulate(du[:, self.model.channels])])


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else float("nan")


def predictions(problem: Problem, result: ExperimentResult, law: LearningLaw,
                model: TrialModel | None = None, Cz: np.ndarray | None = None,
                bound: float | None = None) -> Prediction:
    """Measured against predicted per-trial contraction of the error norm.

    The one-step prediction applies the linear trial model to the law's own
    update from the measured trial: ``e_{k+1} = e_k - G (u_{k+1} - u_k)``.
    The model run iterates the law on the linear model from the first
    measured trial.

    Parameters
    ----------
    problem : Problem
    result : ExperimentResult
        The FMU run of ``law`` on ``problem``.
    law : LearningLaw
        The law that ran (reset and iterated again for the model run).
    model : TrialModel, optional
        Default: the problem's trial model with the law's feedback.
    Cz : ndarray (q, 4), optional
        Learned output; adds the ratios of ``||Cz e||`` (where a lifted
        bound applies).
    bound : float, optional
        Certified per-trial bound (on ``||Cz e||`` with ``Cz``).

    Returns
    -------
    Prediction
    """
    model = model or problem.trial_model(law.feedback)
    tn = _TrialNorms(model, law.error_weights(), list(problem.error_channels), Cz)
    records = result.records
    norms = [tn.norm(r.error) for r in records]
    z_norms = None if Cz is None else [tn.znorm(r.error) for r in records]
    measured, predicted, pred_err, z_measured, z_predicted = [], [], [], [], []
    for k in range(len(records) - 1):
        a, b = records[k], records[k + 1]
        e_pred = tn.step(a.error, b.u_ff - a.u_ff)
        measured.append(_ratio(norms[k + 1], norms[k]))
        predicted.append(_ratio(tn.norm(e_pred), norms[k]))
        pred_err.append(tn.norm(e_pred - b.error) / max(norms[k + 1], 1e-300))
        if Cz is not None:
            z_measured.append(_ratio(z_norms[k + 1], z_norms[k]))
            z_predicted.append(_ratio(tn.znorm(e_pred), z_norms[k]))
    model_norms = _model_run(problem, records, law, tn)
    return Prediction(
        position_norms=[tn.unit_norm(r.error, False) for r in records],
        velocity_norms=[tn.unit_norm(r.error, True) for r in records],
        swing=max((float(np.max(np.abs(r.y[:, 0]))) for r in records), default=float("nan")),
        norms=norms, measured=measured, predicted=predicted, prediction_error=pred_err,
        model_norms=model_norms, z_norms=z_norms,
        z_measured=None if Cz is None else z_measured,
        z_predicted=None if Cz is None else z_predicted, bound=bound,
        flags=_flags(measured, predicted, z_measured if Cz is not None else None, bound,
                     norms),
        off_tolerance=OFF_TOLERANCE, stopped=result.run.stopped,
        wall_time=result.run.wall_time)


def implied_limit(norms, measured, rate: float) -> list[float]:
    """The limit error norm implied by each measured ratio and a predicted rate.

    With ``e_k = e_inf + d_k``, ``||d_{k+1}|| = rate ||d_k||`` and ``d_k``
    orthogonal to ``e_inf`` (the norms add in quadrature), ``||e_{k+1}||^2 -
    rate^2 ||e_k||^2 = (1 - rate^2) ||e_inf||^2``.  A value that stays put
    from step to step means the measured ratio rises past ``rate`` because
    the error converges to a nonzero limit, not because the prediction fails.

    Parameters
    ----------
    norms : sequence of float
        ``||e_k||`` per trial.
    measured : sequence of float
        ``||e_{k+1}|| / ||e_k||`` per step.
    rate : float
        The predicted rate (below 1).

    Returns
    -------
    list of float
        Per step ``||e_inf||`` (NaN where the ratio is below ``rate``).
    """
    out = []
    for n, m in zip(norms, measured, strict=False):
        gap = (m * m - rate * rate) * n * n / (1.0 - rate * rate)
        out.append(float(np.sqrt(gap)) if gap >= 0 else float("nan"))
    return out


def _model_run(problem: Problem, records, law: LearningLaw, tn: _TrialNorms) -> list[float]:
    """``||e_k||`` of the law iterated on the linear model from the first measured trial."""
    if not records:
        return []
    law.reset()
    r0 = records[0]
    u, e = r0.u_ff.copy(), r0.error.copy()
    norms = []
    for k in range(len(records)):
        norms.append(tn.norm(e))
        if k == len(records) - 1:
            break
        tau = u + r0.disturbance
        if law.feedback is not None:
            tau = tau + law.feedback(r0.t, e)
        rec = TrialRecord(r0.t, u, tau, r0.y_ref - e, r0.y_ref, disturbance=r0.disturbance,
                          trial=k + 1)
        u_next = problem.actuation.apply(law.update(rec))
        e = tn.step(e, u_next - u)
        u = u_next
    return norms


def _flags(measured, predicted, z_measured, bound, norms=None, tol=OFF_TOLERANCE
           ) -> list[str]:
    """Per step: "off" (one-step prediction > ``tol`` away), "bound" (a certified
    bound below 1 exceeded, in the norm it applies to), "floor" (a ratio of 1 once the
    error has fallen :data:`FLOOR_DROP` below the first trial's)."""
    flags = []
    zm = z_measured or [None] * len(measured)
    for k, (m, p, z) in enumerate(zip(measured, predicted, zm, strict=True)):
        f = []
        if abs(m - p) > tol * max(abs(m), abs(p)):
            f.append("off")
        if (norms is not None and abs(m - 1.0) <= tol
                and norms[k + 1] <= FLOOR_DROP * norms[0]):
            f.append("floor")
        if bound is not None and bound < 1.0:
            check = z if z is not None else m
            if check > bound * (1 + 1e-9):
                f.append("bound")
        flags.append(",".join(f))
    return flags


# ------------------------------------------------------------------ driver
def compute(experiments: list[Experiment] | None = None, run: bool = True,
            trials: int | None = None, horizon: float | None = None,
            step: float | None = None, progress: Callable[[str], None] | None = None,
            fmu=None, hardware: str = "basic") -> AnalysisResult:
    """Compute the whole analysis (:func:`ilc.reports.analysis.analyze` also writes it).

    Parameters
    ----------
    experiments : list of Experiment, optional
        Default :func:`default_experiments` (and the paper's gains on the
        motor alone, conditions only).
    run : bool
        Run the experiments through the master (section 6).
    trials, horizon, step : optional
        Overrides for the experiments.
    progress : callable(str), optional
    fmu : str or Path, optional
        Plant FMU for the linearisation (default: the built one).
    hardware : {"basic", "full", "none"}
        The hardware section (:data:`HARDWARE_MODES`), with the default set only.

    Returns
    -------
    AnalysisResult

    Raises
    ------
    ConfigurationError
        For an experiment that does not resolve.
    """
    say = progress or (lambda s: None)
    if hardware not in HARDWARE_MODES:
        raise ConfigurationError(f"hardware must be one of {', '.join(HARDWARE_MODES)}, got "
                                 f"{hardware!r}")
    paper_motor = experiments is None
    changes = _changes(trials, horizon, step)
    if experiments is None:
        experiments = default_experiments(trials, horizon, step)
    elif changes:
        experiments = [e.replace(**changes) for e in experiments]
    problems = [(exp.name, exp.resolve()) for exp in experiments]
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    say("linearising the FMU")
    params = plant_table1(fmu)
    lin = linearization(params, fmu)
    timings["linearisation and Jacobian checks"] = time.perf_counter() - t0
    laws = [_analyze_problem(key, problem, run, timings, say) for key, problem in problems]
    if paper_motor:
        laws += _paper_gains_on_motor(problems[0][1], timings, say)
    study = None
    if paper_motor and hardware != "none":
        full = hardware == "full"
        # full: the certificates and the floor on the scenario's own trial, the set and the
        # trade-off (a map per plant and cut-off) on a short one
        short = FULL_HORIZON if full else HARDWARE_HORIZON
        short = short if horizon is None else min(horizon, short)
        study = compute_hardware(
            horizon=(horizon if full else short),
            run=run, trials=HARDWARE_TRIALS if trials is None else trials,
            robust_samples=ROBUST_SAMPLES if full else 0,
            cutoffs=TRADE_OFF_CUTOFFS if full else BASIC_CUTOFFS, margins=full, progress=say,
            set_horizon=short if full else "same")
        timings.update(study.timings)
    return AnalysisResult(parameters=params, linearization=lin, laws=laws, timings=timings,
                          hardware=study)


def _analyze_problem(key: str, problem: Problem, run: bool, timings: dict[str, float],
                     say) -> LawEntry:
    law = build_law(problem)
    parts = _lifted_parts(law)
    say(f"conditions: {key}")
    conditions = _problem_conditions(key, problem, law, parts, timings)
    t1 = time.perf_counter()
    model = problem.trial_model(law.feedback)
    timings[f"{key}: trial model"] = time.perf_counter() - t1
    # a law's own learning operator (norm-optimal) costs an inner solve per product
    steps = (NORM_OPTIMAL_LANCZOS_STEPS if parts is not None and parts.operator is not None
             else LANCZOS_STEPS)
    t1 = time.perf_counter()
    implemented = _implemented_map(model, law, problem.error_channels, steps)
    timings[f"{key}: ||E|| of the implemented map (Lanczos)"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    guarantee = law.model_guarantee(steps)
    if guarantee is not None:
        timings[f"{key}: norm-optimal predicted rate"] = time.perf_counter() - t1
    entry = LawEntry(key=key, experiment=problem.experiment.to_dict(), law=law.describe(),
                     actuation=problem.actuation, conditions=conditions,
                     implemented=implemented, norm_optimal=guarantee)
    if not run:
        return entry
    say(f"running: {key} ({problem.trials} trials)")
    res = run_experiment(problem, law=law, keep_traces="all")   # section 6 reads every pair
    bound = None
    if guarantee is not None:
        bound = guarantee["bound_Q_norm"]
    elif conditions is not None and conditions.kind == "previous" and law.q_filter is None:
        bound = conditions.lifted.norm_previous
    # the learned signal's ratios where the lifted bound applies (not the Q-norm one)
    Cz = conditions.Cz if conditions is not None and guarantee is None else None
    t1 = time.perf_counter()
    pred = predictions(problem, res, law, model, Cz, bound)
    if guarantee is not None and guarantee.get("predicted_input_rate", 1.0) < 1.0:
        pred = dataclasses.replace(pred, limit_norms=implied_limit(
            pred.norms, pred.measured, guarantee["predicted_input_rate"]))
    n_run = res.run.completed
    timings[f"{key}: {n_run} trials, FMU step loops"] = res.run.step_time
    timings[f"{key}: {n_run} trials, law updates and checks"] = (res.run.wall_time
                                                                 - res.run.step_time)
    timings[f"{key}: predictions on the linear model"] = time.perf_counter() - t1
    last = list(res.metrics[-1].max_abs_error) if res.metrics else None
    return dataclasses.replace(entry, run=pred, max_abs_last=last)


def _paper_gains_on_motor(problem: Problem, timings: dict[str, float], say) -> list[LawEntry]:
    """The paper's gains read on the motor alone: conditions only (the loop is unstable)."""
    out = []
    for key, gain in PAPER_GAINS_ON_MOTOR:
        say(f"conditions: {key} on the motor alone")
        name = f"{key} (motor only)"
        c = law_conditions(name, gain, "current", problem.design, Actuation.MOTOR,
                           problem.step, problem.horizon,
                           interpolation=problem.interpolation, timings=timings)
        out.append(LawEntry(key=name, experiment=None,
                            law="current-cycle, paper gains on tau_motor only",
                            actuation=Actuation.MOTOR, conditions=c))
    return out
