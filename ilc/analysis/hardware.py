"""Certificates for the per-trial map of the hardware configuration, as it runs.

The hardware loop (single motor): the plant, linearised at the upright, is
driven by a held torque (zero-order hold at the controller period ``h``);
a digital controller measures the four states (plus measurement noise),
computes ``c_i = K (r_i - y_i)`` and applies it at the next sample when
``delay = 1`` (zero before the first); an optional unmodelled first-order
actuator lag ``a' = (tau - a) / tau_lag`` sits between the command and the
wheel torque.  The learned feedforward ``u(t_0..t_N)`` is held too
(interpolation 0: ``u(t_N)`` never acts).

Lifted over the nodes ``t_0..t_N`` (time-major, four error channels)::

    x   = x_free + G_u u + G_n n              (x(t_0) = x_0: row block 0 of G_u is zero)
    e^  = r - x - n = c - G_u u - (G_n + I) n (the measured error the law learns from)

and any update ``u_{k+1} = Q (u_k + L e^_k)`` (``Q``: the Q-filter matrix,
``L``: the learning matrix from the measured error at every node; the
current-cycle law that stores the applied torque is ``L = F``, the lifted
feedback) iterates exactly::

    u_{k+1} - u_inf = T (u_k - u_inf) + N_n n_k,   T = Q (I - L G_u),  N_n = -Q L (G_n + I)
    e_k - e_inf     = -G_u (u_k - u_inf) - G_n n_k.

``T`` is the map the certificate is about: it is square (one motor, ``N + 1``
samples) while the error-space map ``I - G_u L`` of one input and four error
channels keeps an eigenvalue 1 of multiplicity at least ``3 N`` whatever the
law (without a Q-filter mixing it back, the never-acting ``u(t_N)`` is left
out: :meth:`TrialMap.acting`).  ``rho(T) < 1`` gives convergence, ``||T||_2 < 1`` monotone
convergence of ``||u_k - u_inf||_2``; when only ``rho(T) < 1`` holds,
:func:`lyapunov_norm` constructs the weighted norm ``||v||_P = sqrt(v' P v)``
with ``T' P T = P - I``, in which ``T`` contracts by ``sqrt(1 - 1/lambda_max(P))``.

With white measurement noise of covariance ``Sigma`` per sample (new
realisation every trial; an encoder's quantisation enters as uniform noise
of variance ``q^2 / 12``) the steady state over trials is::

    X_u = T X_u T' + N_n Sigma N_n',   Cov(e) = G_u X_u G_u' + G_n Sigma G_n'

(``u_k`` depends on the noise of earlier trials only, ``G_n n_k`` on this
trial's): :func:`noise_floor`.

Two ways to the same map.  :class:`HardwareMap` holds the explicit lifted
matrices (``G_u`` has ``4 (N+1)`` rows, ``G_n`` ``4 (N+1)`` columns: for
trials of up to a thousand samples, and for the checks).  :func:`trial_map`
builds only what the certificate and the floor use, at the scenario's own
length: ``T`` (``(N+1)^2``), the noise factor ``N_n Sigma^(1/2)`` on the
channels the loop or the law reads, and the floor channel's rows of ``G_u``
and ``G_n``, from the loop's Markov parameters (the sampled loop is
time-invariant, so every column is a shift of one impulse response) and
the norm-optimal step's Riccati sweeps applied to blocks of columns
(:class:`NormOptimalSweep`, equal to the law's step); the 3 s trial of the
hardware scenario (``N = 3000``) needs about ``8 (N+1)^2`` bytes per matrix
and no ``4 (N+1)``-row one.  Both end in a :class:`TrialMap`, whose
certificate and floor are one code.  Nothing here opens an FMU or imports
the laws.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ConfigurationError
from ..plant.model import jacobian, plant_parameters
from ..plant.vocabulary import N_STATES, Actuation
from .lifted import lifted_matrix
from .sampled import sampled_loop_matrix, zoh

__all__ = ["PlantVariation", "UNCERTAIN_PARAMETERS", "UNCERTAINTY", "LAG_TIME_CONSTANT",
           "continuous_model", "sampled_closed_loop", "HardwareLoop", "HardwareMap",
           "lifted_feedback", "norm_optimal_gain", "lyapunov_norm", "noise_covariance",
           "noise_floor", "channel_variance", "uncertainty_set", "robust_certificate",
           "RobustCertificate",
           "simulate_trials", "spectral_radius", "norm2", "stein", "DENSE_LIMIT",
           "with_lag", "TrialMap", "NormOptimalSweep", "trial_map"]

#: the parameters the uncertainty set varies (``mgl``: the gravity moment m̄l·g on its own)
UNCERTAIN_PARAMETERS = ("m1", "l1", "i1", "i2", "mgl")
#: relative half-width of the uncertainty set on each of them
UNCERTAINTY = 0.2
#: time constant (s) of the unmodelled first-order actuator lag of the uncertainty set:
#: a motor current loop of about 160 Hz bandwidth, slower than the 1 kHz controller
LAG_TIME_CONSTANT = 1e-3


@dataclass(frozen=True)
class PlantVariation:
    """One plant of the uncertainty set: scale factors and the actuator lag.

    Attributes
    ----------
    scales : dict
        ``{name: factor}`` for names of :data:`UNCERTAIN_PARAMETERS` (missing: 1).
        ``mgl`` scales the gravity moment after the masses and lengths have
        changed it.
    lag : float
        Time constant (s) of a first-order lag between the commanded and the
        applied motor torque (0: none).
    label : str
        How the plant is named in tables.
    """

    scales: Mapping[str, float] = field(default_factory=dict)
    lag: float = 0.0
    label: str = "nominal"

    def __post_init__(self):
        for k, v in self.scales.items():
            if k not in UNCERTAIN_PARAMETERS:
                raise ConfigurationError(f"plant variation: unknown parameter {k!r}; known: "
                                         f"{', '.join(UNCERTAIN_PARAMETERS)}")
            if not (np.isfinite(v) and v > 0):
                raise ConfigurationError(f"plant variation: scale of {k!r} must be positive, "
                                         f"got {v!r}")
        if not (np.isfinite(self.lag) and self.lag >= 0):
            raise ConfigurationError(f"plant variation: lag must be >= 0 s, got {self.lag!r}")

    def scale(self, name: str) -> float:
        """The factor on ``name`` (1 when not varied)."""
        return float(self.scales.get(name, 1.0))


def continuous_model(params: Mapping[str, float] | None = None,
                     variation: PlantVariation | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Upright linearisation (motor input) of a varied plant, with its actuator lag.

    Parameters
    ----------
    params : mapping, optional
        Physical parameters (missing ones: Table 1).
    variation : PlantVariation, optional
        Scale factors and lag (default: none).

    Returns
    -------
    A : ndarray, shape (4, 4) or (5, 5)
    B : ndarray, shape (4, 1) or (5, 1)
        The fifth state is the lagged torque when ``variation.lag > 0``.
    C : ndarray, shape (4, 4) or (4, 5)
        The pendulum states ``[theta1, theta2, omega1, omega2]``.
    """
    v = variation or PlantVariation()
    p = plant_parameters(params)
    for k in ("m1", "l1", "i1", "i2"):
        p[k] *= v.scale(k)
    A, B = jacobian(p, actuation=Actuation.MOTOR)
    A = A.copy()
    A[2:, 0] *= v.scale("mgl")          # +-mgl / I: the gravity column
    if v.lag <= 0:
        return A, B, np.eye(N_STATES)
    Aa = np.zeros((5, 5))
    Aa[:4, :4], Aa[:4, 4:] = A, B
    Aa[4, 4] = -1.0 / v.lag
    Ba = np.zeros((5, 1))
    Ba[4, 0] = 1.0 / v.lag
    return Aa, Ba, np.hstack([np.eye(N_STATES), np.zeros((N_STATES, 1))])


