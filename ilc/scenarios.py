"""The paper's three scenarios and the single-motor configurations.

Paper (section 4), the fully actuated reading: ``tau_pivot`` and
``tau_motor`` both actuated with the 2x2 gains ``Kd = 400 I``,
``Kp = 80 I``, ``n = 0.8``; track ``theta1 = sin 3t``, ``theta2 = cos 3t``
(eq. 16-17) from ``x0 = [0, 1, 3, 0]`` for ``T = 3 s``, 20 trials.

=================  ==========================================  =========
key                law                                         eq.
=================  ==========================================  =========
``d-type``         ``u_{k+1} = u_k + Kd de_{k+1}/dt``          8
``pd-type``        ``u_{k+1} = u_k + Kp e_{k+1} + Kd de/dt``   9
``exp-d-type``     ``u_{k+1} = u_k + exp(n t) Kd de/dt``       10
=================  ==========================================  =========

The current-cycle term of these gains has a pole near -9.8e5 rad/s: it
runs continuously inside the ClosedLoop FMU (``placement="fmu"``); the
stored input of the next trial is the applied torque the FMU reports.

Single motor, the real pendulum: only ``tau_motor``; ``theta1`` tracks
``0.2 sin 3t`` with the wheel free; the stabilising current-cycle loop on
``[theta1, omega1]`` is an LQR design on the upright linearisation
(:func:`ilc.linearize.upright_model`) of the *design* model; the FMU's
inertias are 10 % off the design model.  Target: ``|theta1 error| <= 1e-4
rad`` (and ``|omega1 error| <= 1e-3 rad/s``) within 10 trials.  Two
placements of the loop:

``single-motor`` (``placement="master"``)
    ``dlqr`` on the zero-order-hold discretisation at the communication
    step, sampled and held by the master (a digital controller).
``single-motor-fmu`` (``placement="fmu"``)
    Continuous ``lqr``, run inside the ClosedLoop FMU's integrator through
    its cross-coupling gains ``Kp21``, ``Kd21`` (motor torque from the
    pendulum's errors); the pivot torque input carries the disturbance.
"""

import numpy as np

from .experiment import DisturbanceConfig, Experiment, LawConfig, ReferenceConfig

__all__ = ["PAPER_SCENARIOS", "PAPER_TABLE2", "SINGLE_MOTOR", "paper_experiment",
           "single_motor_experiment", "reference", "initial_state", "disturbance_signal",
           "single_motor_lqr", "single_motor_poles", "pendulum_model", "scenario",
           "SCENARIOS"]

#: Table 2 of the paper: max |Error 1..4| (rad, rad, rad/s, rad/s)
PAPER_TABLE2 = {
    "d-type": (2.21e-3, 3.66e-3, 3.11e-3, 7.14e-3),
    "pd-type": (2e-3, 2.79e-3, 3.15e-3, 7.73e-3),
    "exp-d-type": (14.8e-3, 3.64e-3, 2.1e-3, 7.13e-3),
}

PAPER_SCENARIOS = {
    "d-type": ("Scenario 1: D-type closed-loop ILC (eq. 8)",
               dict(Kp=0.0, Kd=400.0, rate=0.0)),
    "pd-type": ("Scenario 2: PD-type closed-loop ILC (eq. 9)",
                dict(Kp=80.0, Kd=400.0, rate=0.0)),
    "exp-d-type": ("Scenario 3: exponential variable gain D-type closed-loop ILC (eq. 10)",
                   dict(Kp=0.0, Kd=400.0, rate=0.8)),
}

#: single-motor configurations: key -> (title, overrides)
SINGLE_MOTOR = {
    "single-motor": ("Single motor: current-cycle ILC with a dlqr loop in the master, 10 % "
                     "inertia mismatch", {}),
    "single-motor-fmu": ("Single motor: current-cycle ILC with a continuous LQR loop inside "
                         "the ClosedLoop FMU, 10 % inertia mismatch", dict(placement="fmu")),
    "single-motor-repeating": ("Single motor with a repeating pivot disturbance",
                               dict(disturbance=dict(kind="repeating"))),
    "single-motor-varying": ("Single motor with a pivot disturbance changing every trial",
                             dict(disturbance=dict(kind="varying"))),
    "single-motor-previous": ("Single motor: previous-cycle PD-type ILC over the dlqr "
                              "stabiliser", dict(law=dict(type="previous"))),
}


