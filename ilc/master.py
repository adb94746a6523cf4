"""The ILC master: steps an FMU through fmpy, trial after trial.

:class:`TrialRunner` instantiates one FMU (co-simulation) once and runs
trials on a fixed node grid ``t_i = i*h``; between trials it calls
``fmi2Reset`` (or restores a saved FMU state), never reloads the library.
Per communication step it sets the inputs (value, then first and second
derivatives: the FMU interpolates each input as the Taylor polynomial
anchored at the node), steps, and reads the outputs, all through the
low-level FMI functions with preallocated ctypes views of numpy buffers.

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
    controller).  :func:`check_sampled_loop` refuses loops that this
    sampling destabilises.

:func:`run_ilc` iterates trials with a learning law and a
:class:`DivergenceGuard`, and keeps every completed trial when it stops.
"""

import ctypes
import shutil
import time
from dataclasses import dataclass, field

import numpy as np

from .laws import N_INPUTS, N_OUTPUTS, OUTPUT_NAMES, TrialRecord

__all__ = ["TrialRunner", "TrialError", "DivergenceGuard", "RunResult", "run_ilc",
           "input_polynomials", "check_sampled_loop", "time_grid", "closed_loop_parameters",
           "CLOSED_LOOP_GAINS"]

PLANT_PARAMETERS = ("m1", "m2", "l1", "l2", "i1", "i2", "g")
START_NAMES = ("theta1_start", "theta2_start", "omega1_start", "omega2_start")


class TrialError(RuntimeError):
    """An FMU call failed during a trial."""


def time_grid(horizon, step):
    """Node grid ``t_i = i*h``, ``i = 0..N`` with ``N = T/h`` (must be an integer)."""
    horizon, step = float(horizon), float(step)
    if not (np.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be positive, got {horizon}")
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"step must be positive, got {step}")
    n = int(round(horizon / step))
    if n < 2 or abs(n * step - horizon) > 1e-9 * horizon:
        raise ValueError(f"horizon {horizon} must be an integer multiple (>= 2) of step {step}")
    return np.arange(n + 1) * step


def input_polynomials(u, h, order=2):
    """Taylor coefficients of the interpolated input on each step.

    On ``[t_i, t_{i+1}]`` the FMU applies ``u_i + du_i (t - t_i) +
    d2u_i (t - t_i)^2 / 2``.

    Parameters
    ----------
    u : ndarray, shape (N+1, m)
        Node samples.
    h : float
        Step size.
    order : {0, 1, 2}
        0: hold (zero-order hold), 1: linear to the next node, 2: the
        quadratic through ``t_i, t_{i+1}, t_{i+2}`` (the last step uses
        ``t_{N-2}, t_{N-1}, t_N``).  Orders 1 and 2 pass through both
        nodes of each step, so the interpolant is continuous.

    Returns
    -------
    du, d2u : ndarray, shape (N+1, m)
        First and second derivatives at the anchor nodes (the last row,
        the final node, repeats the last step's slope; it is not used
        for stepping).
    """
    u = np.asarray(u, dtype=float)
    du = np.zeros_like(u)
    d2u = np.zeros_like(u)
    if order == 0:
        return du, d2u
    if order == 1:
        du[:-1] = np.diff(u, axis=0) / h
        du[-1] = du[-2]
        return du, d2u
    if order != 2:
        raise ValueError(f"interpolation order must be 0, 1 or 2, got {order}")
    if u.shape[0] < 3:
        raise ValueError("quadratic interpolation needs at least 3 nodes")
    # forward stencil on steps 0..N-2
    du[:-2] = (-3.0 * u[:-2] + 4.0 * u[1:-1] - u[2:]) / (2.0 * h)
    d2u[:-2] = (u[:-2] - 2.0 * u[1:-1] + u[2:]) / h**2
    # last step: the quadratic through the last three nodes, anchored at t_{N-1}
    du[-2] = (u[-1] - u[-3]) / (2.0 * h)
    d2u[-2] = (u[-3] - 2.0 * u[-2] + u[-1]) / h**2
    du[-1] = (u[-3] - 4.0 * u[-2] + 3.0 * u[-1]) / (2.0 * h)
    d2u[-1] = d2u[-2]
    return du, d2u