def sampled_closed_loop(A: ArrayLike, B: ArrayLike, C: ArrayLike, K: ArrayLike, h: float,
                        delay: int = 1, K_prev: float = 0.0
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sampled loop with zero-order hold and an optional one-sample delay.

    ``z_{i+1} = Phi z_i + B_u u_i + B_n n_i``, ``x_i = C_z z_i``: the
    feedforward ``u`` held over each step, the controller output
    ``c_i = -K (x_i + n_i) - K_prev c_{i-1}`` (the reference enters the
    affine part only; ``c_{-1} = 0``) applied at sample ``i`` (``delay = 0``)
    or ``i + 1`` (``delay = 1``, its state the pending output, zero at ``t_0``).

    Parameters
    ----------
    A, B, C : array_like
        Continuous model (:func:`continuous_model`).
    K : array_like, shape (1, 4)
        The controller's gain on the measured pendulum states.
    h : float
        Controller sample period = communication step (s).
    delay : {0, 1}
    K_prev : float
        Gain on the controller's own previous output (the delayed ``dlqr``'s
        ``u_prev`` term; 0: states only).

    Returns
    -------
    Phi, B_u, B_n, C_z : ndarray
    """
    A, B, C = (np.atleast_2d(np.asarray(X, float)) for X in (A, B, C))
    K = np.atleast_2d(np.asarray(K, float))
    if K.shape != (B.shape[1], C.shape[0]):
        raise ConfigurationError(f"K must have shape ({B.shape[1]}, {C.shape[0]}), "
                                 f"got {K.shape}")
    if delay not in (0, 1):
        raise ConfigurationError(f"delay must be 0 or 1 samples, got {delay!r}")
    K_prev = float(K_prev)
    if not np.isfinite(K_prev):
        raise ConfigurationError(f"K_prev must be finite, got {K_prev!r}")
    Ad, Bd = zoh(A, B, float(h))
    nz, m = Ad.shape[0], Bd.shape[1]
    Phi = sampled_loop_matrix(Ad, Bd, K @ C, 1.0, K_prev * np.eye(m), delay)
    if Phi.shape[0] == nz:
        return Phi, Bd, -Bd @ K, C
    # the state carries the controller's last output: pending (delay 1) or applied (delay 0)
    Bu = np.vstack([Bd, np.zeros((m, m))])
    Bn = np.vstack([np.zeros((nz, C.shape[0])) if delay else -Bd @ K, -K])
    return Phi, Bu, Bn, np.hstack([C, np.zeros((C.shape[0], m))])


def _node_lifted(Phi, Bin, Cz, n):
    """``x(t_0..t_n)`` from ``w(t_0..t_n)``: zero first row block and last column block."""
    p, m = Cz.shape[0], Bin.shape[1]
    out = np.zeros(((n + 1) * p, (n + 1) * m))
    out[p:, :n * m] = lifted_matrix((Phi, Bin, Cz), n)
    return out


@dataclass(frozen=True)
class HardwareLoop:
    """The sampled loop a learning law runs over (controller, hold, delay, trial).

    Attributes
    ----------
    K : ndarray, shape (1, 4)
        Controller gain on ``[theta1, theta2, omega1, omega2]``.
    h : float
        Controller period = communication step (s).
    n : int
        Steps per trial ``N`` (nodes ``t_0..t_N``).
    delay : int
        0 or 1 controller samples.
    params : dict
        Nominal physical parameters (the design model).
    K_prev : float
        Gain on the controller's previous output (:func:`sampled_closed_loop`).
    """

    K: np.ndarray
    h: float
    n: int
    delay: int = 1
    params: Mapping[str, float] = field(default_factory=dict)
    K_prev: float = 0.0

    def closed_loop(self, variation: PlantVariation | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:func:`sampled_closed_loop` of the plant ``variation`` under this controller."""
        A, B, C = continuous_model(self.params, variation)
        return sampled_closed_loop(A, B, C, self.K, self.h, self.delay, self.K_prev)

    def lifted(self, variation: PlantVariation | None = None, noise: bool = True
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """``(G_u, G_n)`` of the plant ``variation`` under this loop (``G_n``: if ``noise``).

        Returns
        -------
        G_u : ndarray, shape (4 (N+1), N+1)
            Feedforward to states at the nodes.
        G_n : ndarray, shape (4 (N+1), 4 (N+1))
            Measurement noise to states at the nodes.
        """
        Phi, Bu, Bn, Cz = self.closed_loop(variation)
        return (_node_lifted(Phi, Bu, Cz, self.n),
                _node_lifted(Phi, Bn, Cz, self.n) if noise else None)


def lifted_feedback(K: ArrayLike, n: int, delay: int = 1) -> np.ndarray:
    """The controller as a lifted matrix on the measured error: ``L`` of current-cycle ILC.

    The law that stores the applied torque, ``u_{k+1} = u_k + c_k``, has
    ``c_i = K e^(t_{i - delay})`` (zero before the first output).

    Parameters
    ----------
    K : array_like, shape (1, 4)
    n : int
        Steps ``N``.
    delay : {0, 1}

    Returns
    -------
    ndarray, shape (N+1, 4 (N+1))
    """
    K = np.atleast_2d(np.asarray(K, float))
    m, p = K.shape
    F = np.zeros(((n + 1) * m, (n + 1) * p))
    for i in range(delay, n + 1):
        j = i - delay
        F[i * m:(i + 1) * m, j * p:(j + 1) * p] = K
    return F


def norm_optimal_gain(Gu: np.ndarray, q: ArrayLike, r: float, beta: float = 1.0,
                      hold_last: bool = True) -> np.ndarray:
    """Norm-optimal learning matrix ``beta (G' W G + r I)^-1 G' W`` on a lifted model.

    Parameters
    ----------
    Gu : ndarray, shape (4 (N+1), N+1)
        The design model's :meth:`HardwareLoop.lifted` ``G_u``.
    q : array_like, shape (4,)
        Error weights per channel (``W = I (x) diag(q)``).
    r : float
        Input weight.
    beta : float
        Learning gain (below 1 for robustness).
    hold_last : bool
        Set ``u(t_N)`` to the update of ``u(t_{N-1})`` (it never acts under
        zero-order hold, and would otherwise be frozen).

    Returns
    -------
    ndarray, shape (N+1, 4 (N+1))
    """
    n1 = Gu.shape[1]
    w = np.tile(np.asarray(q, float), n1)
    GW = Gu.T * w
    L = beta * np.linalg.solve(GW @ Gu + float(r) * np.eye(n1), GW)
    if hold_last:
        L[-1] = L[-2]
    return L


#: above this size a square matrix's 2-norm comes from the eigenvalues of ``M' M`` (below:
#: the SVD)
DENSE_LIMIT = 1200


def spectral_radius(M: np.ndarray) -> float:
    """Largest eigenvalue modulus of a square matrix (LAPACK).

    Dense on purpose: the top of these spectra is a tight cluster (many
    eigenvalues near ``1 - beta``), where ARPACK converges slowly or not at
    all (``ilc analyze --hardware full`` prints what the 3 s maps cost).
    """
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(M, float)))))


