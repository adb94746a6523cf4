"""Learning on the hardware configuration: the sampled, delayed, held trial model and its law.

The single-motor rig runs its stabiliser as a digital controller: it samples
the (quantised, noisy) states every ``h``, computes ``c_i = K (r_i - y_meas_i)
- K_prev c_{i-1}`` (``K_prev``: the dlqr gain on the delay state, fed by its
own previous output) and, with a one-sample computation delay, applies that
value over the *next* step; the learned feedforward reaches the motor as held
samples (zero-order hold).  :class:`SampledDelayedModel` is that trial in
deviation coordinates, linearised at the upright::

    z = [x (4 states); c (held feedback, 1)]     (delay 1; z = x with delay 0 and no K_prev)
    z_{i+1} = A z_i + B du_i,   y_i = C z_i,     z_0 = 0,   i = 0..N-1

so a change ``du`` of the feedforward changes the errors by ``-G du``
(``G`` lifted over ``t_1..t_N``; ``u(t_N)`` never acts under a hold).

:class:`HardwareNormOptimal` (``type = "hardware-norm-optimal"``) is the
law designed on it: a norm-optimal step with input weighting ``r``, scaled
by a learning gain ``beta <= 1``, then the zero-phase Q-filter, then the
projection onto the torque box::

    u_{k+1} = Proj_[-u_lim, u_lim]( Q( u_k + beta L e_k ) ),
    L = (G^T W G + r I)^-1 G^T W

Why norm-optimal and not an inverse model: the hold turns the pendulum's
relative degree two into a sampling zero at ``z ~ -1`` (and the delay
adds one more sample), so ``G^-1`` amplifies the Nyquist band without
bound; the input weight ``r`` rolls the step off where ``|G|`` is small,
and on the model ``||e||_W`` does not grow.  The projection onto a box is
non-expansive in the 2-norm, so it keeps a contraction a contraction when
the fixed point lies inside the box.  ``u(t_0)`` is driven by ``e(t_1)``
(the hold makes ``G``'s first column non-zero): no node is frozen.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.linalg import LinearOperator

from ..analysis.hardware import NormOptimalSweep
from ..analysis.sampled import sampled_loop_matrix, zoh
from ..errors import ConfigurationError
from ..plant.model import jacobian
from ..plant.vocabulary import INPUT_NAMES, N_INPUTS, N_STATES, STATE_NAMES, Actuation
from ..validate import choice, number, weights
from .base import LearningLaw, LiftedParts, register_law
from .operators import Gain, QFilter
from .record import TrialRecord

__all__ = ["SampledDelayedModel", "HardwareNormOptimal", "delayed_dlqr", "MOTOR"]

#: index of the motor torque among the inputs
MOTOR = INPUT_NAMES.index("tau_motor")
_THETA1, _OMEGA1 = STATE_NAMES.index("theta1"), STATE_NAMES.index("omega1")


def _plant(design: dict, h: float):
    A, B = jacobian(design, actuation=Actuation.MOTOR)
    return zoh(A, B, h)


def delayed_dlqr(design: dict, h: float, delay: int, q=(1e2, 0.1), r: float = 1e-2) -> Gain:
    """The single-motor stabiliser by ``dlqr`` on the held, delayed pendulum model.

    The pendulum part ``[theta1, omega1]`` of the upright linearisation,
    discretised with a zero-order hold at the controller period ``h`` and,
    with ``delay = 1``, augmented by the torque computed one sample earlier
    (``z = [theta1, omega1, u_prev]``, ``u_prev`` weighted like ``r``).  The
    optimum ``u_i = -K_z z_i`` is what the controller runs: in deviation
    coordinates the error is ``e = r - y = -x``, so ``u_i = K_x e_i - K_u
    u_prev``; ``u_prev`` is the controller's output of the previous sample
    (the one applied while ``u_i`` is computed), so ``K_u`` is the motor
    entry of the gain's ``K_prev`` (:class:`~ilc.laws.operators.Gain`).

    Parameters
    ----------
    design : dict
        Design-model parameters.
    h : float
        Controller sample period (s).
    delay : {0, 1}
        Computation delay in samples.
    q : (float, float)
        Weights on ``[theta1, omega1]``.
    r : float
        Torque weight.

    Returns
    -------
    Gain
        ``c_i = K (r_i - y_i) - K_prev c_{i-1}``: ``K`` on ``[e1, e3]`` of the
        motor row, ``K_prev`` non-zero in its motor entry only (and only with
        ``delay = 1``).
    """
    from scipy.linalg import solve_discrete_are

    Phi, Gam = _plant(design, h)
    idx = [_THETA1, _OMEGA1]
    Ad, Bd = Phi[np.ix_(idx, idx)], Gam[idx]
    Q = np.diag(np.asarray(q, float))
    if delay:
        Ad = np.block([[Ad, Bd], [np.zeros((1, 3))]])
        Bd = np.vstack([np.zeros((2, 1)), [[1.0]]])
        Q = np.block([[Q, np.zeros((2, 1))], [np.zeros((1, 2)), np.atleast_2d(float(r))]])
    R = np.atleast_2d(float(r))
    P = solve_discrete_are(Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad).reshape(-1)
    gain = np.zeros((N_INPUTS, N_STATES))
    gain[MOTOR, _THETA1], gain[MOTOR, _OMEGA1] = K[0], K[1]
    previous = np.zeros((N_INPUTS, N_INPUTS))
    if delay:
        previous[MOTOR, MOTOR] = K[2]
    return Gain(gain, K_prev=previous)


class SampledDelayedModel:
    """The trial of the hardware configuration as a lifted linear map (see the module doc).

    The controller is the runner's: ``c_i = K (r_i - y_i) - K_prev c_{i-1}``
    (motor channel).  With ``delay = 1`` the fifth state is the output
    computed at the previous sample, applied over the current step, and its
    row is ``[-K, -K_prev_motor]``; with ``delay = 0`` and a non-zero
    ``K_prev`` it is the previous output, which the new one feeds back.

    Parameters
    ----------
    design : dict
        Design-model parameters (linearised at the upright).
    h : float
        Step = controller sample period (s).
    n_steps : int
        ``N``.
    feedback : Gain
        The sampled stabiliser (motor row of ``K``, motor entry of ``K_prev``).
    delay : {0, 1}
        Controller samples between a measurement and its output.

    Attributes
    ----------
    A, B, C : ndarray
        ``z_{i+1} = A z_i + B du_i``, ``y_i = C z_i``; shapes ``(nz, nz)``,
        ``(nz, 1)``, ``(4, nz)`` with ``nz = 5`` (delay 1, or delay 0 with a
        previous-output gain) or ``4``.
    K : ndarray, shape (1, 4)
        The motor row of the feedback's ``K``.
    K_prev : float
        The motor entry of its ``K_prev``.
    n, h : int, float
    G : LinearOperator
        ``du(t_0..t_N) -> y(t_1..t_N)`` (time-major, shape ``(4 N, N + 1)``).
    """

    def __init__(self, design: dict, h: float, n_steps: int, feedback: Gain, delay: int = 1):
        if delay not in (0, 1):
            raise ConfigurationError(f"delay must be 0 or 1 samples, got {delay!r}")
        self.h, self.n, self.delay = float(h), int(n_steps), int(delay)
        Phi, Gam = _plant(design, self.h)
        K = np.asarray(feedback.K, float)[MOTOR:MOTOR + 1]
        Kc = np.asarray(getattr(feedback, "K_prev", np.zeros((N_INPUTS, N_INPUTS))),
                        float)[MOTOR:MOTOR + 1, MOTOR:MOTOR + 1]
        # z5 = c_{i-1} (with a delay: applied over [t_i, t_{i+1})), c_i = -K x_i - K_prev z5
        self.A = sampled_loop_matrix(Phi, Gam, K, 1.0, Kc, delay)
        self.B = Gam if self.A.shape[0] == N_STATES else np.vstack([Gam, np.zeros((1, 1))])
        nz = self.A.shape[0]
        self.C = np.eye(N_STATES, nz)
        self.K = K
        self.K_prev = float(Kc[0, 0])
        self.G = LinearOperator((N_STATES * self.n, self.n + 1), matvec=self._gv,
                                rmatvec=self._grv, dtype=np.float64)

    @property
    def loop_states(self) -> np.ndarray:
        """The states the controller's loop closes over: fed-back states and its own state.

        A state outside it (the free wheel's angle and speed, which ``K`` does
        not feed back) whose value does not act on the loop's states is
        driven by the loop but not part of it.
        """
        nz = self.A.shape[0]
        inside = np.zeros(nz, bool)
        inside[:N_STATES] = self.K[0] != 0
        inside[N_STATES:] = True
        # a state acting on the loop's states (a wheel friction term) belongs to it too
        scale = np.max(np.abs(self.A))
        while True:
            acting = np.any(np.abs(self.A[np.ix_(inside, ~inside)]) > 1e-12 * scale, axis=0)
            if not acting.any():
                return np.flatnonzero(inside)
            inside[np.flatnonzero(~inside)[acting]] = True

    @property
    def loop_radius(self) -> float:
        """Spectral radius of the implemented sampled loop (``< 1``: stable; gravity included).

        Over :attr:`loop_states` (the controller's ``K``, ``K_prev`` and delay
        as the runner applies them): the free wheel's double eigenvalue 1
        (its angle integrates its speed, its speed the torque) is not the
        loop's, and left in it would put the radius at 1 to round-off.
        """
        idx = self.loop_states
        return float(np.max(np.abs(np.linalg.eigvals(self.A[np.ix_(idx, idx)]))))

    def _gv(self, u):
        u = np.ravel(u)
        z = np.zeros(self.A.shape[0])
        y = np.empty((self.n, N_STATES))
        for i in range(self.n):
            z = self.A @ z + self.B[:, 0] * u[i]
            y[i] = self.C @ z
        return y.ravel()

    def _grv(self, w):
        w = np.reshape(w, (self.n, N_STATES))
        lam = np.zeros(self.A.shape[0])
        out = np.zeros(self.n + 1)
        At, Bt, Ct = self.A.T, self.B[:, 0], self.C.T
        for i in range(self.n - 1, -1, -1):
            lam = Ct @ w[i] + (At @ lam if i < self.n - 1 else 0.0)
            out[i] = Bt @ lam
        return out

    def matrix(self) -> np.ndarray:
        """``G`` as a dense ``(4 N, N + 1)`` matrix (from its Markov parameters)."""
        n = self.n
        markov = np.empty((n, N_STATES))
        Ai_B = self.B[:, 0].copy()
        for j in range(n):
            markov[j] = self.C @ Ai_B
            Ai_B = self.A @ Ai_B
        G = np.zeros((n, N_STATES, n + 1))
        for i in range(n):                  # y(t_{i+1}) from u(t_0..t_i)
            G[i, :, :i + 1] = markov[i::-1].T
        return G.reshape(N_STATES * n, n + 1)


@register_law
class HardwareNormOptimal(LearningLaw):
    """Norm-optimal ILC on the sampled, delayed, held model, Q-filtered and torque-projected.

    ``u_{k+1} = Proj(Q(u_k + beta L e_k))`` on the motor channel (module doc).

    Options (``[law]`` keys): ``q`` (weights of ``[e1, e2, e3, e4]``; the
    wheel is free, so its weights are 0 by default), ``r`` (input weight),
    ``beta`` (learning gain in (0, 1]), ``torque_headroom`` (N m kept free
    below the motor's limit for the feedback), ``q_edge`` (the Q-filter's
    edge handling, :class:`QFilter`).  The Q-filter is the ``[law]``
    table's ``q_cutoff``, ``q_order``; the torque limit and the delay come
    from the ``[hardware]`` table.

    Parameters
    ----------
    model : SampledDelayedModel
    q : sequence of 4 floats
    r : float
    beta : float
    q_filter : QFilter, optional
    torque_limit : float, optional
        The projection bound on ``|u_ff|`` (None: no projection).

    Attributes
    ----------
    feedback : Gain
        The model's stabiliser (what the runner applies).
    """

    type = "hardware-norm-optimal"
    options = {"q": [1.0, 0.0, 1e-4, 0.0], "r": 1e-9, "beta": 1.0, "torque_headroom": 0.05,
               "q_edge": "odd"}
    name = "hardware-norm-optimal"

    def __init__(self, model: SampledDelayedModel, q=(1.0, 0.0, 1e-4, 0.0), r=1e-9,
                 beta=1.0, q_filter: QFilter | None = None, torque_limit=None,
                 feedback: Gain | None = None):
        if not isinstance(model, SampledDelayedModel):
            raise ConfigurationError(f"model must be a SampledDelayedModel, got "
                                     f"{type(model).__name__}")
        self.model = model
        self.q = weights("q", q, N_STATES)
        self.r = float(number("r", r, positive=True))
        self.beta = float(number("beta", beta, positive=True))
        if self.beta > 1.0:
            raise ConfigurationError(f"beta must be in (0, 1], got {beta}")
        self.q_filter = q_filter
        self.torque_limit = None if torque_limit is None else float(torque_limit)
        self.feedback = feedback
        self._gains()

    @classmethod
    def validate_options(cls, options, actuation):
        weights("law.q", options["q"], N_STATES)
        if not np.any(np.asarray(options["q"], float)):
            raise ConfigurationError("law.q: the error weights are all zero")
        number("law.r", options["r"], positive=True)
        beta = number("law.beta", options["beta"], positive=True)
        if beta > 1.0:
            raise ConfigurationError(f"law.beta must be in (0, 1], got {beta}")
        number("law.torque_headroom", options["torque_headroom"], nonneg=True)
        choice("law.q_edge", options["q_edge"], QFilter.EDGES)

    @classmethod
    def from_problem(cls, problem):
        hw = getattr(problem, "hardware", None)
        if getattr(problem, "actuation", Actuation.MOTOR) is not Actuation.MOTOR:
            raise ConfigurationError("law.type: 'hardware-norm-optimal' is a single-motor law")
        if hw is None:
            raise ConfigurationError("law.type: 'hardware-norm-optimal' needs the [hardware] "
                                     "table enabled (hardware.enabled = true)")
        if problem.feedback is None:
            raise ConfigurationError("law.feedback: 'hardware-norm-optimal' needs the sampled "
                                     "stabiliser (feedback = 'lqr')")
        if abs(hw.sample_period - problem.step) > 1e-9 * problem.step:
            raise ConfigurationError(f"law.type: 'hardware-norm-optimal' models a controller "
                                     f"sampled every step; hardware.sample_period is "
                                     f"{hw.sample_period:g} s, the step {problem.step:g} s")
        o = problem.law.options
        model = SampledDelayedModel(problem.design, problem.step, problem.n_steps,
                                    problem.feedback, hw.delay)
        lim = max(float(hw.motor_torque_limit) - float(o["torque_headroom"]), 0.0)
        cut = problem.law.q_cutoff
        qf = None if cut is None else QFilter(cut, problem.law.q_order, edge=o["q_edge"])
        return cls(model, q=o["q"], r=o["r"], beta=o["beta"], q_filter=qf, torque_limit=lim,
                   feedback=problem.feedback)

    # -------------------------------------------------------------- the step
    def _gains(self):
        """The finite-horizon Riccati sweeps of ``min sum ||e_i - C z_i||_W^2 + r du_i^2``."""
        m = self.model
        #: the step's sweeps (``beta`` applied by the law, not the sweep)
        self.sweep = NormOptimalSweep(m.A, m.B, m.C, self.q, self.r, m.n, beta=1.0,
                                      hold_last=True)

    def step(self, e: np.ndarray) -> np.ndarray:
        """The norm-optimal change ``L e`` of the feedforward, shape ``(N + 1,)``.

        Parameters
        ----------
        e : ndarray, shape (N, 4)
            Errors at ``t_1..t_N``.

        Returns
        -------
        ndarray, shape (N + 1,)
            ``du(t_0..t_N)``; ``du(t_N) = du(t_{N-1})`` (it never acts; held
            so the Q-filter sees no step at the end).
        """
        d = np.asarray(e, float) @ self.sweep.CW.T          # C^T W e_i, (n, nz)
        return self.sweep.apply(d[:, :, None])[:, 0]

    def reset(self) -> None:
        self.projected = []

    def update(self, record: TrialRecord) -> np.ndarray:
        """``Proj(Q(u_k + beta L e_k))`` from the trial's *measured* errors.

        Parameters
        ----------
        record : TrialRecord
            The trial just run; when it carries ``measured_error`` (the rig's
            sensors, :func:`ilc.master.loop.run_ilc` with ``measure``) the law
            learns from it.

        Returns
        -------
        ndarray, shape (N+1, 2)
        """
        e = record.error if record.measured_error is None else record.measured_error
        if e.shape != (self.model.n + 1, N_STATES):
            raise ConfigurationError(f"record has {record.n_steps} steps, the model "
                                     f"{self.model.n}")
        u = np.asarray(record.u_ff, float)[:, MOTOR] + self.beta * self.step(e[1:])
        if self.q_filter is not None:
            u = self.q_filter(record.t, u[:, None])[:, 0]
        if self.torque_limit is not None:
            over = np.abs(u) > self.torque_limit
            self.projected = getattr(self, "projected", [])
            self.projected.append(int(over.sum()))
            u = np.clip(u, -self.torque_limit, self.torque_limit)
        out = np.zeros((u.size, N_INPUTS))
        out[:, MOTOR] = u
        return out

    # ------------------------------------------------------------ analysis
    def learning_operator(self) -> LinearOperator:
        """``beta L``: errors ``e(t_1..t_N)`` (4 N, time-major) to ``du(t_0..t_N)``."""
        n = self.model.n

        def mv(v):
            return self.beta * self.step(np.reshape(v, (n, N_STATES)))

        return LinearOperator((n + 1, N_STATES * n), matvec=mv, dtype=np.float64)

    def lifted_parts(self) -> LiftedParts:
        return LiftedParts(operator=self.learning_operator())

    def error_weights(self) -> np.ndarray:
        return np.sqrt(self.q)

    def iteration_matrix(self) -> np.ndarray:
        """Dense ``M = Q (I - beta L G)`` over ``u(t_0..t_N)`` (projection inactive).

        ``O(N^2)`` memory and ``N`` solves: for analysis and tests at short horizons.
        """
        n = self.model.n
        G = self.model.matrix()
        LG = np.column_stack([self.beta * self.step(G[:, j].reshape(n, N_STATES))
                              for j in range(n + 1)])
        M = np.eye(n + 1) - LG
        if self.q_filter is not None:
            M = self.q_filter.matrix(n + 1, self.model.h) @ M
        return M

    def describe(self):
        qf = "" if self.q_filter is None else f", Q {self.q_filter.cutoff:g} rad/s"
        lim = "" if self.torque_limit is None else f", |u_ff| <= {self.torque_limit:g} N m"
        return (f"hardware norm-optimal (q={self.q.tolist()}, r={self.r:g}, beta={self.beta:g}"
                f"{qf}{lim}, delay {self.model.delay})")