def paper_experiment(key, **changes):
    """The paper scenario ``key`` (see :data:`PAPER_SCENARIOS`) as an :class:`Experiment`."""
    if key not in PAPER_SCENARIOS:
        raise ValueError(f"unknown paper scenario {key!r}; known: {', '.join(PAPER_SCENARIOS)}")
    _, gains = PAPER_SCENARIOS[key]
    exp = Experiment(name=key, configuration="fully-actuated",
                     law=LawConfig(type="current", feedback="pd", **gains),
                     trials=20, horizon=3.0, step=1e-3, placement="fmu",
                     reference=ReferenceConfig(kind="paper"))
    return exp.replace(**changes) if changes else exp


def single_motor_experiment(key="single-motor", **changes):
    """A single-motor configuration (see :data:`SINGLE_MOTOR`) as an :class:`Experiment`."""
    if key not in SINGLE_MOTOR:
        raise ValueError(f"unknown single-motor configuration {key!r}; known: "
                         f"{', '.join(SINGLE_MOTOR)}")
    law = LawConfig(type="current", feedback="lqr", Kp=0.0, Kd=0.0,
                    lqr_q=[1e4, 1.0], lqr_r=1e-2,
                    learn_Kp=[[0.0, 0.0], [-800.0, 0.0]],
                    learn_Kd=[[0.0, 0.0], [-10.0, 0.0]], shift=1)
    exp = Experiment(name=key, configuration="single-motor", law=law, trials=10,
                     horizon=3.0, step=1e-3, placement="master", target=[1e-4, 1e-3],
                     mismatch={"i1": 1.1, "i2": 1.1},
                     reference=ReferenceConfig(kind="sine", amplitude=0.2, frequency=3.0),
                     disturbance=DisturbanceConfig(kind="none", amplitude=0.05,
                                                   frequency=5.0))
    overrides = {k: dict(v) if isinstance(v, dict) else v
                 for k, v in SINGLE_MOTOR[key][1].items()}
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(overrides.get(k), dict):
            overrides[k].update(v)
        else:
            overrides[k] = v
    return exp.replace(**overrides) if overrides else exp


SCENARIOS = {**{k: v[0] for k, v in PAPER_SCENARIOS.items()},
             **{k: v[0] for k, v in SINGLE_MOTOR.items()}}


def scenario(key, **changes):
    """Any named scenario (paper or single-motor) as an :class:`Experiment`."""
    if key in PAPER_SCENARIOS:
        return paper_experiment(key, **changes)
    if key in SINGLE_MOTOR:
        return single_motor_experiment(key, **changes)
    raise ValueError(f"unknown scenario {key!r}; known: {', '.join(SCENARIOS)}")


# ------------------------------------------------------------------ signals
def reference(exp, t, design=None):
    """Reference outputs ``[theta1, theta2, omega1, omega2]`` on the grid ``t``.

    Parameters
    ----------
    exp : Experiment
    t : ndarray, shape (N+1,)
    design : dict, optional
        Design-model parameters (for the wheel reference of ``sine``).

    Returns
    -------
    ndarray, shape (N+1, 4)
    """
    t = np.asarray(t, dtype=float)
    ref = exp.reference
    if ref.kind == "paper":
        return np.column_stack([np.sin(3 * t), np.cos(3 * t), 3 * np.cos(3 * t),
                                -3 * np.sin(3 * t)])
    a, w = ref.amplitude, ref.frequency
    th1 = a * np.sin(w * t)
    om1 = a * w * np.cos(w * t)
    th2, om2 = _free_wheel(t, th1, om1, design or exp.design_parameters())
    return np.column_stack([th1, th2, om1, om2])


def _free_wheel(t, th1, om1, design):
    """Wheel trajectory of the design model when theta1 follows (th1, om1), tau_pivot = 0.

    From eq. 15 with ``tau_motor = mgl sin(theta1) - I theta1''``:
    ``theta2'' = (mgl sin(theta1) - (I + i2) theta1'') / i2``, wheel at rest at t = 0.
    """
    from scipy.integrate import cumulative_trapezoid

    from .linearize import derived_constants

    inertia, mgl, i2 = derived_constants(design)
    gravity = cumulative_trapezoid(mgl * np.sin(th1) / i2, t, initial=0.0)
    om2 = gravity - (inertia + i2) / i2 * (om1 - om1[0])
    th2 = cumulative_trapezoid(om2, t, initial=0.0)
    return th2, om2