def norm2(M: np.ndarray) -> float:
    """Induced 2-norm of a matrix.

    Above :data:`DENSE_LIMIT` rows: ``sqrt(lambda_max(M' M))`` by a symmetric
    eigensolver (square ``M``: no singular vectors or bidiagonalisation,
    error ``eps ||M||^2`` on the square) or ARPACK (rectangular).
    """
    M = np.asarray(M, float)
    if min(M.shape) <= DENSE_LIMIT:
        return float(np.linalg.norm(M, 2))
    if M.shape[0] == M.shape[1]:
        return float(np.sqrt(max(np.linalg.eigvalsh(M.T @ M)[-1], 0.0)))
    from scipy.sparse.linalg import svds

    v0 = np.random.default_rng(1).standard_normal(min(M.shape))
    return float(svds(M, k=1, tol=1e-10, v0=v0, return_singular_vectors=False)[0])


def stein(A: np.ndarray, W: np.ndarray, rtol: float = 1e-14, max_doublings: int = 64
          ) -> np.ndarray:
    """``X = sum_j A^j W A'^j`` (``X = A X A' + W``) by doubling; needs ``rho(A) < 1``.

    Each doubling squares ``A``: ``2^d`` terms of the series after ``d`` of
    them, for the cost of three products.
    """
    X = np.array(W, dtype=float)
    Ak = np.array(A, dtype=float)
    for _ in range(max_doublings):
        dX = Ak @ X @ Ak.T
        X += dX
        if not np.all(np.isfinite(X)):
            break
        if np.max(np.abs(dX)) <= rtol * np.max(np.abs(X)):
            return 0.5 * (X + X.T)
        Ak = Ak @ Ak
    raise ConfigurationError("the series over trials does not converge (rho >= 1)")


