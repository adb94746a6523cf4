"""Learning and feedback operators: gains ``exp(n t) K e`` and the Q-filter.

Torque channels are ordered ``[tau_pivot, tau_motor]``, errors
``e = x_ref - x`` as ``[e1, e2, e3, e4]`` (positions, then velocities).
:func:`gain_matrix` is the one parser of per-channel gains (a number, a
``[pivot, motor]`` pair or a 2x2 matrix), used by the operators and the
experiment configuration alike.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ConfigurationError
from ..plant.vocabulary import N_INPUTS, N_STATES

__all__ = ["gain_matrix", "Gain", "P", "D", "PD", "QFilter", "shifted"]


def gain_matrix(name: str, value: ArrayLike) -> np.ndarray:
    """A 2x2 per-channel gain from a number, a ``[pivot, motor]`` pair or a 2x2 matrix.

    Parameters
    ----------
    name : str
        Name of the gain in error messages (e.g. ``"law.Kd"``).
    value : float, sequence of 2 floats or array_like, shape (2, 2)
        A number (the same gain on both channels), the ``[pivot, motor]``
        diagonal, or the full matrix from the joint errors to
        ``[tau_pivot, tau_motor]``.

    Returns
    -------
    ndarray, shape (2, 2)

    Raises
    ------
    ConfigurationError
        Naming ``name`` when the value has another shape or is not finite.
    """
    what = f"{name} must be a number, a [pivot, motor] pair or a 2x2 matrix"
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{what}, got {value!r}") from None
    if arr.ndim == 0:
        arr = arr * np.eye(N_INPUTS)
    elif arr.shape == (N_INPUTS,):
        arr = np.diag(arr)
    elif arr.shape != (N_INPUTS, N_INPUTS):
        raise ConfigurationError(f"{what}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name} must be finite, got {value!r}")
    return arr


class Gain:
    """Learning or feedback operator ``(L e)(t) = exp(n t) * K e(t)``.

    As the sampled controller of the master (``placement="master"``,
    :class:`ilc.master.runner.SampledFeedback`) it may also feed back its own
    previous output: at each controller sample ``t_i``

        c_i = exp(n t_i) K (r_i - y_meas_i) - K_prev c_{i-1},

    ``c_{i-1}`` the output it computed at the previous sample (zero before
    the first; with a one-sample delay, the one being applied while ``c_i``
    is computed).  ``dlqr`` on a delayed model gives such a gain on the
    delay state (:func:`ilc.laws.hardware.delayed_dlqr`).  The weight
    ``exp(n t)`` multiplies the error term only.  :meth:`__call__` is the
    error term; the ``K_prev`` term is the controller's state, applied by
    the trial runner.

    Parameters
    ----------
    K : array_like, shape (2, 4)
        Gain from the errors ``[e1, e2, e3, e4]`` (positions, velocities)
        to the torques ``[tau_pivot, tau_motor]``.
    rate : float, optional
        Exponent ``n`` of the variable gain ``lambda(t) = exp(n t)``
        (eq. 10); 0 gives a constant gain.
    K_prev : array_like, shape (2, 2), optional
        Gain from the controller's previous output ``[c_pivot, c_motor]``
        to its new output (default zeros: none).

    Attributes
    ----------
    K : ndarray, shape (2, 4)
    rate : float
    K_prev : ndarray, shape (2, 2)
    """

    def __init__(self, K, rate: float = 0.0, K_prev=None):
        K = np.asarray(K, dtype=float)
        if K.shape != (N_INPUTS, N_STATES):
            raise ConfigurationError(f"K must have shape (2, 4), got {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ConfigurationError("K must be finite")
        rate = float(rate)
        if not np.isfinite(rate):
            raise ConfigurationError("rate must be finite")
        if K_prev is None:
            K_prev = np.zeros((N_INPUTS, N_INPUTS))
        try:
            K_prev = np.array(K_prev, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f"K_prev must be a 2x2 array of numbers, got "
                                     f"{K_prev!r}") from None
        if K_prev.shape != (N_INPUTS, N_INPUTS):
            raise ConfigurationError(f"K_prev must have shape (2, 2), got {K_prev.shape}")
        if not np.all(np.isfinite(K_prev)):
            raise ConfigurationError("K_prev must be finite")
        self.K = K
        self.rate = rate
        self.K_prev = K_prev

    def __setstate__(self, state):
        # a Gain pickled before K_prev existed unpickles with none
        state.setdefault("K_prev", np.zeros((N_INPUTS, N_INPUTS)))
        self.__dict__.update(state)

    @property
    def Kp(self) -> np.ndarray:
        """Gain on the position errors (2x2)."""
        return self.K[:, :2]

    @property
    def Kd(self) -> np.ndarray:
        """Gain on the velocity errors (2x2)."""
        return self.K[:, 2:]

    @property
    def has_previous_output(self) -> bool:
        """True when the controller feeds back its previous output (``K_prev != 0``)."""
        return bool(np.any(self.K_prev))

    def is_diagonal(self) -> bool:
        """True when each torque acts on its own joint's errors only (``K``; not ``K_prev``)."""
        off = ~np.eye(N_INPUTS, dtype=bool)
        return not (np.any(self.Kp[off]) or np.any(self.Kd[off]))

    def weight(self, t):
        """The variable gain ``lambda(t) = exp(n t)``."""
        return np.exp(self.rate * np.asarray(t, dtype=float))

    def __call__(self, t, e) -> np.ndarray:
        """The error term ``exp(n t) K e`` on samples ``e`` (shape (..., 4)) at times ``t``."""
        e = np.asarray(e, dtype=float)
        return self.weight(t)[..., None] * (e @ self.K.T)

    def __eq__(self, other) -> bool:
        return (isinstance(other, Gain) and np.array_equal(self.K, other.K)
                and self.rate == other.rate and np.array_equal(self.K_prev, other.K_prev))

    __hash__ = None

    def __repr__(self) -> str:
        prev = f", K_prev={self.K_prev.tolist()}" if self.has_previous_output else ""
        return f"Gain(K={self.K.tolist()}, rate={self.rate}{prev})"


