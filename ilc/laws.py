"""Learning laws: trial records, learning operators and update rules.

A *trial* samples every signal on the node grid ``t_i = i*h``,
``i = 0..N``.  Torque channels are ordered ``[tau_pivot, tau_motor]``,
outputs ``[theta1, theta2, omega1, omega2]``.  The tracking error
``e = y_ref - y`` therefore holds the position errors (Error 1, 2 of
eq. 18) in columns 0, 1 and the velocity errors (Error 3, 4 of eq. 19,
the derivative of the position error) in columns 2, 3.

The pieces
----------
:class:`Gain`
    A learning (or feedback) operator ``L e = lambda(t) * K e`` with a
    2x4 gain ``K`` acting on ``[e1, e2, e3, e4]`` and the exponential
    variable gain ``lambda(t) = exp(n t)`` of eq. 10 (``n = 0``: constant).
    :func:`P`, :func:`D` and :func:`PD` build the usual cases from
    per-channel gain matrices.
:class:`QFilter`
    Zero-phase low-pass filter (forward-backward Butterworth) for robust
    ILC, ``u_{k+1} = Q(u_k + L e_k)``.
:class:`LearningLaw` and its subclasses
    ``update(record)`` returns the next trial's feedforward.  A law may
    carry a current-cycle operator (``law.feedback``) that the trial runner
    applies *during* the trial, either continuously inside the ClosedLoop
    FMU or sampled in the master; ``record.u_fb`` is what it applied.

=======================  =============================================
law                      next feedforward ``u_{k+1}``
=======================  =============================================
:class:`PreviousCycle`   ``Q(u_k + L e_k(t + s h))``  (eq. 3, 6)
:class:`CurrentCycle`    ``Q(u_k + u_fb,k)``, ``u_fb = L e_k(t)``
                         applied in trial k (eq. 5, 8, 9, 10)
:class:`Combined`        ``Q(u_k + u_fb,k + L_pc e_k(t + s h))``
:class:`PaperSteps`      the paper's Step 1-3 algorithm as written
=======================  =============================================

With the current-cycle term inside the FMU, ``u_k + u_fb,k`` is exactly
the applied torque the FMU reports (minus any disturbance torque), so the
stored input of eq. 8 is ``u_{k+1}(t) = tau_applied,k(t)``.
"""

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TrialRecord", "Gain", "P", "D", "PD", "QFilter", "LearningLaw",
           "PreviousCycle", "CurrentCycle", "Combined", "PaperSteps",
           "N_INPUTS", "N_OUTPUTS", "INPUT_NAMES", "OUTPUT_NAMES"]

INPUT_NAMES = ("tau_pivot", "tau_motor")
OUTPUT_NAMES = ("theta1", "theta2", "omega1", "omega2")
N_INPUTS = len(INPUT_NAMES)
N_OUTPUTS = len(OUTPUT_NAMES)


def _as_trace(name, value, n_rows, n_cols):
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n_rows, n_cols):
        raise ValueError(f"{name} must have shape ({n_rows}, {n_cols}), got {arr.shape}")
    return arr


@dataclass
class TrialRecord:
    """Node-sampled traces of one trial.

    Parameters
    ----------
    t : ndarray, shape (N+1,)
        Time grid ``t_i = i*h``.
    u_ff : ndarray, shape (N+1, 2)
        Feedforward used in this trial (``[tau_pivot, tau_motor]``).
    tau : ndarray, shape (N+1, 2)
        Torques applied to the plant (feedforward + feedback + disturbance).
    y : ndarray, shape (N+1, 4)
        Outputs ``[theta1, theta2, omega1, omega2]``.
    y_ref : ndarray, shape (N+1, 4)
        Reference for ``y``.
    disturbance : ndarray, shape (N+1, 2), optional
        Disturbance torque included in ``tau`` (zeros by default).
    trial : int
        Trial index, counted from 1.
    error : ndarray, shape (N+1, 4)
        ``y_ref - y`` (computed).
    """

    t: np.ndarray
    u_ff: np.ndarray
    tau: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    disturbance: np.ndarray = None
    trial: int = 1
    error: np.ndarray = field(init=False)

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float)
        if self.t.ndim != 1 or self.t.size < 2:
            raise ValueError("t must be a 1-D time grid with at least two nodes")
        n = self.t.size
        self.u_ff = _as_trace("u_ff", self.u_ff, n, N_INPUTS)
        self.tau = _as_trace("tau", self.tau, n, N_INPUTS)
        self.y = _as_trace("y", self.y, n, N_OUTPUTS)
        self.y_ref = _as_trace("y_ref", self.y_ref, n, N_OUTPUTS)
        if self.disturbance is None:
            self.disturbance = np.zeros((n, N_INPUTS))
        else:
            self.disturbance = _as_trace("disturbance", self.disturbance, n, N_INPUTS)
        self.error = self.y_ref - self.y

    @property
    def h(self):
        """Communication step size."""
        return float(self.t[1] - self.t[0])

    @property
    def n_steps(self):
        """Number of communication steps N."""
        return self.t.size - 1

    @property
    def u_fb(self):
        """Current-cycle feedback torque applied in this trial, ``tau - u_ff - d``."""
        return self.tau - self.u_ff - self.disturbance