_rho = spectral_radius


def lyapunov_norm(T: np.ndarray, rho: float | None = None) -> dict[str, float] | None:
    """A weighted norm in which ``T`` contracts, when ``rho(T) < 1``.

    ``P`` solves ``T' P T - P = -I``; then ``||T v||_P^2 = ||v||_P^2 - ||v||^2``,
    so ``||T||_P = sqrt(1 - 1 / lambda_max(P)) < 1``.

    Returns
    -------
    dict or None
        ``rate`` (``||T||_P``) and ``condition`` (``cond(P)``: how far the
        norm is from the 2-norm); None when ``rho(T) >= 1`` (``rho``: when known).
    """
    if (_rho(T) if rho is None else rho) >= 1.0:
        return None
    P = stein(T.T, np.eye(T.shape[0]))
    lam = np.linalg.eigvalsh(P)
    return {"rate": float(np.sqrt(max(0.0, 1.0 - 1.0 / lam[-1]))),
            "condition": float(lam[-1] / lam[0])}


def channel_variance(sigma: ArrayLike, quantum: ArrayLike | None) -> np.ndarray:
    """Per-sample measurement variance of each channel: ``sigma**2 + quantum**2 / 12``.

    Quantisation enters as uniform noise over one step.

    Parameters
    ----------
    sigma : array_like, shape (4,)
        Noise standard deviations.
    quantum : array_like, shape (4,), optional
        Encoder steps (None: exact).

    Returns
    -------
    ndarray, shape (4,)
    """
    var = np.asarray(sigma, float) ** 2
    if quantum is not None:
        var = var + np.asarray(quantum, float) ** 2 / 12.0
    return var


def noise_covariance(sigma: ArrayLike, quantum: ArrayLike | None, n: int) -> np.ndarray:
    """Per-sample measurement covariance over the nodes (diagonal, as a vector).

    :func:`channel_variance` repeated over ``t_0..t_N``.
    """
    return np.tile(channel_variance(sigma, quantum), n + 1)


@dataclass(frozen=True)
class HardwareMap:
    """The per-trial map ``T = Q (I - L G_u)`` of one plant, and its noise injection.

    Parameters
    ----------
    Gu, Gn : ndarray
        :meth:`HardwareLoop.lifted` of the plant the law runs on.
    Q : ndarray, shape (N+1, N+1) or None
        Q-filter matrix (None: identity).
    L : ndarray, shape (N+1, 4 (N+1))
        Learning matrix on the measured error at the nodes.
    """

    Gu: np.ndarray
    Gn: np.ndarray | None
    Q: np.ndarray | None
    L: np.ndarray

    @property
    def T(self) -> np.ndarray:
        """The iteration matrix ``Q (I - L G_u)``."""
        M = np.eye(self.Gu.shape[1]) - self.L @ self.Gu
        return M if self.Q is None else self.Q @ M

    @property
    def noise_input(self) -> np.ndarray:
        """``N_n = -Q L (G_n + I)``: this trial's noise in the next feedforward."""
        # only the error columns the law reads: the others are zero in L
        used = np.flatnonzero(np.any(self.L, axis=0))
        M = -self.L[:, used] @ self.Gn[used]
        M[:, used] -= self.L[:, used]
        return M if self.Q is None else self.Q @ M

    def trial_map(self, noise_var: np.ndarray | None = None, channel: int = 0,
                  T: np.ndarray | None = None) -> TrialMap:
        """The parts the certificate and the floor use (:class:`TrialMap`).

        Parameters
        ----------
        noise_var : ndarray, shape (4 (N+1),), optional
            :func:`noise_covariance` (None: no floor).
        channel : int
            Error channel of the floor (0: theta1).
        T : ndarray, optional
            :attr:`T` when already formed.
        """
        T = self.T if T is None else T
        p = N_STATES
        noise = out_noise = None
        if noise_var is not None and self.Gn is not None:
            keep = np.flatnonzero(np.asarray(noise_var) > 0)
            sd = np.sqrt(np.asarray(noise_var, float)[keep])
            noise = self.noise_input[:, keep] * sd
            out_noise = self.Gn[channel::p][:, keep] * sd
        return TrialMap(T=T, noise=noise, output=self.Gu[channel::p],
                        output_noise=out_noise, last_acts=bool(np.any(self.Gu[:, -1])))

    def certificate(self, weighted: bool = True, T: np.ndarray | None = None
                    ) -> dict[str, float | None]:
        """:meth:`TrialMap.certificate` of this map (``T``: :attr:`T` when already formed)."""
        return self.trial_map(T=T).certificate(weighted)


