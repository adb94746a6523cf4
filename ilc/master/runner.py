"""The trial runner: steps an FMU through fmpy on a fixed node grid.

:class:`TrialRunner` instantiates one FMU (co-simulation) once and runs
trials on a fixed node grid ``t_i = i*h``; between trials it calls
``fmi2Reset`` (or restores a saved FMU state), never reloads the library.
Per communication step it sets the inputs (value, then first and second
derivatives: the FMU interpolates each input as the Taylor polynomial
anchored at the node, :mod:`ilc.fmi.interpolation`), steps, and reads the
outputs, all through the low-level FMI functions with preallocated ctypes
views of numpy buffers (:class:`ilc.fmi.access.CoSimulation`).

Two FMU kinds, chosen by where the current-cycle feedback runs:

``placement="fmu"``
    The ClosedLoop FMU computes ``tau_j = u_ff_j + exp(n t) sum_k (Kp_jk
    e_k + Kd_jk de_k/dt)`` continuously (the full 2x4 gain through its
    diagonal and cross-coupling gains, :func:`closed_loop_parameters`);
    the master feeds ``u_ff`` and the reference and reads the applied
    torques.
``placement="master"``
    The plant FMU; the master samples the outputs at each communication
    point and holds ``u_fb = exp(n t_i) K e(t_i)`` over the step (a digital
    controller).  :func:`ilc.analysis.sampled.check_sampled_loop` refuses
    loops that this sampling destabilises.  :class:`SampledFeedback` makes it
    a hardware-like controller: its own sample period (a multiple of the
    step), an optional one-sample computation delay, quantised measurements,
    and measurement noise given per trial (``run_trial(noise=...)``); a
    gain's ``K_prev`` (:class:`~ilc.laws.operators.Gain`) feeds its previous
    output back, ``c_i = exp(n t_i) K e_i - K_prev c_{i-1}``.

Two implementations of the stepping loops, chosen by ``loop``: the native
loop (:mod:`ilc.master.native`, a C library running the whole trial over the
FMU's own function pointers) whenever it is built and the FMU's functions
are in-process, and the Python loop otherwise; both make the same FMI calls
in the same order and give bitwise the same outputs.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigurationError, FMUError
from ..fmi.access import CoSimulation, ModelInfo
from ..fmi.access3 import open_cosimulation
from ..fmi.interpolation import ORDERS, input_polynomials
from ..laws.operators import Gain
from ..laws.record import TrialRecord
from ..plant.vocabulary import (
    ACTUATOR_PARAMETERS,
    CLOSED_LOOP_GAINS,
    CLOSED_LOOP_INPUTS,
    CLOSED_LOOP_TORQUES,
    CROSS_GAINS,
    GAIN_RATE_NAME,
    INPUT_NAMES,
    N_INPUTS,
    N_STATES,
    PARAMETER_NAMES,
    START_NAMES,
    STATE_NAMES,
    TOLERANCE_NAME,
    Actuation,
)
from .native import (
    FAILED_EXCHANGE,
    FAILED_READ,
    FAILED_START,
    FAILED_STEP,
    NativeLoop,
    native_loop,
    resolve_loop,
)

__all__ = ["TrialRunner", "TrialError", "SampledFeedback", "time_grid",
           "closed_loop_parameters", "PLACEMENTS", "TOLERANCE_RANGE", "ACTUATOR_TORQUE_LIMIT"]

#: where the current-cycle feedback runs
PLACEMENTS = ("fmu", "master")
#: the FMUs' fmi2SetupExperiment tolerance range
TOLERANCE_RANGE = (0.0, 1e-2)
#: the actuator model's torque limit (one of ``ACTUATOR_PARAMETERS``, issue 13)
ACTUATOR_TORQUE_LIMIT = "motor_torque_limit"


class TrialError(FMUError):
    """An FMU call failed during a trial."""


@dataclass(frozen=True)
class SampledFeedback:
    """How the master samples the feedback (``placement="master"``).

    At every ``period``-th node the controller measures the four states
    (each rounded to the nearest multiple of its ``quantum``, half up, then
    the trial's measurement noise added), computes ``c_i = exp(n t_i) K (r_i
    - measured) - K_prev c_{i-1}`` (``c_{i-1}`` its output of the previous
    *sample*, zero before the first; ``K_prev`` of the feedback
    :class:`~ilc.laws.operators.Gain`) and holds it (zero-order hold) until
    the next sample; with ``delay=1`` each computed value is applied one
    sample later (zero before the first).  The default is today's digital
    controller: every step, no delay, exact measurements.

    Parameters
    ----------
    period : int
        Communication steps per controller sample (>= 1).
    delay : {0, 1}
        Controller samples between a measurement and its output.
    quantum : tuple of 4 floats, optional
        Measurement quantisation steps of ``[theta1, theta2, omega1, omega2]``
        (0: exact), e.g. ``2 pi / counts_per_revolution`` for an encoder.
    """

    period: int = 1
    delay: int = 0
    quantum: tuple[float, ...] | None = None

    def __post_init__(self):
        if isinstance(self.period, bool) or not isinstance(self.period, int) or self.period < 1:
            raise ConfigurationError(f"sampling period must be an integer >= 1 (communication "
                                     f"steps), got {self.period!r}")
        if self.delay not in (0, 1) or isinstance(self.delay, bool):
            raise ConfigurationError(f"sampling delay must be 0 or 1 samples, got {self.delay!r}")
        if self.quantum is not None:
            q = tuple(float(v) for v in self.quantum)
            if len(q) != N_STATES or not all(math.isfinite(v) and v >= 0 for v in q):
                raise ConfigurationError(f"sampling quantum must be 4 finite steps >= 0 "
                                         f"[theta1, theta2, omega1, omega2], got "
                                         f"{self.quantum!r}")
            object.__setattr__(self, "quantum", q if any(q) else None)

    @property
    def is_ideal(self) -> bool:
        """Every step, no delay, exact measurements (the plain digital controller)."""
        return self.period == 1 and self.delay == 0 and self.quantum is None


def time_grid(horizon: float, step: float) -> np.ndarray:
    """Node grid ``t_i = i*h``, ``i = 0..N`` with ``N = T/h`` (must be an integer).

    Parameters
    ----------
    horizon : float
        Trial length ``T`` (s).
    step : float
        Communication step ``h`` (s).

    Returns
    -------
    ndarray, shape (N+1,)

    Raises
    ------
    ConfigurationError
        Unless both are positive and ``T`` is an integer multiple (>= 2) of ``h``.
    """
    horizon, step = float(horizon), float(step)
    if not (np.isfinite(horizon) and horizon > 0):
        raise ConfigurationError(f"horizon must be positive, got {horizon}")
    if not (np.isfinite(step) and step > 0):
        raise ConfigurationError(f"step must be positive, got {step}")
    n = int(round(horizon / step))
    if n < 2 or abs(n * step - horizon) > 1e-9 * horizon:
        raise ConfigurationError(f"horizon {horizon} must be an integer multiple (>= 2) of "
                                 f"step {step}")
    return np.arange(n + 1) * step


def closed_loop_parameters(gain: Gain, variables=None) -> dict[str, float]:
    """ClosedLoop FMU parameters realising the feedback ``gain``.

    The FMU applies ``tau_j = u_ff_j + exp(gain_rate t) sum_k (Kp_jk e_k +
    Kd_jk de_k/dt)`` (``Kp_11 = Kp1``, ``Kp_22 = Kp2``, likewise ``Kd``), so
    any 2x4 ``K`` maps onto its diagonal and cross-coupling gains.

    Parameters
    ----------
    gain : Gain
    variables : collection of str, optional
        The FMU's variable names.  An FMU built before the cross-coupling
        gains existed is given only the diagonal ones, and refused if
        ``gain`` has cross terms.

    Returns
    -------
    dict
        ``{Kp1, Kp12, ..., Kd2, gain_rate: value}``.
    """
    if gain.has_previous_output:
        raise ConfigurationError("the ClosedLoop FMU's continuous feedback has no previous "
                                 "output for the gain's K_prev; run it sampled in the master "
                                 "(placement='master')")
    names = list(CLOSED_LOOP_GAINS)
    if variables is not None and not all(n in variables for n in CROSS_GAINS):
        if not gain.is_diagonal():
            raise ConfigurationError("this ClosedLoop FMU has no cross-coupling gains (Kp12, Kd12, "
                             "Kp21, Kd21) for the feedback's off-diagonal terms; rebuild it "
                             "('ilc build-fmu') or use placement='master'")
        names = [n for n in names if n not in CROSS_GAINS]
    params = {n: float(gain.K[CLOSED_LOOP_GAINS[n]]) for n in names}
    params[GAIN_RATE_NAME] = float(gain.rate)
    return params


def _vr_array(vrs):
    return (ctypes.c_uint * len(vrs))(*vrs)


def _row_views(arr):
    """ctypes double-array views of each row of a C-contiguous 2-D array."""
    n_cols = arr.shape[1]
    typ = ctypes.c_double * n_cols
    base = arr.ctypes.data
    stride = arr.strides[0]
    return [typ.from_address(base + i * stride) for i in range(arr.shape[0])]


class TrialRunner:
    """Runs trials of the plant or ClosedLoop FMU on a fixed grid.

    Parameters
    ----------
    fmu_path : str or Path
        The FMU: the ClosedLoop FMU when ``placement="fmu"`` and a
        feedback is given, the plant FMU otherwise.
    t : ndarray, shape (N+1,)
        Node grid (:func:`time_grid`).
    x0 : array_like, shape (4,)
        Initial state ``[theta1, theta2, omega1, omega2]``, the same every trial.
    parameters : dict, optional
        FMU parameter values (plant parameters; others are refused).
    feedback : Gain, optional
        Current-cycle operator applied during each trial.
    placement : {"fmu", "master"}
        Where ``feedback`` runs (see module docstring).
    actuation : Actuation or str
        Which torques are actuated; the feedforward of an unactuated channel
        is ignored (set to zero).
    tolerance : float
        Relative tolerance passed to ``fmi2SetupExperiment``.
    interpolation : {0, 1, 2}
        Order of the input polynomial sent per step
        (:func:`ilc.fmi.interpolation.input_polynomials`); capped at 0 when
        the FMU cannot interpolate inputs.
    reset : {"reset", "state"}
        Between trials: ``fmi2Reset`` and re-initialise, or restore the FMU
        state saved after the first initialisation.
    info : ModelInfo, optional
        The FMU's model description, when already read.
    instance : CoSimulation, optional
        An instance of ``fmu_path``'s FMU to use instead of a new one (a batch
        worker reuses one per FMU across experiments); it is reset before this
        runner's first trial when it has run before, and not freed by :meth:`close`.
    sampling : SampledFeedback, optional
        The sampled controller of ``placement="master"`` (default: every step,
        no delay, exact measurements).
    loop : {"auto", "native", "python"}, optional
        The stepping loop (:func:`ilc.master.native.resolve_loop`; None:
        ``$ILC_TRIAL_LOOP`` or ``"auto"``, the native loop whenever it can run).

    Attributes
    ----------
    instance : ilc.fmi.access.CoSimulation
        The FMU instance.
    loop : str
        The loop in use, ``"native"`` or ``"python"``.
    """

    def __init__(self, fmu_path, t, x0, parameters=None, feedback: Gain | None = None,
                 placement: str = "fmu", actuation: Actuation | str = Actuation.FULL,
                 tolerance: float = 1e-8, interpolation: int = 2, reset: str = "reset",
                 info: ModelInfo | None = None, instance: CoSimulation | None = None,
                 sampling: SampledFeedback | None = None, loop: str | None = None):
        self.t = np.asarray(t, dtype=float)
        self.h = float(self.t[1] - self.t[0])
        self.n = self.t.size - 1
        self.x0 = np.asarray(x0, dtype=float).reshape(-1)
        if self.x0.shape != (N_STATES,) or not np.all(np.isfinite(self.x0)):
            raise ConfigurationError(f"x0 must be 4 finite values [theta1, theta2, omega1, "
                                     f"omega2], got {x0!r}")
        if placement not in PLACEMENTS:
            raise ConfigurationError(f"placement must be 'fmu' or 'master', got {placement!r}")
        if reset not in ("reset", "state"):
            raise ConfigurationError(f"reset must be 'reset' or 'state', got {reset!r}")
        tolerance = float(tolerance)
        if not (TOLERANCE_RANGE[0] < tolerance <= TOLERANCE_RANGE[1]):
            raise ConfigurationError(f"tolerance must be in (0, {TOLERANCE_RANGE[1]:g}], "
                                     f"got {tolerance}")
        if interpolation not in ORDERS:
            raise ConfigurationError(f"interpolation must be 0, 1 or 2, got {interpolation}")
        self.tolerance = tolerance
        self.actuation = Actuation.parse(actuation)
        if feedback is not None:
            self.actuation.check_gain("feedback gain", feedback.K)
            self.actuation.check_gain("feedback gain K_prev", feedback.K_prev)
        self.feedback = feedback
        self.placement = placement
        self.in_fmu = feedback is not None and placement == "fmu"
        self.in_master = feedback is not None and placement == "master"
        self._has_prev = self.in_master and feedback.has_previous_output
        self.reset_mode = reset
        if sampling is not None and not isinstance(sampling, SampledFeedback):
            raise ConfigurationError(f"sampling must be a SampledFeedback, got {sampling!r}")
        if sampling is not None and not sampling.is_ideal and not self.in_master:
            raise ConfigurationError("a sampled controller (period, delay, quantum) needs a "
                                     "feedback with placement='master'")
        self.sampling = sampling or SampledFeedback()
        self.parameters = dict(parameters or {})
        known = set(PARAMETER_NAMES) | set(START_NAMES) | {TOLERANCE_NAME} \
            | set(ACTUATOR_PARAMETERS)
        bad = sorted(set(self.parameters) - known)
        if bad:
            raise ConfigurationError(f"unknown FMU parameter(s): {', '.join(bad)}")

        self._owns_instance = instance is None
        self.instance = (open_cosimulation(fmu_path, info)       # FMI 2.0 or 3.0
                         if instance is None else instance)
        try:
            self._setup(interpolation)
            self.loop = resolve_loop(loop, self.instance, previous_output=self._has_prev)
            self._native = native_loop() if self.loop == "native" else None
        except Exception:
            if self._owns_instance:
                self.instance.close()
            raise
        self.trials_run = 0
        self.step_time = 0.0   # wall time spent in the stepping loops
        self._state = None
        self._ref = None       # the reference whose derivatives self.derivs holds

    # ------------------------------------------------------------------ setup
    def _setup(self, interpolation):
        f = self.instance
        self.interpolation = interpolation if f.can_interpolate else 0
        out_names = list(STATE_NAMES)
        if self.in_fmu:
            in_names = list(CLOSED_LOOP_INPUTS)
            out_names += list(CLOSED_LOOP_TORQUES)
        else:
            in_names = list(INPUT_NAMES)
        self.in_names, self.out_names = in_names, out_names
        params = dict(self.parameters)
        params.update(zip(START_NAMES, self.x0, strict=True))
        if self.in_fmu:
            params.update(closed_loop_parameters(self.feedback, f.fmu.info.value_references))
        self.param_names = list(params)
        self._param_vr = _vr_array(f.vr(self.param_names))
        self._param_val = (ctypes.c_double * len(params))(*params.values())

        n_in, n_out, rows = len(in_names), len(out_names), self.n + 1
        self._vr_in = _vr_array(f.vr(in_names))
        self._vr_out = _vr_array(f.vr(out_names))
        self._n_in, self._n_out = n_in, n_out
        self.values = np.zeros((rows, n_in))
        self.derivs = np.zeros((rows, 2 * n_in))
        self.outputs = np.zeros((rows, n_out))
        self._V = _row_views(self.values)
        self._D = _row_views(self.derivs)
        self._O = _row_views(self.outputs)
        vr_in = f.vr(in_names)
        self._vr_der = _vr_array(vr_in + vr_in)
        self._order = (ctypes.c_int * (2 * n_in))(*([1] * n_in + [2] * n_in))
        self._n_der = 2 * n_in if self.interpolation > 0 else 0
        self._tl = self.t.tolist()
        # prebuilt ctypes arguments of the stepping loops
        self._c_t = [ctypes.c_double(x) for x in self._tl]
        self._c_h = ctypes.c_double(self.h)
        self._c_true = ctypes.c_int(1)
        self._c_ni = ctypes.c_size_t(n_in)
        self._c_nd = ctypes.c_size_t(self._n_der)
        self._c_no = ctypes.c_size_t(n_out)
        # the native loop's arguments
        self._t = np.ascontiguousarray(self.t)
        self._functions = NativeLoop.functions(f)
        if self.in_master:
            self._gain = np.ascontiguousarray(self.feedback.K, dtype=float)
            self._previous_gain = (np.ascontiguousarray(self.feedback.K_prev, dtype=float)
                                   if self._has_prev else None)
            self._weight = np.ascontiguousarray(self.feedback.weight(self.t))
            q = self.sampling.quantum
            self._quantum = None if q is None else np.array(q)

    # ----------------------------------------------------------------- trials
    def _status(self, status, what, i=None):
        if status > 1:
            where = "" if i is None else f" at t={self._tl[i]:.6g} s (step {i})"
            raise TrialError(f"{what} failed{where} with FMI status {status} "
                             f"(FMU {self.instance.path})")

    def _initialise(self):
        fmu = self.instance.slave
        if self.reset_mode == "state" and self._state is not None:
            fmu.setFMUstate(self._state)
            return
        if self.instance.used:
            fmu.reset()
        self.instance.used = True
        fmu.setupExperiment(tolerance=self.tolerance, startTime=0.0, stopTime=self._tl[-1])
        self._status(self.instance.setReal(self.instance.c, self._param_vr,
                                      ctypes.c_size_t(len(self._param_val)), self._param_val),
                     "setting parameters")
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        if self.reset_mode == "state":
            self._state = fmu.getFMUstate()

    def run_trial(self, u_ff, y_ref, disturbance=None, trial=None, noise=None, x0=None):
        """Run one trial and return its :class:`TrialRecord`.

        Parameters
        ----------
        u_ff : ndarray, shape (N+1, 2)
            Feedforward torques (unactuated channels ignored).
        y_ref : ndarray, shape (N+1, 4)
            Reference outputs.
        disturbance : ndarray, shape (N+1, 2), optional
            Torque added to the plant inputs (e.g. on ``tau_pivot``).
        trial : int, optional
            Trial index stored in the record (default: count of trials run + 1).
        noise : ndarray, shape (N+1, 4), optional
            Measurement noise added to the sampled states (``placement="master"``
            with a feedback only); a new realisation per trial is the caller's.
        x0 : array_like, shape (4,), optional
            The initial state of this trial (default: the runner's ``x0``); the
            runner keeps it for the following trials.

        Raises
        ------
        TrialError
            When an FMU call fails (e.g. the integrator gives up).
        """
        rows = self.n + 1
        u_ff = self.actuation.apply(u_ff)
        if u_ff.shape != (rows, N_INPUTS):
            raise ConfigurationError(f"u_ff must have shape ({rows}, 2), got {u_ff.shape}")
        y_ref = np.asarray(y_ref, dtype=float)
        if y_ref.shape != (rows, N_STATES):
            raise ConfigurationError(f"y_ref must have shape ({rows}, 4), got {y_ref.shape}")
        d = np.zeros((rows, N_INPUTS)) if disturbance is None else np.asarray(disturbance, float)
        if d.shape != (rows, N_INPUTS):
            raise ConfigurationError(f"disturbance must have shape ({rows}, 2), got {d.shape}")
        if not (np.all(np.isfinite(u_ff)) and np.all(np.isfinite(y_ref))):
            raise ConfigurationError("u_ff and y_ref must be finite")
        if noise is not None:
            if not self.in_master:
                raise ConfigurationError("measurement noise needs a feedback with "
                                         "placement='master'")
            noise = np.ascontiguousarray(noise, dtype=float)
            if noise.shape != (rows, N_STATES) or not np.all(np.isfinite(noise)):
                raise ConfigurationError(f"noise must be finite with shape ({rows}, 4), got "
                                         f"{noise.shape}")
        trial = self.trials_run + 1 if trial is None else trial
        if x0 is not None:
            self._set_x0(x0)

        n_in = self._n_in
        base = u_ff + d
        n_base = base.shape[1]
        self.values[:, :n_base] = base
        if self._native is not None:
            self._native.input_polynomials(base, self.h, self.interpolation, self.derivs, 0,
                                           n_in)
        else:
            du, d2u = input_polynomials(base, self.h, self.interpolation)
            self.derivs[:, :n_base] = du
            self.derivs[:, n_in:n_in + n_base] = d2u
        # the stencil acts column by column: a repeated reference's values and derivatives
        # are bit for bit those set before, so they are set once (no loop writes these columns)
        if self.in_fmu and (self._ref is None or not np.array_equal(self._ref, y_ref)):
            self.values[:, n_base:] = y_ref
            du, d2u = input_polynomials(y_ref, self.h, self.interpolation)
            self.derivs[:, n_base:n_in] = du
            self.derivs[:, n_in + n_base:] = d2u
            self._ref = y_ref.copy()
        self.outputs[:] = np.nan

        try:
            self._initialise()
        except TrialError:
            raise
        except Exception as exc:  # fmpy raises its own exception for a failed call
            raise TrialError(f"initialising the FMU for trial {trial} failed: {exc}") from exc
        self.trials_run += 1
        t0 = time.perf_counter()
        try:
            native = self.loop == "native"
            if self.in_master:
                base = u_ff + d
                if native:
                    self._native_master(y_ref, base, noise)
                elif self.sampling.is_ideal and noise is None and not self._has_prev:
                    self._loop_master(y_ref, base)
                else:
                    self._loop_sampled(y_ref, base, noise)
                tau = self.values.copy()
            else:
                if native:
                    self._native_open()
                else:
                    self._loop_open()
                tau = self.outputs[:, 4:6].copy() if self.in_fmu else self.values.copy()
        finally:
            self.step_time += time.perf_counter() - t0
        y = self.outputs[:, :4].copy()
        return TrialRecord(self.t, u_ff, tau, y, y_ref, disturbance=d, trial=trial)

    def _set_x0(self, x0):
        """Start the following trials from ``x0`` (the start parameters, set at initialisation)."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (N_STATES,) or not np.all(np.isfinite(x0)):
            raise ConfigurationError(f"x0 must be 4 finite values [theta1, theta2, omega1, "
                                     f"omega2], got {x0!r}")
        if np.array_equal(x0, self.x0):
            return
        if self.reset_mode == "state" and self._state is not None:
            raise ConfigurationError("a new x0 per trial needs reset='reset' (a saved FMU state "
                                     "holds the old initial state)")
        self.x0 = x0
        for name, value in zip(START_NAMES, x0, strict=True):
            self._param_val[self.param_names.index(name)] = float(value)

    _FAILED = {FAILED_START: ("setting the inputs at t=0", False),
               FAILED_STEP: ("fmi2DoStep", True),
               FAILED_EXCHANGE: ("exchanging inputs/outputs", True),
               FAILED_READ: ("reading the outputs at t=0", False)}

    def _native_failed(self, failure):
        """The TrialError the Python loop raises for the same failure."""
        if failure is None:
            return
        what, at_step = self._FAILED.get(failure.where, (None, False))
        if what is None:
            raise TrialError(f"the native trial loop refused its arguments (FMI status "
                             f"{failure.status}, FMU {self.instance.path})")
        self._status(failure.status, what, failure.step if at_step else None)

    def _native_open(self):
        """:meth:`_loop_open` in C."""
        self._native_failed(self._native.run_open(
            self._functions, self.instance.c, self._t, self.h, self._vr_in, self.values,
            self._vr_der, self._order, self._n_der, self.derivs, self._vr_out, self.outputs))

    def _native_master(self, y_ref, base, noise):
        """:meth:`_loop_master` / :meth:`_loop_sampled` in C."""
        smp = self.sampling
        self._native_failed(self._native.run_sampled(
            self._functions, self.instance.c, self._t, self.h, self._vr_in, self.values, base,
            self._vr_der, self._order, self._n_der, self.derivs, self._vr_out, self.outputs,
            self._gain, self._weight, y_ref, self._quantum, noise, smp.period, smp.delay,
            self._previous_gain))

    def _loop_open(self):
        """Inputs known in advance (feedback in the FMU, or none)."""
        f, c, h, one = self.instance, self.instance.c, self._c_h, self._c_true
        setReal, setDer, getReal, doStep = f.setReal, f.setDer, f.getReal, f.doStep
        vri, vrd, vro, order = self._vr_in, self._vr_der, self._vr_out, self._order
        ni, nd, no = self._c_ni, self._c_nd, self._c_no
        V, D, Out, tl = self._V, self._D, self._O, self._c_t
        s = setReal(c, vri, ni, V[0])
        if self._n_der:
            s |= setDer(c, vrd, nd, order, D[0])
        s |= getReal(c, vro, no, Out[0])
        self._status(s, "setting the inputs at t=0")
        if self._n_der:
            for i in range(self.n):
                s = doStep(c, tl[i], h, one)
                if s:
                    self._status(s, "fmi2DoStep", i)
                j = i + 1
                s = setReal(c, vri, ni, V[j]) | setDer(c, vrd, nd, order, D[j]) \
                    | getReal(c, vro, no, Out[j])
                if s > 1:
                    self._status(s, "exchanging inputs/outputs", j)
        else:
            for i in range(self.n):
                s = doStep(c, tl[i], h, one)
                if s:
                    self._status(s, "fmi2DoStep", i)
                j = i + 1
                s = setReal(c, vri, ni, V[j]) | getReal(c, vro, no, Out[j])
                if s > 1:
                    self._status(s, "exchanging inputs/outputs", j)

    def _loop_master(self, y_ref, base):
        """Feedback sampled in the master and held over each step."""
        f, c, h, one = self.instance, self.instance.c, self._c_h, self._c_true
        setReal, setDer, getReal, doStep = f.setReal, f.setDer, f.getReal, f.doStep
        vri, vrd, vro, order = self._vr_in, self._vr_der, self._vr_out, self._order
        ni, nd, no = self._c_ni, self._c_nd, self._c_no
        has_der = bool(self._n_der)
        V, D, Out, tl = self._V, self._D, self._O, self._c_t
        K = self.feedback.K
        w = self.feedback.weight(self.t).tolist()
        ref = y_ref.tolist()
        b0, b1 = base[:, 0].tolist(), base[:, 1].tolist()
        # only the non-zero gain entries, as (row, column, value)
        terms0 = [(j, float(K[0, j])) for j in range(4) if K[0, j]]
        terms1 = [(j, float(K[1, j])) for j in range(4) if K[1, j]]
        s = getReal(c, vro, no, Out[0])
        self._status(s, "reading the outputs at t=0")
        for i in range(self.n + 1):
            y, r, v = Out[i], ref[i], V[i]
            u0 = 0.0
            for j, k in terms0:
                u0 += k * (r[j] - y[j])
            u1 = 0.0
            for j, k in terms1:
                u1 += k * (r[j] - y[j])
            u0 *= w[i]
            u1 *= w[i]
            v[0] = b0[i] + u0
            v[1] = b1[i] + u1
            if i == self.n:
                break
            s = setReal(c, vri, ni, v)
            if has_der:
                s |= setDer(c, vrd, nd, order, D[i])
            s |= doStep(c, tl[i], h, one)
            s |= getReal(c, vro, no, Out[i + 1])
            if s > 1:
                self._status(s, "fmi2DoStep", i)

    def _loop_sampled(self, y_ref, base, noise):
        """:meth:`_loop_master` with a sample period, delay, quantisation, noise and ``K_prev``.

        The operations and their order are those of the native loop
        (``fmu/native/trial_loop.c``): the same outputs bit for bit.
        """
        f, c, h, one = self.instance, self.instance.c, self._c_h, self._c_true
        setReal, setDer, getReal, doStep = f.setReal, f.setDer, f.getReal, f.doStep
        vri, vrd, vro, order = self._vr_in, self._vr_der, self._vr_out, self._order
        ni, nd, no = self._c_ni, self._c_nd, self._c_no
        has_der = bool(self._n_der)
        V, D, Out, tl = self._V, self._D, self._O, self._c_t
        K = self.feedback.K
        w = self.feedback.weight(self.t).tolist()
        ref = y_ref.tolist()
        b = base.tolist()
        period, delay = self.sampling.period, self.sampling.delay
        quantum = self.sampling.quantum or (0.0,) * N_STATES
        noise = None if noise is None else noise.tolist()
        floor = math.floor
        rows = [[(j, float(K[k, j])) for j in range(N_STATES) if K[k, j]]
                for k in range(K.shape[0])]
        n_u = len(rows)
        Kc = self.feedback.K_prev
        # the previous output's non-zero gains, as for K (none: the old controller)
        prev_rows = [[(m, float(Kc[k, m])) for m in range(n_u) if Kc[k, m]]
                     for k in range(n_u)]
        held, pending = [0.0] * n_u, [0.0] * n_u
        fresh = [0.0] * n_u
        s = getReal(c, vro, no, Out[0])
        self._status(s, "reading the outputs at t=0")
        for i in range(self.n + 1):
            if i % period == 0:
                y, r = Out[i], ref[i]
                ym = [float(floor(y[j] / q + 0.5)) * q if q > 0.0 else y[j]
                      for j, q in enumerate(quantum)]
                if noise is not None:
                    ym = [m + e for m, e in zip(ym, noise[i], strict=True)]
                # the previous sample's output: pending under the delay, else the held one
                last = pending if delay else held
                for k, terms in enumerate(rows):
                    u = 0.0
                    for j, g in terms:
                        u += g * (r[j] - ym[j])
                    u *= w[i]
                    if prev_rows[k]:
                        p = 0.0
                        for m, g in prev_rows[k]:
                            p += g * last[m]
                        u -= p
                    fresh[k] = u
                # every channel's new output is computed from the old ones before any moves
                for k in range(n_u):
                    if delay:
                        held[k], pending[k] = pending[k], fresh[k]
                    else:
                        held[k] = fresh[k]
            v, bi = V[i], b[i]
            for k in range(n_u):
                v[k] = bi[k] + held[k]
            if i == self.n:
                break
            s = setReal(c, vri, ni, v)
            if has_der:
                s |= setDer(c, vrd, nd, order, D[i])
            s |= doStep(c, tl[i], h, one)
            s |= getReal(c, vro, no, Out[i + 1])
            if s > 1:
                self._status(s, "fmi2DoStep", i)

    def close(self):
        """Free the FMU instance and its extracted files."""
        if self._state is not None:
            with contextlib.suppress(Exception):   # the instance is freed next anyway
                self.instance.slave.freeFMUstate(self._state)
            self._state = None
        if self._owns_instance:
            self.instance.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