def _gain_matrix(name, value):
    """A 2x2 per-channel gain from a scalar, a length-2 diagonal or a 2x2 matrix."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = arr * np.eye(N_INPUTS)
    elif arr.shape == (N_INPUTS,):
        arr = np.diag(arr)
    elif arr.shape != (N_INPUTS, N_INPUTS):
        raise ValueError(f"{name} must be a scalar, a length-2 diagonal or a 2x2 matrix, "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


class Gain:
    """Learning or feedback operator ``(L e)(t) = exp(n t) * K e(t)``.

    Parameters
    ----------
    K : array_like, shape (2, 4)
        Gain from the errors ``[e1, e2, e3, e4]`` (positions, velocities)
        to the torques ``[tau_pivot, tau_motor]``.
    rate : float, optional
        Exponent ``n`` of the variable gain ``lambda(t) = exp(n t)``
        (eq. 10); 0 gives a constant gain.
    """

    def __init__(self, K, rate=0.0):
        K = np.asarray(K, dtype=float)
        if K.shape != (N_INPUTS, N_OUTPUTS):
            raise ValueError(f"K must have shape (2, 4), got {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ValueError("K must be finite")
        rate = float(rate)
        if not np.isfinite(rate):
            raise ValueError("rate must be finite")
        self.K = K
        self.rate = rate

    @property
    def Kp(self):
        """Gain on the position errors (2x2)."""
        return self.K[:, :2]

    @property
    def Kd(self):
        """Gain on the velocity errors (2x2)."""
        return self.K[:, 2:]

    def is_diagonal(self):
        """True when each torque acts on its own joint's errors only."""
        off = ~np.eye(N_INPUTS, dtype=bool)
        return not (np.any(self.Kp[off]) or np.any(self.Kd[off]))

    def weight(self, t):
        """The variable gain ``lambda(t) = exp(n t)``."""
        return np.exp(self.rate * np.asarray(t, dtype=float))

    def __call__(self, t, e):
        """Apply the operator to error samples ``e`` (shape (..., 4)) at times ``t``."""
        e = np.asarray(e, dtype=float)
        return self.weight(t)[..., None] * (e @ self.K.T)

    def __repr__(self):
        return f"Gain(K={self.K.tolist()}, rate={self.rate})"


def P(Kp, rate=0.0):
    """P-type operator: ``exp(n t) Kp (theta_ref - theta)``."""
    return PD(Kp, 0.0, rate)


def D(Kd, rate=0.0):
    """D-type operator: ``exp(n t) Kd (omega_ref - omega)`` (eq. 8, 10)."""
    return PD(0.0, Kd, rate)


def PD(Kp, Kd, rate=0.0):
    """PD-type operator ``exp(n t) (Kp e + Kd de/dt)`` (eq. 9).

    ``Kp`` and ``Kd`` are scalars, length-2 diagonals or 2x2 matrices
    mapping joint errors to ``[tau_pivot, tau_motor]``.
    """
    return Gain(np.hstack([_gain_matrix("Kp", Kp), _gain_matrix("Kd", Kd)]), rate)


class QFilter:
    """Zero-phase low-pass Q-filter (Butterworth, applied forward and backward).

    Parameters
    ----------
    cutoff : float
        Cut-off frequency in rad/s (of each pass).
    order : int, optional
        Butterworth order of each pass.
    """

    def __init__(self, cutoff, order=2):
        cutoff = float(cutoff)
        if not (np.isfinite(cutoff) and cutoff > 0):
            raise ValueError(f"Q-filter cutoff must be a positive frequency, got {cutoff}")
        if int(order) != order or order < 1:
            raise ValueError(f"Q-filter order must be a positive integer, got {order}")
        self.cutoff = cutoff
        self.order = int(order)

    def __call__(self, t, u):
        from scipy.signal import butter, sosfiltfilt

        h = float(t[1] - t[0])
        nyquist = np.pi / h
        if self.cutoff >= nyquist:
            raise ValueError(f"Q-filter cutoff {self.cutoff} rad/s is above the Nyquist "
                             f"frequency {nyquist:.4g} rad/s of the step h={h}")
        sos = butter(self.order, self.cutoff / nyquist, output="sos")
        return sosfiltfilt(sos, u, axis=0)

    def __repr__(self):
        return f"QFilter(cutoff={self.cutoff}, order={self.order})"