@dataclass(frozen=True)
class TrialMap:
    """What the certificate and the noise floor need of the per-trial map.

    Attributes
    ----------
    T : ndarray, shape (N+1, N+1)
        ``Q (I - L G_u)``.
    noise : ndarray, shape (N+1, m) or None
        ``N_n Sigma^(1/2)`` on the ``m`` noise sources that reach the next
        feedforward or the error (None: noise-free).
    output : ndarray, shape (N+1, N+1)
        The floor channel's rows of ``G_u`` (nodes ``t_0..t_N``).
    output_noise : ndarray, shape (N+1, m) or None
        The floor channel's rows of ``G_n Sigma^(1/2)``.
    last_acts : bool
        Whether ``u(t_N)`` reaches any state (never under a hold).
    """

    T: np.ndarray
    noise: np.ndarray | None
    output: np.ndarray
    output_noise: np.ndarray | None
    last_acts: bool = False

    def acting(self) -> int:
        """How many leading feedforward samples the certificate is about.

        Under a hold ``u(t_N)`` never acts; when it also does not feed back
        into the others (``T[:N, N] = 0``: no Q-filter mixing it in), its own
        coordinate is a fixed mode of ``T`` with eigenvalue ``T[N, N]`` (1
        for a law that holds ``du(t_N)``) that no error sees, and the map
        that matters is ``T[:N, :N]``.  Otherwise all ``N + 1``.
        """
        n1 = self.T.shape[0]
        if not self.last_acts and not np.any(self.T[:-1, -1]):
            return n1 - 1
        return n1

    def certificate(self, weighted: bool = True) -> dict[str, float | None]:
        """``rho``, ``norm`` (2-norm) and, if ``weighted``, the Lyapunov-weighted rate.

        Returns
        -------
        dict
            ``rho``, ``norm``, ``weighted_rate``, ``weighted_condition`` (None
            where ``rho >= 1``), ``monotone``: the norm that holds
            (``"2-norm"``, ``"P-norm"`` or None), ``acting``: the samples
            evaluated (:meth:`acting`).
        """
        k = self.acting()
        T = self.T[:k, :k]
        rho, nrm = _rho(T), norm2(T)
        lyap = lyapunov_norm(T, rho) if weighted and nrm >= 1.0 else None
        return {"rho": rho, "norm": nrm,
                "weighted_rate": None if lyap is None else lyap["rate"],
                "weighted_condition": None if lyap is None else lyap["condition"],
                "monotone": "2-norm" if nrm < 1.0 else ("P-norm" if lyap else None),
                "acting": k}

    def floor(self, draws: int = 400, seed: int = 0) -> dict[str, float | np.ndarray]:
        """Steady-state error covariance over trials, and the expected floor on the channel.

        Solves ``X_u = T X_u T' + N_n Sigma N_n'`` (discrete Lyapunov, by
        doubling: :func:`stein`) and forms ``Cov(e) = G_u X_u G_u' + G_n Sigma
        G_n'`` on the floor channel.

        Parameters
        ----------
        draws : int
            Gaussian draws for the expected maximum over the trial.
        seed : int

        Returns
        -------
        dict
            ``std`` (per node, ``t_0..t_N``), ``rms`` (expected RMS over
            ``t_1..t_N``: sqrt of the mean variance), ``max`` (expected
            ``max_i |e_i|``), ``max_p90``.

        Raises
        ------
        ConfigurationError
            Noise-free map, or ``rho(T) >= 1`` (no floor).
        """
        if self.noise is None or self.output_noise is None:
            raise ConfigurationError("the map has no measurement noise: no floor")
        k = self.acting()           # a never-acting u(t_N) would random-walk unseen
        F = self.noise[:k]
        W = F @ F.T                 # stein() refuses rho >= 1: no floor then
        Xu = stein(self.T[:k, :k], 0.5 * (W + W.T))
        G = self.output[:, :k]
        cov = G @ Xu @ G.T + self.output_noise @ self.output_noise.T
        cov = 0.5 * (cov + cov.T)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        mx = _max_draws(cov[1:, 1:], int(draws), seed)
        return {"std": std, "rms": float(np.sqrt(np.mean(std[1:] ** 2))),
                "max": float(np.mean(mx)), "max_p90": float(np.quantile(mx, 0.9))}


def _max_draws(cov: np.ndarray, draws: int, seed: int) -> np.ndarray:
    """``max_i |e_i|`` of ``draws`` Gaussian trials ``e ~ N(0, cov)``.

    A Cholesky factor (``N^3 / 3``) of ``cov`` plus ``1e-12 max(diag)`` on its
    diagonal, so that covariances equal to round-off take the same route (the
    jitter moves a standard deviation by at most ``1e-6`` of the largest);
    the eigendecomposition's square root only if that still fails.
    """
    z = np.random.default_rng(seed).standard_normal((cov.shape[0], draws))
    jitter = 1e-12 * float(np.max(np.diag(cov)))
    try:
        F = np.linalg.cholesky(cov + jitter * np.eye(cov.shape[0]))
    except np.linalg.LinAlgError:
        lam, V = np.linalg.eigh(cov)
        F = V * np.sqrt(np.clip(lam, 0.0, None))
    return np.max(np.abs(F @ z), axis=0)


