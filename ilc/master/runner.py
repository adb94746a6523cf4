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
    loops that this sampling destabilises.
"""

from __future__ import annotations

import contextlib
import ctypes
import time

import numpy as np

from ..errors import ConfigurationError, FMUError
from ..fmi.access import FMU, CoSimulation, ModelInfo
from ..fmi.interpolation import ORDERS, input_polynomials
from ..laws.operators import Gain
from ..laws.record import TrialRecord
from ..plant.vocabulary import (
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

__all__ = ["TrialRunner", "TrialError", "time_grid", "closed_loop_parameters", "PLACEMENTS",
           "TOLERANCE_RANGE"]

#: where the current-cycle feedback runs
PLACEMENTS = ("fmu", "master")
#: the FMUs' fmi2SetupExperiment tolerance range
TOLERANCE_RANGE = (0.0, 1e-2)


class TrialError(FMUError):
    """An FMU call failed during a trial."""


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

    Attributes
    ----------
    instance : ilc.fmi.access.CoSimulation
        The FMU instance.
    """

    def __init__(self, fmu_path, t, x0, parameters=None, feedback: Gain | None = None,
                 placement: str = "fmu", actuation: Actuation | str = Actuation.FULL,
                 tolerance: float = 1e-8, interpolation: int = 2, reset: str = "reset",
                 info: ModelInfo | None = None, instance: CoSimulation | None = None):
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
        self.feedback = feedback
        self.placement = placement
        self.in_fmu = feedback is not None and placement == "fmu"
        self.in_master = feedback is not None and placement == "master"
        self.reset_mode = reset
        self.parameters = dict(parameters or {})
        known = set(PARAMETER_NAMES) | set(START_NAMES) | {TOLERANCE_NAME}
        bad = sorted(set(self.parameters) - known)
        if bad:
            raise ConfigurationError(f"unknown FMU parameter(s): {', '.join(bad)}")

        self._owns_instance = instance is None
        self.instance = FMU(fmu_path, info=info).cosimulation() if instance is None else instance
        try:
            self._setup(interpolation)
        except Exception:
            if self._owns_instance:
                self.instance.close()
            raise
        self.trials_run = 0
        self.step_time = 0.0   # wall time spent in the stepping loops
        self._state = None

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

    def run_trial(self, u_ff, y_ref, disturbance=None, trial=None):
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
        trial = self.trials_run + 1 if trial is None else trial

        n_in = self._n_in
        signal = np.hstack([u_ff + d, y_ref]) if self.in_fmu else u_ff + d
        self.values[:] = signal
        du, d2u = input_polynomials(signal, self.h, self.interpolation)
        self.derivs[:, :n_in] = du
        self.derivs[:, n_in:] = d2u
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
            if self.in_master:
                tau = self._loop_master(y_ref, u_ff + d)
            else:
                self._loop_open()
                tau = self.outputs[:, 4:6].copy() if self.in_fmu else self.values.copy()
        finally:
            self.step_time += time.perf_counter() - t0
        y = self.outputs[:, :4].copy()
        return TrialRecord(self.t, u_ff, tau, y, y_ref, disturbance=d, trial=trial)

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
        return self.values.copy()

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


