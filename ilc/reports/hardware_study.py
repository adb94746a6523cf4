"""The hardware section of ``ilc analyze``: certificates of the map as it runs (issue 13).

:func:`compute_hardware` builds the per-trial map of a hardware scenario
(:mod:`ilc.analysis.hardware`: zero-order hold, one-sample delay, the
controller's gain on its previous output, the law's Q-filter and
norm-optimal step, designed on the design model) on the design model and on
the FMU's plant (the scenario's mismatch), predicts the noise floor from
the measurement noise and the encoder quantisation, measures the floor in
FMU runs of the same scenario, and (optionally) evaluates the map over the
uncertainty set and the Q-filter trade-off.

The map is built from the loop's Markov parameters and the law's Riccati
sweeps (:func:`ilc.analysis.hardware.trial_map`), so it can be the
scenario's own 3 s trial (``horizon=None``: ``ilc analyze --hardware
full``); its eigenvalues and the floor's series still cost ``O(N^3)``, so
the default section runs a trial of :data:`HARDWARE_HORIZON` seconds of the
same loop and law, with the reference swing scaled by ``(horizon / T)^2``
so that it asks the motor for the same torque (the floor does not depend on
the reference: the map is linear), and the uncertainty set and the
trade-off curve run on such short trials in both modes.
"""

from __future__ import annotations

import contextlib
import ctypes
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ..analysis import hardware as hw
from ..errors import ConfigurationError
from ..experiment.problem import Problem
from ..experiment.run import build_law, run_experiment
from ..experiment.scenarios import scenario
from ..laws.operators import QFilter
from ..plant.vocabulary import INPUT_NAMES

__all__ = ["HARDWARE_HORIZON", "FULL_HORIZON", "HARDWARE_TRIALS", "FLOOR_TRIALS",
           "TRADE_OFF_CUTOFFS",
           "HardwareCertificate", "TradeOffPoint", "HardwareStudy", "hardware_problem",
           "hardware_loop", "law_parts", "q_filter_matrix", "fmu_variation", "certificate",
           "trade_off",
           "compute_hardware", "measured_floor", "one_blas_thread"]