def noise_floor(hmap: HardwareMap, noise_var: np.ndarray, channel: int = 0,
                draws: int = 400, seed: int = 0, T: np.ndarray | None = None
                ) -> dict[str, float | np.ndarray]:
    """:meth:`TrialMap.floor` of a dense map.

    Parameters
    ----------
    hmap : HardwareMap
        Its ``T`` must have ``rho < 1`` (no floor otherwise).
    noise_var : ndarray, shape (4 (N+1),)
        :func:`noise_covariance`.
    channel : int
        Error channel of the floor (0: theta1).
    draws : int
        Gaussian draws for the expected maximum over the trial.
    seed : int
    T : ndarray, optional
        ``hmap.T`` when already formed.

    Returns
    -------
    dict
        As :meth:`TrialMap.floor`.
    """
    return hmap.trial_map(noise_var, channel, T).floor(draws, seed)


class NormOptimalSweep:
    """``beta (G' W G + r I)^-1 G' W`` of a design model, applied by its Riccati sweeps.

    The same finite-horizon tracking problem as the hardware law's step
    (``min sum_i ||e_i - C z_i||_W^2 + r du_i^2`` over ``z_{i+1} = A z_i +
    B du_i``, ``z_0 = 0``, errors at ``t_1..t_N``), here on blocks of
    right-hand sides at once: ``O(N nz^2)`` per column, no ``N x N`` solve.

    Parameters
    ----------
    A, B, C : ndarray
        The design model's sampled loop (:func:`sampled_closed_loop`:
        ``Phi``, ``B_u``, ``C_z``).
    q : array_like, shape (4,)
        Error weights (``W = diag(q)``).
    r : float
        Input weight.
    n : int
        Steps ``N``.
    beta : float
        Learning gain.
    hold_last : bool
        ``du(t_N) = du(t_{N-1})`` (it never acts under a hold).
    """

    def __init__(self, A, B, C, q, r: float, n: int, beta: float = 1.0,
                 hold_last: bool = True):
        self.A, self.B, self.C = (np.asarray(X, float) for X in (A, B, C))
        self.n, self.beta, self.hold_last = int(n), float(beta), bool(hold_last)
        W = np.diag(np.asarray(q, float))
        #: ``C' W``: weighted errors to the adjoint's forcing, shape (nz, 4)
        self.CW = self.C.T @ W
        CWC = self.CW @ self.C
        P = CWC.copy()
        nz = self.A.shape[0]
        self._K = np.empty((self.n, nz))
        self._Hinv = np.empty(self.n)
        self._AclT = np.empty((self.n, nz, nz))
        self._Acl = np.empty((self.n, nz, nz))
        b = self.B[:, 0]
        for i in range(self.n - 1, -1, -1):
            Pb = P @ b
            H = float(r) + float(b @ Pb)
            Ki = (Pb @ self.A) / H
            self._K[i], self._Hinv[i] = Ki, 1.0 / H
            self._Acl[i] = self.A - np.outer(b, Ki)
            self._AclT[i] = self._Acl[i].T
            P = self.A.T @ P @ self._Acl[i]
            if i >= 1:
                P = P + CWC
            P = 0.5 * (P + P.T)

    def scaled(self, beta: float) -> NormOptimalSweep:
        """The same sweeps (gains shared, not recomputed) with learning gain ``beta``."""
        out = copy.copy(self)
        out.beta = float(beta)
        return out

    def apply(self, dw: np.ndarray) -> np.ndarray:
        """``beta L e`` for columns of errors given as ``dw[i] = C' W e(t_{i+1})``.

        Parameters
        ----------
        dw : ndarray, shape (N, nz, m)

        Returns
        -------
        ndarray, shape (N + 1, m)
        """
        n, b = self.n, self.B[:, 0]
        m = dw.shape[2]
        kff = np.empty((n, m))
        s = dw[n - 1].copy()
        for i in range(n - 1, -1, -1):             # s is s_{i+1} here
            kff[i] = self._Hinv[i] * (b @ s)
            if i >= 1:
                s = dw[i - 1] + self._AclT[i] @ s
        du = np.empty((n + 1, m))
        z = np.zeros((self.A.shape[0], m))
        for i in range(n):
            du[i] = kff[i] - self._K[i] @ z
            z = self._Acl[i] @ z + np.outer(b, kff[i])
        du[n] = du[n - 1] if self.hold_last else 0.0
        return self.beta * du


def _shifted_columns(seq: np.ndarray, cols: np.ndarray, n: int, lag: int) -> np.ndarray:
    """Columns ``j`` of the lower Toeplitz ``X[r] = seq[r - j - lag]`` (zero where negative).

    ``seq``: (n, d); returns (n, d, len(cols)).
    """
    idx = np.arange(n)[:, None] - cols[None, :] - lag
    padded = np.vstack([seq, np.zeros((1, seq.shape[1]))])    # index -1: the zero row
    out = padded[np.where(idx >= 0, idx, -1)]                  # (n, m, d)
    return np.ascontiguousarray(np.moveaxis(out, 2, 1))