def initial_state(y_ref):
    """The reference's initial state (ILC needs the same x0 every trial)."""
    return np.asarray(y_ref[0], dtype=float).copy()


def disturbance_signal(exp, t):
    """Disturbance torque (None, an (N+1, 2) array, or a callable ``trial -> array``)."""
    d = exp.disturbance
    if d.kind == "none":
        return None
    t = np.asarray(t, dtype=float)

    def signal(amplitude, phase):
        out = np.zeros((t.size, 2))
        out[:, 0] = amplitude * np.sin(d.frequency * t + phase)
        return out

    if d.kind == "repeating":
        return signal(d.amplitude, d.phase)

    def varying(trial):
        rng = np.random.default_rng([d.seed, trial])
        amp = d.amplitude * (1.0 + d.variation * rng.standard_normal())
        return signal(amp, d.phase + rng.uniform(0, 2 * np.pi))

    return varying


def single_motor_lqr(design, step=None, q=(1e4, 1.0), r=1e-2):
    """Stabilising motor feedback on ``[theta1, omega1]`` by LQR.

    Designed on the pendulum part (states ``theta1, omega1``) of the
    upright linearisation (:func:`ilc.linearize.upright_model`) of the
    design model with the motor as input; the wheel is left free (it is a
    cyclic coordinate).  Minimises ``int (e' Q e + r u^2) dt`` (``lqr``) or
    its sum over the samples (``dlqr``), ``Q = diag(q)``.

    Parameters
    ----------
    design : dict
        Design-model parameters.
    step : float or None
        Sampling period of the loop.  A float: ``dlqr`` on the zero-order-hold
        discretisation at ``step`` (the digital loop in the master,
        ``placement="master"``); None: continuous ``lqr`` (the loop runs
        continuously inside the ClosedLoop FMU, ``placement="fmu"``).
    q : (float, float)
        State weights on ``[theta1, omega1]``.
    r : float
        Motor torque weight.

    Returns
    -------
    Gain
        ``tau_motor = K (x_ref - x)`` with ``K`` on ``[e1, e3]`` (the
        ClosedLoop FMU's ``Kp21``, ``Kd21``); the pivot row is zero.
    """
    import control

    from .laws import Gain

    A, B = pendulum_model(design)
    Q, R = np.diag(np.asarray(q, float)), np.atleast_2d(float(r))
    if step is None:
        K, _, _ = control.lqr(A, B, Q, R)
    else:
        dsys = control.c2d(control.ss(A, B, np.eye(2), 0), step, method="zoh")
        K, _, _ = control.dlqr(dsys.A, dsys.B, Q, R)
    K = np.asarray(K).reshape(-1)
    gain = np.zeros((2, 4))
    gain[1, 0], gain[1, 2] = K
    return Gain(gain)


def pendulum_model(params):
    """``(A, B)`` of the pendulum states ``[theta1, omega1]`` from ``tau_motor``.

    The ``theta1, omega1`` block of the upright linearisation with the motor
    as the only input (the wheel angle and speed do not act on the pendulum).
    """
    from .linearize import upright_model

    sys = upright_model(params, actuation="motor")
    idx = [0, 2]
    return np.asarray(sys.A)[np.ix_(idx, idx)], np.asarray(sys.B)[idx, :]


def single_motor_poles(params, gain, step=None):
    """Closed-loop poles of the pendulum under the single-motor stabiliser.

    Parameters
    ----------
    params : dict
        Plant parameters (the design model, or the FMU's mismatched ones).
    gain : Gain
        The stabiliser (:func:`single_motor_lqr`).
    step : float or None
        None: the continuous loop's poles ``eig(A - B K)`` (rad/s); a float:
        the loop held over ``step`` (zero-order hold), given as the
        equivalent continuous poles ``log(z) / step``.

    Returns
    -------
    ndarray, shape (2,)
    """
    import control

    A, B = pendulum_model(params)
    K = gain.K[1:, [0, 2]]
    if step is None:
        return np.linalg.eigvals(A - B @ K)
    dsys = control.c2d(control.ss(A, B, np.eye(2), 0), step, method="zoh")
    z = np.linalg.eigvals(np.asarray(dsys.A) - np.asarray(dsys.B) @ K)
    return np.log(z.astype(complex)) / step