#: trial length (s) of the default hardware analysis (N + 1 = T / h + 1 samples)
HARDWARE_HORIZON = 0.3
#: trial length (s) of the uncertainty set and the trade-off in ``ilc analyze --hardware
#: full`` (its certificates and floor use the scenario's own trial)
FULL_HORIZON = 0.5
#: trials of the FMU run that measures the floor
HARDWARE_TRIALS = 50
#: the last this many trials of that run make the measured floor
FLOOR_TRIALS = 20
#: Q-filter cut-offs (rad/s) of the trade-off curve
TRADE_OFF_CUTOFFS = (100.0, 150.0, 200.0, 300.0, 500.0, 800.0, 1200.0)
_MOTOR = INPUT_NAMES.index("tau_motor")
#: (get, set) thread-count functions of the OpenBLAS builds numpy and scipy ship
_BLAS_THREADS = (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
                 ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
                 ("openblas_get_num_threads", "openblas_set_num_threads"))


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with every loaded OpenBLAS on one thread (restored after).

    The matrices here (a few hundred rows) gain little from a second thread,
    and on a loaded machine OpenBLAS's waiting threads spin: measured, they
    multiplied this section's CPU time by four.  Does nothing where the
    libraries cannot be found (another BLAS, no ``/proc``).
    """
    restore = []
    try:
        with open("/proc/self/maps") as maps:
            paths = {ln.split()[-1] for ln in maps if "openblas" in ln and ".so" in ln}
    except OSError:
        paths = set()
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get, put in _BLAS_THREADS:
            getter, setter = getattr(lib, get, None), getattr(lib, put, None)
            if getter is not None and setter is not None:
                restore.append((setter, int(getter())))
                setter(1)
                break
    try:
        yield
    finally:
        for setter, n in restore:
            setter(n)


@dataclass(frozen=True)
class HardwareCertificate:
    """The per-trial map ``T = Q (I - L G_u)`` of one plant.

    Attributes
    ----------
    plant : str
    rho, norm : float
        Spectral radius and induced 2-norm of ``T``.
    weighted_rate, weighted_condition : float or None
        ``||T||_P`` of the Lyapunov-weighted norm and ``cond(P)`` (when
        ``rho < 1 <= norm``).
    monotone : str or None
        The norm monotone convergence holds in.
    floor_rms, floor_max, floor_max_p90 : float or None
        Predicted steady-state |theta1 error|: expected RMS over the trial,
        expected maximum and its 90th percentile (rad).
    """

    plant: str
    rho: float
    norm: float
    weighted_rate: float | None
    weighted_condition: float | None
    monotone: str | None
    floor_rms: float | None = None
    floor_max: float | None = None
    floor_max_p90: float | None = None


@dataclass(frozen=True)
class TradeOffPoint:
    """One Q-filter cut-off of the trade-off curve (on the FMU's plant).

    Attributes
    ----------
    cutoff : float
        rad/s.
    rho, norm, weighted_rate : float
    floor_rms, floor_max : float or None
        rad.
    worst_rho, worst_norm : float or None
        Over the uncertainty set (None when not computed).
    margin : float or None
        ``1 - worst_rho``: the robustness margin.
    """

    cutoff: float
    rho: float
    norm: float
    weighted_rate: float | None
    floor_rms: float | None
    floor_max: float | None
    worst_rho: float | None = None
    worst_norm: float | None = None
    margin: float | None = None


@dataclass(frozen=True)
class HardwareStudy:
    """Everything the hardware section shows.

    Attributes
    ----------
    scenario : str
    law : str
    horizon, step : float
    n : int
    delay : int
    cutoff : float or None
    noise : list of float
        The four noise standard deviations.
    quantum : list of float
        The four encoder steps (rad).
    lag : float
        The uncertainty set's actuator lag (s).
    design, plant : HardwareCertificate
        On the design model and on the FMU's plant.
    measured_rms, measured_max : list of float or None
        Per trial of the FMU run, |theta1 error| (rad).
    robust : dict or None
        ``worst_rho``, ``worst_norm``, their plants, ``failures``,
        ``not_monotone``, ``samples`` (count).
    trade_off : list of TradeOffPoint
    timings : dict
    set_horizon : float
        Trial length (s) of the uncertainty set and the trade-off.
    scenario_horizon : float
        The scenario's own trial length (s).
    previous_output_gain : float
        The controller's gain on its previous output (0: states only).
    """

    scenario: str
    law: str
    horizon: float
    step: float
    n: int
    delay: int
    cutoff: float | None
    noise: list
    quantum: list
    lag: float
    design: HardwareCertificate
    plant: HardwareCertificate
    measured_rms: list | None
    measured_max: list | None
    robust: dict | None
    trade_off: list
    timings: dict
    set_horizon: float | None = None
    previous_output_gain: float = 0.0
    scenario_horizon: float | None = None


def hardware_problem(key: str = "hardware", horizon: float | None = HARDWARE_HORIZON,
                     **changes) -> Problem:
    """A hardware scenario on a trial of ``horizon`` s, the swing scaled to the same torque.

    Parameters
    ----------
    key : str
        ``hardware`` or ``hardware-noise-free``.
    horizon : float or None
        Trial length (None: the scenario's).
    **changes
        Further :meth:`ilc.experiment.Experiment.replace` changes.

    Returns
    -------
    Problem
    """
    exp = scenario(key)
    if exp.hardware is None or not exp.hardware.enabled:
        raise ConfigurationError(f"scenario {key!r} is not a hardware configuration")
    if horizon is not None and horizon != exp.horizon:
        scale = (float(horizon) / exp.horizon) ** 2
        exp = exp.replace(horizon=float(horizon),
                          **{"reference.amplitude": exp.reference.amplitude * scale})
    return (exp.replace(**changes) if changes else exp).resolve()


def hardware_loop(problem: Problem) -> hw.HardwareLoop:
    """The sampled loop of a hardware problem on its design model."""
    if problem.hardware is None:
        raise ConfigurationError("the problem has no hardware configuration")
    if problem.sampling.period != 1:
        raise ConfigurationError("the lifted hardware map needs the controller period equal "
                                 "to the communication step")
    K_prev = getattr(problem.feedback, "K_prev", None)
    return hw.HardwareLoop(K=np.asarray(problem.feedback.K, float)[_MOTOR:_MOTOR + 1],
                           h=problem.step, n=problem.n_steps, delay=problem.hardware.delay,
                           params=dict(problem.design),
                           K_prev=0.0 if K_prev is None else float(K_prev[_MOTOR, _MOTOR]))


def law_parts(problem: Problem, loop: hw.HardwareLoop, cutoff: float | None | str = "law"
              ) -> tuple[np.ndarray | None, hw.NormOptimalSweep]:
    """``(Q, step)`` of the problem's law: the Q-filter matrix and the norm-optimal step.

    The law must be ``hardware-norm-optimal``; its step ``beta (G' W G + r
    I)^-1 G' W`` with ``du(t_N) = du(t_{N-1})`` is the law's own
    :class:`ilc.analysis.hardware.NormOptimalSweep` with the law's ``beta``,
    on the law's design model (the loop's: tested).

    Parameters
    ----------
    problem : Problem
    loop : HardwareLoop
        :func:`hardware_loop` of the problem.
    cutoff : float, None or "law"
        The Q-filter cut-off (rad/s; None: no filter; ``"law"``: the law's);
        another cut-off keeps the law's order and edge handling.
    """
    law = build_law(problem)
    if law.type != "hardware-norm-optimal":
        raise ConfigurationError(f"the hardware analysis needs the hardware-norm-optimal law, "
                                 f"got {law.type!r}")
    if law.model.n != loop.n:
        raise ConfigurationError(f"the law has {law.model.n} steps, the loop {loop.n}")
    return q_filter_matrix(problem, law, cutoff), law.sweep.scaled(law.beta)


def q_filter_matrix(problem: Problem, law, cutoff: float | None | str = "law"
                    ) -> np.ndarray | None:
    """The Q-filter matrix of the law (``"law"``), of none (None), or at another cut-off.

    Another cut-off keeps the law's order and edge handling.
    """
    if cutoff == "law" or cutoff is None:
        qf = law.q_filter if cutoff == "law" else None
    else:
        edge = problem.law.options.get("q_edge", "odd")
        qf = QFilter(float(cutoff), problem.law.q_order, edge=edge)
    return None if qf is None else qf.matrix(problem.n_steps + 1, problem.step)


def fmu_variation(problem: Problem, lag: float = 0.0) -> hw.PlantVariation:
    """The FMU's plant (design x mismatch) as a variation of the design model.

    A mismatch on ``g`` is the gravity moment's factor ``mgl``.
    """
    scales = {}
    for k, f in problem.experiment.mismatch.items():
        name = "mgl" if k == "g" else k
        if name not in hw.UNCERTAIN_PARAMETERS:
            raise ConfigurationError(f"mismatch on {k!r} is outside the uncertainty model "
                                     f"({', '.join(hw.UNCERTAIN_PARAMETERS)}, g)")
        scales[name] = float(f)
    return hw.PlantVariation(scales, lag, "FMU plant")


def _noise_var(problem: Problem) -> np.ndarray:
    """Per-sample measurement variance of the four channels."""
    h = problem.hardware
    return hw.channel_variance(h.noise, h.quantum())


def certificate(loop: hw.HardwareLoop, Q: np.ndarray | None, sweep: hw.NormOptimalSweep,
                variation: hw.PlantVariation | None, noise_var: np.ndarray | None,
                label: str) -> HardwareCertificate:
    """The certificate (and, with ``noise_var``, the floor) of the map on one plant.

    Parameters
    ----------
    loop : HardwareLoop
    Q : ndarray or None
        Q-filter matrix.
    sweep : NormOptimalSweep
        The law's step (:func:`law_parts`).
    variation : PlantVariation or None
        The plant (None: the design model).
    noise_var : ndarray, shape (4,), optional
        Per-channel measurement variance (None or zeros: no floor).
    label : str
    """
    floor_wanted = noise_var is not None and bool(np.any(noise_var))
    m = hw.trial_map(loop, variation, sweep, Q, noise_var if floor_wanted else None)
    c = m.certificate()
    floor = {}
    if floor_wanted and c["rho"] < 1.0:
        floor = m.floor()
    return HardwareCertificate(plant=label, rho=c["rho"], norm=c["norm"],
                               weighted_rate=c["weighted_rate"],
                               weighted_condition=c["weighted_condition"],
                               monotone=c["monotone"], floor_rms=floor.get("rms"),
                               floor_max=floor.get("max"), floor_max_p90=floor.get("max_p90"))


def trade_off(problem: Problem, cutoffs: Sequence[float] = TRADE_OFF_CUTOFFS,
              plants: Sequence[hw.PlantVariation] = (),
              known: dict[float, HardwareCertificate] | None = None) -> list[TradeOffPoint]:
    """Q-filter cut-off against convergence, noise floor and robustness (worst over ``plants``).

    Every point is the problem's law with another cut-off, on the FMU's plant;
    ``known`` holds certificates already computed (``{cutoff: certificate}``).
    """
    loop = hardware_loop(problem)
    var = _noise_var(problem)
    plant = fmu_variation(problem)
    known = known or {}
    law = build_law(problem)
    sweep = law.sweep.scaled(law.beta)              # one step for every cut-off
    out = []
    for cut in sorted(set(cutoffs) | set(known)):
        Q = q_filter_matrix(problem, law, cut)
        c = known.get(cut) or certificate(loop, Q, sweep, plant, var, plant.label)
        worst_rho = worst_norm = margin = None
        if plants:
            rc = hw.robust_certificate(loop, Q, sweep, plants)
            worst_rho, worst_norm, margin = rc.worst_rho, rc.worst_norm, 1.0 - rc.worst_rho
        out.append(TradeOffPoint(cutoff=float(cut), rho=c.rho, norm=c.norm,
                                 weighted_rate=c.weighted_rate, floor_rms=c.floor_rms,
                                 floor_max=c.floor_max, worst_rho=worst_rho,
                                 worst_norm=worst_norm, margin=margin))
    return out


def measured_floor(problem: Problem) -> tuple[list[float], list[float]]:
    """Per-trial RMS and max |theta1 error| (rad) of an FMU run of the problem."""
    res = run_experiment(problem, keep_traces="none")
    return ([float(m.rms_error[0]) for m in res.metrics],
            [float(m.max_abs_error[0]) for m in res.metrics])


def compute_hardware(key: str = "hardware", horizon: float | None = HARDWARE_HORIZON,
                     run: bool = True, trials: int = HARDWARE_TRIALS, robust_samples: int = 0,
                     cutoffs: Sequence[float] = (), margins: bool = False, seed: int = 0,
                     progress: Callable[[str], None] | None = None,
                     set_horizon: float | None | str = "same") -> HardwareStudy:
    """The hardware section's numbers.

    Parameters
    ----------
    key : str
        Hardware scenario.
    horizon : float or None
        Trial length of the certificates, the floor and the FMU run (None:
        the scenario's own).
    run : bool
        Measure the floor in an FMU run of ``trials`` trials.
    trials : int
        Trials of that run (the floor: the mean over the last :data:`FLOOR_TRIALS`).
    robust_samples : int
        Latin-hypercube samples of the uncertainty set (0: the set is not
        evaluated); its 32 vertices and the nominal plant are added.
    cutoffs : sequence of float
        Cut-offs of the trade-off curve (empty: none).
    margins : bool
        Give each cut-off its robustness margin, the worst case over the
        nominal plant and the 32 vertices of the set (all with the lag).
    seed : int
        Of the Latin hypercube.
    progress : callable(str), optional
    set_horizon : float, None or "same"
        Trial length of the uncertainty set and the trade-off (``"same"``:
        ``horizon``; None: the scenario's).

    Returns
    -------
    HardwareStudy
    """
    with one_blas_thread():
        return _compute_hardware(key, horizon, run, trials, robust_samples, cutoffs, margins,
                                 seed, progress or (lambda s: None), set_horizon)


def _compute_hardware(key, horizon, run, trials, robust_samples, cutoffs, margins, seed,
                      say, set_horizon) -> HardwareStudy:
    timings: dict[str, float] = {}
    t0 = time.process_time()
    problem = hardware_problem(key, horizon, trials=trials)
    loop = hardware_loop(problem)
    Q, sweep = law_parts(problem, loop)
    var = _noise_var(problem)
    plant = fmu_variation(problem)
    say(f"hardware: certificates of the per-trial map ({problem.n_steps + 1} samples)")
    design = certificate(loop, Q, sweep, None, None, "design model")
    on_plant = certificate(loop, Q, sweep, plant, var, plant.label)
    timings[f"hardware: certificates and floors (design model, FMU plant; "
            f"{problem.horizon:g} s trial)"] = time.process_time() - t0
    rms = mx = None
    if run:
        say(f"hardware: {trials} trials on the FMU")
        t1 = time.process_time()
        rms, mx = measured_floor(problem)
        timings[f"hardware: {trials} FMU trials of {problem.horizon:g} s"] = \
            time.process_time() - t1
    same = isinstance(set_horizon, str)
    set_problem = problem if same else hardware_problem(key, set_horizon, trials=trials)
    set_loop = loop if same else hardware_loop(set_problem)
    set_Q, set_sweep = (Q, sweep) if same else law_parts(set_problem, set_loop)
    robust = None
    if robust_samples > 0:
        say(f"hardware: uncertainty set ({robust_samples} samples and the vertices)")
        t1 = time.process_time()
        plants = hw.uncertainty_set(robust_samples, seed=seed)
        rc = hw.robust_certificate(set_loop, set_Q, set_sweep, plants)
        robust = {"samples": len(plants), "worst_rho": rc.worst_rho, "worst_norm": rc.worst_norm,
                  "worst_rho_plant": rc.worst_rho_plant, "worst_norm_plant": rc.worst_norm_plant,
                  "failures": rc.failures, "not_monotone": len(rc.not_monotone),
                  "horizon": set_problem.horizon}
        timings[f"hardware: uncertainty set ({len(plants)} plants, "
                f"{set_problem.horizon:g} s)"] = time.process_time() - t1
    curve: list[TradeOffPoint] = []
    if cutoffs:
        say("hardware: Q-filter trade-off")
        t1 = time.process_time()
        own = ({} if problem.law.q_cutoff is None or not same
               else {float(problem.law.q_cutoff): on_plant})
        curve = trade_off(set_problem, cutoffs, hw.uncertainty_set(0) if margins else (), own)
        timings[f"hardware: trade-off ({len(cutoffs)} cut-offs, "
                f"{set_problem.horizon:g} s)"] = time.process_time() - t1
    law = build_law(problem)
    return HardwareStudy(
        scenario=key, law=law.describe(), horizon=problem.horizon, step=problem.step,
        n=problem.n_steps, delay=problem.hardware.delay,
        cutoff=None if law.q_filter is None else float(law.q_filter.cutoff),
        noise=list(problem.hardware.noise), quantum=list(problem.hardware.quantum()),
        lag=hw.LAG_TIME_CONSTANT, design=design, plant=on_plant, measured_rms=rms,
        measured_max=mx, robust=robust, trade_off=curve, timings=timings,
        set_horizon=set_problem.horizon, previous_output_gain=loop.K_prev,
        scenario_horizon=scenario(key).horizon)