def _node_toeplitz(seq: np.ndarray) -> np.ndarray:
    """``(N+1, N+1)`` lower Toeplitz of node responses: ``X[i, j] = seq[i - 1 - j]`` (``i > j``)."""
    from scipy.linalg import toeplitz

    n = seq.shape[0]
    return toeplitz(np.concatenate([[0.0], seq]), np.zeros(n + 1))


def trial_map(loop: HardwareLoop, variation: PlantVariation | None, sweep: NormOptimalSweep,
              Q: np.ndarray | None = None, channel_var: ArrayLike | None = None,
              channel: int = 0, chunk: int = 512) -> TrialMap:
    """The per-trial map of the norm-optimal law on one plant, built without lifted matrices.

    ``T = Q (I - beta L G_u)``: every column of ``G_u`` is the loop's impulse
    response shifted (the sampled loop is time-invariant), and ``beta L``
    is :meth:`NormOptimalSweep.apply` on blocks of ``chunk`` such columns.
    With noise, the columns of ``N_n = -Q beta L (G_n + I)`` of the
    channels that reach the law or the loop come the same way.

    Parameters
    ----------
    loop : HardwareLoop
        Controller, step, trial (its design model is ``sweep``'s).
    variation : PlantVariation or None
        The plant the law runs on (None: the design model).
    sweep : NormOptimalSweep
        The law's step, designed on the nominal model.
    Q : ndarray, shape (N+1, N+1), optional
        Q-filter matrix.
    channel_var : array_like, shape (4,), optional
        Per-sample measurement variance of each channel
        (:func:`channel_variance`); None: no floor.
    channel : int
        Error channel of the floor.
    chunk : int
        Columns per block (memory ``8 N nz chunk`` bytes).

    Returns
    -------
    TrialMap
    """
    n = loop.n
    if sweep.n != n:
        raise ConfigurationError(f"the sweep has {sweep.n} steps, the loop {n}")
    Phi, Bu, Bn, Cz = loop.closed_loop(variation)
    from .lifted import markov_parameters

    Mu = markov_parameters((Phi, Bu, Cz), n)[:, :, 0]          # (n, 4): x(t_{k+1}) of u(t_0)
    CW = sweep.CW

    def columns(seq_w, direct=None):
        """``beta L`` of ``-(shifted responses + direct)`` for every node, blocks of chunk."""
        out = np.empty((n + 1, n + 1))
        for j0 in range(0, n + 1, chunk):
            cols = np.arange(j0, min(j0 + chunk, n + 1))
            dw = _shifted_columns(seq_w, cols, n, 0)
            if direct is not None:      # the noise itself in the measured error at t_j
                rows = cols[cols >= 1] - 1
                dw[rows, :, np.flatnonzero(cols >= 1)] += direct
            out[:, cols] = -sweep.apply(dw)
        return out

    M = np.eye(n + 1) + columns(Mu @ CW.T)          # I - beta L G_u
    T = M if Q is None else Q @ M
    del M
    output = _node_toeplitz(Mu[:, channel])
    noise = out_noise = None
    if channel_var is not None:
        var = np.asarray(channel_var, float)
        reads = np.any(CW != 0, axis=0) | np.any(Bn != 0, axis=0)
        chans = [c for c in range(N_STATES) if var[c] > 0 and reads[c]]
        if chans:
            blocks, outs = [], []
            for c in chans:
                Mn = markov_parameters((Phi, Bn[:, c:c + 1], Cz), n)[:, :, 0]
                Nc = columns(Mn @ CW.T, CW[:, c])           # -beta L (G_n + I), channel c
                sd = np.sqrt(var[c])
                blocks.append(sd * (Nc if Q is None else Q @ Nc))
                outs.append(sd * _node_toeplitz(Mn[:, channel]))
            noise, out_noise = np.hstack(blocks), np.hstack(outs)
    return TrialMap(T=T, noise=noise, output=output, output_noise=out_noise, last_acts=False)


def uncertainty_set(samples: int = 100, seed: int = 0, width: float = UNCERTAINTY,
                    lag: float = LAG_TIME_CONSTANT, vertices: bool = True
                    ) -> list[PlantVariation]:
    """Plants of the uncertainty set: Latin-hypercube samples and the box's vertices.

    Each of :data:`UNCERTAIN_PARAMETERS` is scaled within ``1 +- width``;
    every plant carries the unmodelled lag ``lag``.

    Parameters
    ----------
    samples : int
        Latin-hypercube samples.
    seed : int
    width : float
    lag : float
        Time constant (s) of the first-order actuator lag.
    vertices : bool
        Add the ``2^5`` vertices of the box.

    Returns
    -------
    list of PlantVariation
        The nominal plant with the lag first, then the samples, then the vertices.
    """
    from itertools import product

    from scipy.stats import qmc

    out = [PlantVariation({}, lag, "nominal + lag")]
    if samples > 0:
        u = qmc.LatinHypercube(d=len(UNCERTAIN_PARAMETERS), seed=seed).random(int(samples))
        for i, row in enumerate(u):
            sc = dict(zip(UNCERTAIN_PARAMETERS, 1.0 + width * (2.0 * row - 1.0), strict=True))
            out.append(PlantVariation(sc, lag, f"LHS {i + 1}"))
    if vertices:
        for signs in product((-1.0, 1.0), repeat=len(UNCERTAIN_PARAMETERS)):
            sc = dict(zip(UNCERTAIN_PARAMETERS, 1.0 + width * np.array(signs), strict=True))
            name = " ".join(f"{k}{'+' if s > 0 else '-'}"
                            for k, s in zip(UNCERTAIN_PARAMETERS, signs, strict=True))
            out.append(PlantVariation(sc, lag, f"vertex {name}"))
    return out