def P(Kp: ArrayLike, rate: float = 0.0) -> Gain:
    """P-type operator: ``exp(n t) Kp (theta_ref - theta)``.

    Parameters
    ----------
    Kp : float, sequence of 2 floats or array_like, shape (2, 2)
        Gain on the position errors (see :func:`gain_matrix`).
    rate : float, optional
        Exponent ``n`` of the variable gain ``exp(n t)``; 0 gives a constant gain.

    Returns
    -------
    Gain
    """
    return PD(Kp, 0.0, rate)


def D(Kd: ArrayLike, rate: float = 0.0) -> Gain:
    """D-type operator: ``exp(n t) Kd (omega_ref - omega)`` (eq. 8, 10).

    Parameters
    ----------
    Kd : float, sequence of 2 floats or array_like, shape (2, 2)
        Gain on the velocity errors (see :func:`gain_matrix`).
    rate : float, optional
        Exponent ``n`` of the variable gain ``exp(n t)`` (eq. 10); 0 gives
        a constant gain (eq. 8).

    Returns
    -------
    Gain
    """
    return PD(0.0, Kd, rate)


def PD(Kp: ArrayLike, Kd: ArrayLike, rate: float = 0.0) -> Gain:
    """PD-type operator ``exp(n t) (Kp e + Kd de/dt)`` (eq. 9).

    Each gain is a number, a ``[pivot, motor]`` diagonal or a 2x2 matrix
    mapping joint errors to ``[tau_pivot, tau_motor]`` (:func:`gain_matrix`).

    Parameters
    ----------
    Kp : float, sequence of 2 floats or array_like, shape (2, 2)
        Gain on the position errors ``[e1, e2]``.
    Kd : float, sequence of 2 floats or array_like, shape (2, 2)
        Gain on the velocity errors ``[e3, e4]``.
    rate : float, optional
        Exponent ``n`` of the variable gain ``exp(n t)``; 0 gives a constant gain.

    Returns
    -------
    Gain
    """
    return Gain(np.hstack([gain_matrix("Kp", Kp), gain_matrix("Kd", Kd)]), rate)