def check_sampled_loop(sys, gain, step, horizon=0.0, actuation=None):
    """Refuse a sampled current-cycle loop that is unstable at its step.

    The loop ``u(t_i) = lambda(t_i) K (x_ref - x)(t_i)``, held over each
    step, is checked on the zero-order-hold discretisation of the linear
    model ``sys`` (python-control ``c2d``), for the smallest and largest
    weight ``lambda`` met on ``[0, horizon]``.

    Parameters
    ----------
    sys : control.StateSpace
        Linear model, states ``[theta1, theta2, omega1, omega2]``.
    gain : Gain
        The feedback operator (2x4 ``K`` on ``[e1..e4]``).
    step : float
        Communication step size.
    horizon : float
        Trial length (for the exponential gain's largest weight).
    actuation : sequence of int, optional
        Torque channels that are inputs of ``sys`` (default: all of
        ``[tau_pivot, tau_motor]`` when it has two inputs, else
        ``[tau_motor]``).

    Returns
    -------
    float
        Largest discrete closed-loop eigenvalue modulus.

    Raises
    ------
    ValueError
        If a closed-loop eigenvalue lies outside the unit circle; the
        message gives the continuous closed-loop poles and the largest
        stable step.
    """
    import control

    if actuation is None:
        actuation = [0, 1] if sys.ninputs == 2 else [1]
    K = gain.K[list(actuation), :]
    unused = np.delete(gain.K, list(actuation), axis=0)
    if np.any(unused):
        raise ValueError("feedback gain acts on a torque channel that is not actuated")
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    dsys = control.c2d(control.ss(A, B, np.eye(A.shape[0]), 0), step, method="zoh")
    Ad, Bd = np.asarray(dsys.A), np.asarray(dsys.B)
    weights = sorted({1.0, float(gain.weight(horizon))})
    worst = 0.0
    for w in weights:
        rho = float(np.max(np.abs(np.linalg.eigvals(Ad - w * Bd @ K))))
        worst = max(worst, rho)
        poles = np.linalg.eigvals(A - w * B @ K)
        if rho > _allowed_growth(poles, step):
            fastest = float(np.max(np.abs(poles)))
            h_max = _largest_stable_step(A, B, w * K, poles, step)
            raise ValueError(
                f"sampled feedback is unstable at step h={step:g} s: the discretised loop "
                f"has an eigenvalue of modulus {rho:.4g} > 1 (gain weight {w:.4g}); "
                f"the continuous loop's fastest pole is {fastest:.4g} rad/s, so sampling "
                f"needs h below about {h_max:.2g} s. Put this feedback inside the "
                f"ClosedLoop FMU (placement='fmu') or lower the gains")
    return worst


def _allowed_growth(poles, h):
    """Largest admissible discrete eigenvalue modulus: what the continuous loop has.

    A continuous loop that is itself slowly unstable (e.g. D-type feedback
    leaves gravity's pole near +0.005 rad/s) is not blamed on the sampling.
    """
    return max(1.0, float(np.exp(h * np.max(np.real(poles))))) * (1 + 1e-9)


def _largest_stable_step(A, B, K, poles, h_hi):
    """Bisect (in log h) the largest zero-order-hold step keeping the loop stable."""
    from scipy.linalg import expm

    n, m = A.shape[0], B.shape[1]

    def stable(h):
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = A, B
        E = expm(M * h)
        rho = np.max(np.abs(np.linalg.eigvals(E[:n, :n] - E[:n, n:] @ K)))
        return rho <= _allowed_growth(poles, h)

    from .convergence import largest_step

    return largest_step(stable, h_hi, rtol=0.01, h_min=1e-15)


#: ClosedLoop FMU gain parameters: name -> (torque row, error column) of the 2x4 K
#: (Kp_jk: torque j per rad of joint k's angle error, Kd_jk: per rad/s of its speed error)
CLOSED_LOOP_GAINS = {"Kp1": (0, 0), "Kp12": (0, 1), "Kd1": (0, 2), "Kd12": (0, 3),
                     "Kp21": (1, 0), "Kp2": (1, 1), "Kd21": (1, 2), "Kd2": (1, 3)}