@dataclass(frozen=True)
class RobustCertificate:
    """The certificate over an uncertainty set.

    Attributes
    ----------
    plants : list of PlantVariation
    rho, norm : ndarray
        Per plant.
    worst_rho, worst_norm : float
    worst_rho_plant, worst_norm_plant : str
    failures : list of str
        Plants with ``rho >= 1`` (no convergence certified).
    not_monotone : list of str
        Plants with ``rho < 1`` but ``||T||_2 >= 1``.
    """

    plants: list[PlantVariation]
    rho: np.ndarray
    norm: np.ndarray
    worst_rho: float
    worst_norm: float
    worst_rho_plant: str
    worst_norm_plant: str
    failures: list[str]
    not_monotone: list[str]


def robust_certificate(loop: HardwareLoop, Q: np.ndarray | None,
                       L: np.ndarray | NormOptimalSweep,
                       plants: Sequence[PlantVariation]) -> RobustCertificate:
    """``rho`` and ``||T||_2`` of the nominal law's map on every plant of a set.

    Parameters
    ----------
    loop : HardwareLoop
    Q : ndarray or None
        Q-filter matrix.
    L : ndarray or NormOptimalSweep
        The learning matrix, or the norm-optimal step that applies it
        (:func:`trial_map`: no lifted matrices); designed on the nominal
        model, fixed over the set.
    plants : sequence of PlantVariation

    Returns
    -------
    RobustCertificate
    """
    rho, nrm = [], []
    for v in plants:
        if isinstance(L, NormOptimalSweep):
            tmap = trial_map(loop, v, L, Q)
        else:
            tmap = HardwareMap(loop.lifted(v, noise=False)[0], None, Q, L).trial_map()
        c = tmap.certificate(weighted=False)
        rho.append(c["rho"])
        nrm.append(c["norm"])
    rho, nrm = np.array(rho), np.array(nrm)
    labels = [v.label for v in plants]
    return RobustCertificate(
        plants=list(plants), rho=rho, norm=nrm, worst_rho=float(rho.max()),
        worst_norm=float(nrm.max()), worst_rho_plant=labels[int(rho.argmax())],
        worst_norm_plant=labels[int(nrm.argmax())],
        failures=[lb for lb, r in zip(labels, rho, strict=True) if r >= 1.0],
        not_monotone=[lb for lb, r, s in zip(labels, rho, nrm, strict=True)
                      if r < 1.0 <= s])


def simulate_trials(loop: HardwareLoop, variation: PlantVariation | None, update,
                    u0: np.ndarray, x0: np.ndarray, ref: np.ndarray, trials: int,
                    noise=None) -> tuple[np.ndarray, np.ndarray]:
    """Step-by-step linear simulation of the sampled loop over trials (no lifted matrix).

    The discrete plant (zero-order hold of the varied model) and the
    controller are stepped sample by sample as the master runs them; between
    trials ``u_{k+1} = update(u_k, measured_error_k)``.

    Parameters
    ----------
    loop : HardwareLoop
    variation : PlantVariation or None
    update : callable(u, e_meas) -> u
        ``u``: (N+1,), ``e_meas``: (N+1, 4).
    u0 : ndarray, shape (N+1,)
    x0 : ndarray, shape (4,)
        Initial pendulum state (the lag state starts at 0).
    ref : ndarray, shape (N+1, 4)
    trials : int
    noise : callable(k) -> ndarray (N+1, 4), optional
        Measurement noise of trial ``k`` (1-based).

    Returns
    -------
    u : ndarray, shape (trials + 1, N+1)
        The feedforward of every trial and the next one.
    e : ndarray, shape (trials, N+1, 4)
        The true error ``r - x`` of every trial.
    """
    A, B, C = continuous_model(loop.params, variation)
    Ad, Bd = zoh(A, B, loop.h)
    K = np.atleast_2d(loop.K)
    n = loop.n
    us = [np.asarray(u0, float).copy()]
    es = []
    for k in range(1, trials + 1):
        u = us[-1]
        nk = np.zeros((n + 1, N_STATES)) if noise is None else np.asarray(noise(k), float)
        z = np.zeros(A.shape[0])
        z[:N_STATES] = x0
        pending = last = 0.0
        x = np.empty((n + 1, N_STATES))
        em = np.empty((n + 1, N_STATES))
        for i in range(n + 1):
            x[i] = C @ z
            em[i] = ref[i] - (x[i] + nk[i])
            c = float((K @ em[i])[0]) - loop.K_prev * last
            last = c
            if loop.delay:
                fb, pending = pending, c
            else:
                fb = c
            z = Ad @ z + Bd[:, 0] * (u[i] + fb)
        es.append(ref - x)
        us.append(np.asarray(update(u, em), float))
    return np.array(us), np.array(es)


def with_lag(plants: Sequence[PlantVariation], lag: float) -> list[PlantVariation]:
    """The same plants with another actuator lag."""
    return [replace(v, lag=lag) for v in plants]