class QFilter:
    """Zero-phase low-pass Q-filter (Butterworth, applied forward and backward).

    The trial's edges are extended by odd reflection (``2 u(t_0) - u(t_j)``,
    likewise at ``t_N``) over ``settle`` time constants ``1/cutoff`` before
    filtering, with the filter's steady-state initial conditions: the
    extension continues the signal's value and slope, so the forward and the
    backward pass start settled and a smooth ``u`` keeps its edge values
    (scipy's default pad of a few samples leaves the start transient in
    ``u(t_0)``, where it grows from trial to trial, issue 13).

    Parameters
    ----------
    cutoff : float
        Cut-off frequency in rad/s (of each pass).
    order : int, optional
        Butterworth order of each pass.
    settle : float, optional
        Length of the edge extension in time constants ``1/cutoff``.
    edge : {"odd", "zero"}, optional
        ``odd``: the odd extension above (edge values kept, the lifted
        filter is not symmetric and its 2-norm exceeds 1 a little; the
        endpoint sample itself passes nearly unfiltered, so measurement
        noise learnt there accumulates in ``u(t_0)``: with noisy
        measurements use ``zero``);
        ``zero``: the lifted symmetric filter ``Q = F F^T`` (``F`` the causal
        pass from rest, ``F^T`` the same pass run backwards), positive
        semi-definite with ``||Q||_2 <= 1``, so ``Q`` never increases a
        2-norm; it pulls the edges towards zero over about ``1/cutoff``.
    """

    EDGES = ("odd", "zero")

    def __init__(self, cutoff: float, order: int = 2, settle: float = 12.0,
                 edge: str = "odd"):
        cutoff = float(cutoff)
        if not (np.isfinite(cutoff) and cutoff > 0):
            raise ConfigurationError(f"Q-filter cutoff must be a positive frequency, "
                                     f"got {cutoff}")
        if int(order) != order or order < 1:
            raise ConfigurationError(f"Q-filter order must be a positive integer, got {order}")
        settle = float(settle)
        if not (np.isfinite(settle) and settle >= 0):
            raise ConfigurationError(f"Q-filter settle must be a non-negative number of time "
                                     f"constants, got {settle}")
        self.cutoff = cutoff
        self.order = int(order)
        if edge not in self.EDGES:
            raise ConfigurationError(f"Q-filter edge must be one of {', '.join(self.EDGES)}, "
                                     f"got {edge!r}")
        self.settle = settle
        self.edge = edge

    def sos(self, h: float) -> np.ndarray:
        """Second-order sections of one pass at step ``h``."""
        from scipy.signal import butter

        nyquist = np.pi / h
        if self.cutoff >= nyquist:
            raise ConfigurationError(f"Q-filter cutoff {self.cutoff} rad/s is above the "
                                     f"Nyquist frequency {nyquist:.4g} rad/s of the step h={h}")
        return butter(self.order, self.cutoff / nyquist, output="sos")

    def padlen(self, h: float, rows: int) -> int:
        """Samples of odd extension at each edge for step ``h`` and ``rows`` samples."""
        return int(min(rows - 1, max(3 * (2 * self.order + 1),
                                     np.ceil(self.settle / (self.cutoff * h)))))

    def __call__(self, t, u) -> np.ndarray:
        from scipy.signal import sosfiltfilt

        h = float(t[1] - t[0])
        u = np.asarray(u, dtype=float)
        if self.edge == "zero":
            from scipy.signal import sosfilt

            sos = self.sos(h)
            back = sosfilt(sos, u[::-1], axis=0)[::-1]       # F^T u
            return sosfilt(sos, back, axis=0)                 # F F^T u
        return sosfiltfilt(self.sos(h), u, axis=0, padtype="odd",
                           padlen=self.padlen(h, u.shape[0]))

    def matrix(self, rows: int, h: float) -> np.ndarray:
        """The filter as a dense ``(rows, rows)`` matrix over one channel's samples (lifted Q).

        Parameters
        ----------
        rows : int
            Samples per trial (``N + 1``).
        h : float
            Step (s).

        Returns
        -------
        ndarray
            ``Q`` with ``Q @ u == self(t, u)`` for any ``u`` of ``rows`` samples.
        """
        t = np.arange(2) * float(h)
        return self(t, np.eye(int(rows)))

    def response(self, h: float, omega) -> np.ndarray:
        """Frequency response (real, >= 0) of the forward-backward filter.

        ``omega`` in rad/sample.
        """
        from scipy.signal import sosfreqz

        _, H = sosfreqz(self.sos(h), worN=np.asarray(omega, dtype=float))
        return np.abs(H) ** 2

    def __repr__(self) -> str:
        return (f"QFilter(cutoff={self.cutoff}, order={self.order}, settle={self.settle}, "
                f"edge={self.edge!r})")


def shifted(e: np.ndarray, shift: int) -> np.ndarray:
    """``e(t + shift*h)`` on the grid, holding the last sample at the end."""
    if shift == 0:
        return e
    out = np.empty_like(e)
    out[:-shift] = e[shift:]
    out[-shift:] = e[-1]
    return out