def shifted(e, shift):
    """``e(t + shift*h)`` on the grid, holding the last sample at the end."""
    if shift == 0:
        return e
    out = np.empty_like(e)
    out[:-shift] = e[shift:]
    out[-shift:] = e[-1]
    return out


class LearningLaw:
    """Base class of the learning laws.

    Attributes
    ----------
    feedback : Gain or None
        Current-cycle operator the trial runner applies during each trial
        (``tau = u_ff + feedback(t, e)``), or None for a pure feedforward
        trial.  Where it runs (inside the ClosedLoop FMU or sampled in the
        master) is chosen by the experiment.
    learns_feedback : bool
        Whether the applied feedback is stored into the next feedforward.
    q_filter : QFilter or None
        Robustness filter applied to the updated feedforward.
    """

    feedback = None
    learns_feedback = False
    q_filter = None
    name = "law"

    def reset(self):
        """Forget any memory kept between trials (before a new run)."""

    def update(self, record):
        """Next trial's feedforward, shape (N+1, 2), from a :class:`TrialRecord`."""
        raise NotImplementedError

    def _finish(self, record, u):
        if self.q_filter is not None:
            u = self.q_filter(record.t, u)
        return u

    def describe(self):
        """Short human-readable description."""
        return self.name


def _check_shift(shift):
    if int(shift) != shift or shift < 0:
        raise ValueError(f"shift must be a non-negative integer number of steps, got {shift}")
    return int(shift)


def _check_gain(name, value, allow_none=False):
    if value is None and allow_none:
        return None
    if not isinstance(value, Gain):
        raise ValueError(f"{name} must be a Gain (use P, D or PD), got {type(value).__name__}")
    return value


class PreviousCycle(LearningLaw):
    """Previous-cycle (open-loop) ILC, ``u_{k+1}(t) = Q(u_k(t) + L e_k(t + s h))``.

    Parameters
    ----------
    learning : Gain
        Learning operator ``L``.
    shift : int, optional
        Time shift ``s`` in steps (eq. 6 uses ``e_k(t+1)``: one step).
    q_filter : QFilter, optional
    stabilizer : Gain, optional
        Feedback applied during the trials to stabilise the (unstable)
        plant but *not* learnt into the feedforward.
    """

    name = "previous-cycle"

    def __init__(self, learning, shift=1, q_filter=None, stabilizer=None):
        self.learning = _check_gain("learning", learning)
        self.shift = _check_shift(shift)
        self.q_filter = q_filter
        self.feedback = _check_gain("stabilizer", stabilizer, allow_none=True)

    def update(self, record):
        correction = self.learning(record.t, shifted(record.error, self.shift))
        return self._finish(record, record.u_ff + correction)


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

    name = "current-cycle"
    learns_feedback = True

    def __init__(self, feedback, q_filter=None):
        self.feedback = _check_gain("feedback", feedback)
        self.q_filter = q_filter

    def update(self, record):
        return self._finish(record, record.u_ff + record.u_fb)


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

    name = "combined"
    learns_feedback = True

    def __init__(self, learning, feedback, shift=1, q_filter=None):
        self.learning = _check_gain("learning", learning)
        self.feedback = _check_gain("feedback", feedback)
        self.shift = _check_shift(shift)
        self.q_filter = q_filter

    def update(self, record):
        correction = self.learning(record.t, shifted(record.error, self.shift))
        return self._finish(record, record.u_ff + record.u_fb + correction)


class PaperSteps(LearningLaw):
    """The paper's Step 1-3 algorithm, as it is written.

    With ``e[k] = r - y[k]`` the position error measured in trial k::

        u[k] = u[k-1] + Kp e[k] + Kd (e[k] - e[k-1])

    The "derivative" term is a difference between *iterations*, not a
    time derivative; before the first trial ``e[0] = 0``.  ``u[k-1]`` is
    the stored feedforward of the trial just run.

    Parameters
    ----------
    Kp, Kd : scalar, length-2 diagonal or 2x2 matrix
        Gains from the position errors ``[e1, e2]`` to the torques.
    stabilizer : Gain, optional
        Feedback applied during trials but not learnt.
    """

    name = "paper Step 1-3"

    def __init__(self, Kp, Kd, stabilizer=None):
        self.Kp = _gain_matrix("Kp", Kp)
        self.Kd = _gain_matrix("Kd", Kd)
        self.feedback = _check_gain("stabilizer", stabilizer, allow_none=True)
        self._e_prev = None

    def reset(self):
        self._e_prev = None

    def update(self, record):
        e = record.error[:, :2]
        e_prev = np.zeros_like(e) if self._e_prev is None else self._e_prev
        if e_prev.shape != e.shape:
            raise ValueError("trial grid changed between iterations")
        u = record.u_ff + e @ self.Kp.T + (e - e_prev) @ self.Kd.T
        self._e_prev = e.copy()
        return u