CROSS_GAINS = ("Kp12", "Kd12", "Kp21", "Kd21")


def closed_loop_parameters(gain, variables=None):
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
            raise ValueError("this ClosedLoop FMU has no cross-coupling gains (Kp12, Kd12, "
                             "Kp21, Kd21) for the feedback's off-diagonal terms; rebuild it "
                             "('ilc build-fmu') or use placement='master'")
        names = [n for n in names if n not in CROSS_GAINS]
    params = {n: float(gain.K[CLOSED_LOOP_GAINS[n]]) for n in names}
    params["gain_rate"] = float(gain.rate)
    return params


class _FMU:
    """One co-simulation instance of an FMU, with fast low-level calls."""

    def __init__(self, path, instance_name="ilc"):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = str(path)
        self.md = read_model_description(self.path)
        if self.md.coSimulation is None:
            raise ValueError(f"{self.path} has no co-simulation interface")
        self.unzipdir = extract(self.path)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self.fmu.instantiate()
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.can_interpolate = bool(getattr(self.md.coSimulation, "canInterpolateInputs", False))
        # The stepping loops call four FMI functions through fresh ctypes
        # function objects of the already loaded library, without argtypes:
        # every argument is passed as a prebuilt ctypes object, which skips
        # ctypes' per-call argument conversion (about 3x cheaper per call).
        dll = self.fmu.dll
        lib = ctypes.CDLL(dll._name, handle=dll._handle)
        self.c = ctypes.c_void_p(self.fmu.component)
        self.setReal = lib.fmi2SetReal
        self.getReal = lib.fmi2GetReal
        self.setDer = lib.fmi2SetRealInputDerivatives
        self.doStep = lib.fmi2DoStep
        for fn in (self.setReal, self.getReal, self.setDer, self.doStep):
            fn.restype = ctypes.c_int
        self.closed = False

    def vr(self, names):
        missing = [n for n in names if n not in self.variables]
        if missing:
            raise ValueError(f"{self.path} has no variable(s) {', '.join(missing)}")
        return [self.variables[n].valueReference for n in names]

    def close(self):
        if self.closed:
            return
        self.closed = True
        try:
            self.fmu.terminate()
        except Exception:
            pass
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipdir, ignore_errors=True)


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
        Node grid (``time_grid``).
    x0 : array_like, shape (4,)
        Initial state ``[theta1, theta2, omega1, omega2]``, the same every trial.
    parameters : dict, optional
        FMU parameter values (plant parameters; others are refused).
    feedback : Gain, optional
        Current-cycle operator applied during each trial.
    placement : {"fmu", "master"}
        Where ``feedback`` runs (see module docstring).
    actuated : sequence of bool, shape (2,)
        Actuated torque channels ``[tau_pivot, tau_motor]``; the
        feedforward of an unactuated channel is ignored (set to zero).
    tolerance : float
        Relative tolerance passed to ``fmi2SetupExperiment``.
    interpolation : {0, 1, 2}
        Order of the input polynomial sent per step (see
        :func:`input_polynomials`); capped at 0 when the FMU cannot
        interpolate inputs.
    reset : {"reset", "state"}
        Between trials: ``fmi2Reset`` and re-initialise, or restore the FMU
        state saved after the first initialisation.
    """

    def __init__(self, fmu_path, t, x0, parameters=None, feedback=None, placement="fmu",
                 actuated=(True, True), tolerance=1e-8, interpolation=2, reset="reset"):
        self.t = np.asarray(t, dtype=float)
        self.h = float(self.t[1] - self.t[0])
        self.n = self.t.size - 1
        self.x0 = np.asarray(x0, dtype=float).reshape(-1)
        if self.x0.shape != (N_OUTPUTS,) or not np.all(np.isfinite(self.x0)):
            raise ValueError(f"x0 must be 4 finite values [theta1, theta2, omega1, omega2], "
                             f"got {x0!r}")
        if placement not in ("fmu", "master"):
            raise ValueError(f"placement must be 'fmu' or 'master', got {placement!r}")
        if reset not in ("reset", "state"):
            raise ValueError(f"reset must be 'reset' or 'state', got {reset!r}")
        tolerance = float(tolerance)
        if not (0 < tolerance <= 1e-2):  # the FMUs' fmi2SetupExperiment range
            raise ValueError(f"tolerance must be in (0, 1e-2], got {tolerance}")
        self.tolerance = tolerance
        self.actuated = np.asarray(actuated, dtype=bool)
        if self.actuated.shape != (N_INPUTS,) or not self.actuated.any():
            raise ValueError("actuated must be two booleans [tau_pivot, tau_motor], one true")
        self.feedback = feedback
        self.placement = placement
        self.in_fmu = feedback is not None and placement == "fmu"
        self.in_master = feedback is not None and placement == "master"
        self.reset_mode = reset
        self.parameters = dict(parameters or {})
        if feedback is not None and np.any(feedback.K[~self.actuated]):
            raise ValueError("feedback gain acts on a torque channel that is not actuated")

        self.fmu = _FMU(fmu_path)
        try:
            self._setup(interpolation)
        except Exception:
            self.fmu.close()
            raise
        self.trials_run = 0
        self.step_time = 0.0   # wall time spent in the stepping loops
        self._state = None

    # ------------------------------------------------------------------ setup
    def _setup(self, interpolation):
        f = self.fmu
        if interpolation not in (0, 1, 2):
            raise ValueError(f"interpolation must be 0, 1 or 2, got {interpolation}")
        self.interpolation = interpolation if f.can_interpolate else 0
        out_names = list(OUTPUT_NAMES)
        if self.in_fmu:
            in_names = ["u_ff_pivot", "u_ff_motor", "theta1_ref", "theta2_ref",
                        "omega1_ref", "omega2_ref"]
            out_names += ["tau_pivot", "tau_motor"]
        else:
            in_names = ["tau_pivot", "tau_motor"]
        self.in_names, self.out_names = in_names, out_names
        known = set(PLANT_PARAMETERS) | set(START_NAMES) | {"rel_tolerance"}
        bad = sorted(set(self.parameters) - known)
        if bad:
            raise ValueError(f"unknown FMU parameter(s): {', '.join(bad)}")
        params = dict(self.parameters)
        params.update(zip(START_NAMES, self.x0))
        if self.in_fmu:
            params.update(closed_loop_parameters(self.feedback, f.variables))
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
                             f"(FMU {self.fmu.path})")

    def _initialise(self):
        fmu = self.fmu.fmu
        if self.reset_mode == "state" and self._state is not None:
            fmu.setFMUstate(self._state)
            return
        if self.trials_run > 0:
            fmu.reset()
        fmu.setupExperiment(tolerance=self.tolerance, startTime=0.0, stopTime=self._tl[-1])
        self._status(self.fmu.setReal(self.fmu.c, self._param_vr,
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
        u_ff = np.where(self.actuated, np.asarray(u_ff, dtype=float), 0.0)
        if u_ff.shape != (rows, N_INPUTS):
            raise ValueError(f"u_ff must have shape ({rows}, 2), got {u_ff.shape}")
        y_ref = np.asarray(y_ref, dtype=float)
        if y_ref.shape != (rows, N_OUTPUTS):
            raise ValueError(f"y_ref must have shape ({rows}, 4), got {y_ref.shape}")
        d = np.zeros((rows, N_INPUTS)) if disturbance is None else np.asarray(disturbance, float)
        if d.shape != (rows, N_INPUTS):
            raise ValueError(f"disturbance must have shape ({rows}, 2), got {d.shape}")
        if not (np.all(np.isfinite(u_ff)) and np.all(np.isfinite(y_ref))):
            raise ValueError("u_ff and y_ref must be finite")
        trial = self.trials_run + 1 if trial is None else trial

        n_in = self._n_in
        if self.in_fmu:
            signal = np.hstack([u_ff + d, y_ref])
        else:
            signal = u_ff + d
        self.values[:] = signal
        du, d2u = input_polynomials(signal, self.h, max(self.interpolation, 0) or 0)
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
        f, c, h, one = self.fmu, self.fmu.c, self._c_h, self._c_true
        setReal, setDer, getReal, doStep = f.setReal, f.setDer, f.getReal, f.doStep
        vri, vrd, vro, order = self._vr_in, self._vr_der, self._vr_out, self._order
        ni, nd, no = self._c_ni, self._c_nd, self._c_no
        V, D, O, tl = self._V, self._D, self._O, self._c_t
        s = setReal(c, vri, ni, V[0])
        if self._n_der:
            s |= setDer(c, vrd, nd, order, D[0])
        s |= getReal(c, vro, no, O[0])
        self._status(s, "setting the inputs at t=0")
        if self._n_der:
            for i in range(self.n):
                s = doStep(c, tl[i], h, one)
                if s:
                    self._status(s, "fmi2DoStep", i)
                j = i + 1
                s = setReal(c, vri, ni, V[j]) | setDer(c, vrd, nd, order, D[j]) \
                    | getReal(c, vro, no, O[j])
                if s > 1:
                    self._status(s, "exchanging inputs/outputs", j)
        else:
            for i in range(self.n):
                s = doStep(c, tl[i], h, one)
                if s:
                    self._status(s, "fmi2DoStep", i)
                j = i + 1
                s = setReal(c, vri, ni, V[j]) | getReal(c, vro, no, O[j])
                if s > 1:
                    self._status(s, "exchanging inputs/outputs", j)

    def _loop_master(self, y_ref, base):
        """Feedback sampled in the master and held over each step."""
        f, c, h, one = self.fmu, self.fmu.c, self._c_h, self._c_true
        setReal, setDer, getReal, doStep = f.setReal, f.setDer, f.getReal, f.doStep
        vri, vrd, vro, order = self._vr_in, self._vr_der, self._vr_out, self._order
        ni, nd, no = self._c_ni, self._c_nd, self._c_no
        has_der = bool(self._n_der)
        V, D, O, tl = self._V, self._D, self._O, self._c_t
        K = self.feedback.K
        w = self.feedback.weight(self.t).tolist()
        ref = y_ref.tolist()
        b0, b1 = base[:, 0].tolist(), base[:, 1].tolist()
        # only the non-zero gain entries, as (row, column, value)
        terms0 = [(j, float(K[0, j])) for j in range(4) if K[0, j]]
        terms1 = [(j, float(K[1, j])) for j in range(4) if K[1, j]]
        s = getReal(c, vro, no, O[0])
        self._status(s, "reading the outputs at t=0")
        for i in range(self.n + 1):
            y, r, v = O[i], ref[i], V[i]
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
            s |= getReal(c, vro, no, O[i + 1])
            if s > 1:
                self._status(s, "fmi2DoStep", i)
        return self.values.copy()

    def close(self):
        """Free the FMU instance and its extracted files."""
        if self._state is not None:
            try:
                self.fmu.fmu.freeFMUstate(self._state)
            except Exception:
                pass
            self._state = None
        self.fmu.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class DivergenceGuard:
    """Stops a run whose trials diverge.

    Parameters
    ----------
    torque_limit : float
        Largest admissible applied torque magnitude (N m).
    growth : float
        Stop when a trial's largest error exceeds ``growth`` times the
        smallest largest-error of the earlier trials ...
    floor : float
        ... and is above ``floor`` (errors at round-off level may wobble).
    channels : tuple of int
        Error channels watched for growth (e.g. ``(0, 2)``: the pendulum
        only, when the wheel is free).
    """

    torque_limit: float = 1e3
    growth: float = 10.0
    floor: float = 1e-6
    channels: tuple = (0, 1, 2, 3)

    def __post_init__(self):
        for name in ("torque_limit", "growth"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        if not (self.floor >= 0):
            raise ValueError(f"floor must be non-negative, got {self.floor}")

    def check(self, record, previous_max_errors):
        """A message when ``record`` shows divergence, else None."""
        k = record.trial
        finite = np.isfinite(record.y).all(axis=1) & np.isfinite(record.tau).all(axis=1)
        if not finite.all():
            i = int(np.argmin(finite))
            return f"trial {k}: NaN/Inf in the outputs or torques from t={record.t[i]:.4g} s"
        big = np.abs(record.tau) > self.torque_limit
        if big.any():
            i, j = np.argwhere(big)[0]
            return (f"trial {k}: applied torque {record.tau[i, j]:.4g} N m on channel "
                    f"{('tau_pivot', 'tau_motor')[j]} at t={record.t[i]:.4g} s exceeds the "
                    f"limit {self.torque_limit:g} N m")
        err = self.max_error(record)
        if len(previous_max_errors):
            best = float(np.min(previous_max_errors))
            if err > self.growth * best and err > self.floor:
                return (f"trial {k}: the error is growing over trials (max |error| {err:.3g}, "
                        f"more than {self.growth:g}x the best earlier trial's {best:.3g})")
        return None

    def max_error(self, record):
        """Largest |error| of a trial over the watched channels."""
        return float(np.max(np.abs(record.error[:, list(self.channels)])))


@dataclass
class RunResult:
    """Outcome of :func:`run_ilc`.

    Attributes
    ----------
    records : list of TrialRecord
        Every completed trial, in order.
    stopped : str or None
        Why the run stopped early (divergence or FMU failure), else None.
    u_next : ndarray or None
        The feedforward the law proposes after the last trial.
    wall_time : float
        Wall time of the whole run (s).
    step_time : float
        Wall time spent inside the stepping loops (s).
    """

    records: list = field(default_factory=list)
    stopped: str = None
    u_next: np.ndarray = None
    wall_time: float = 0.0
    step_time: float = 0.0

    @property
    def completed(self):
        """Number of completed trials."""
        return len(self.records)


def run_ilc(runner, law, y_ref, n_trials, u0=None, disturbance=None, guard=None,
            progress=None):
    """Iterate trials: run, check, update the feedforward.

    Parameters
    ----------
    runner : TrialRunner
    law : LearningLaw
        Its ``feedback`` must be the one the runner applies.
    y_ref : ndarray, shape (N+1, 4)
    n_trials : int
    u0 : ndarray, shape (N+1, 2), optional
        Feedforward of the first trial (zeros by default).
    disturbance : ndarray (N+1, 2) or callable(trial) -> ndarray, optional
        Disturbance torque; a callable gives a (possibly different) one
        per trial.
    guard : DivergenceGuard, optional
    progress : callable(record), optional
        Called after each completed trial.

    Returns
    -------
    RunResult
    """
    if int(n_trials) != n_trials or n_trials < 1:
        raise ValueError(f"trials must be a positive integer, got {n_trials}")
    if law.feedback is not runner.feedback and not _same_gain(law.feedback, runner.feedback):
        raise ValueError("the runner does not apply the law's current-cycle feedback")
    guard = guard or DivergenceGuard()
    rows = runner.n + 1
    u = np.zeros((rows, N_INPUTS)) if u0 is None else np.asarray(u0, dtype=float)
    law.reset()
    result = RunResult()
    t_start = time.perf_counter()
    step0 = runner.step_time
    max_errors = []
    for k in range(1, int(n_trials) + 1):
        d = disturbance(k) if callable(disturbance) else disturbance
        try:
            rec = runner.run_trial(u, y_ref, d, trial=k)
        except TrialError as exc:
            result.stopped = f"trial {k}: {exc}"
            break
        msg = guard.check(rec, max_errors)
        if msg is not None and not np.isfinite(rec.y).all():
            result.stopped = msg   # an unusable trial is not kept
            break
        result.records.append(rec)
        max_errors.append(guard.max_error(rec))
        if progress is not None:
            progress(rec)
        if msg is not None:
            result.stopped = msg
            break
        u = np.where(runner.actuated, law.update(rec), 0.0)
        result.u_next = u
    result.wall_time = time.perf_counter() - t_start
    result.step_time = runner.step_time - step0
    return result


def _same_gain(a, b):
    if a is None or b is None:
        return a is None and b is None
    return np.array_equal(a.K, b.K) and a.rate == b.rate
