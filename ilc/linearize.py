"""Linear models of the inertia wheel pendulum around the upright.

Three routes to the same Jacobian, which the convergence reports compare:

:func:`upright_model`
    Analytic Jacobian of the corrected eq. 15 (:func:`jacobian`).
:func:`linearize_fmu`
    python-control's :func:`control.linearize` applied to :func:`fmu_nlsys`,
    an :class:`control.NonlinearIOSystem` whose update function evaluates the
    plant FMU's model-exchange derivatives through fmpy.
:meth:`FMUDerivatives.jacobian`
    The FMU's own ``fmi2GetDirectionalDerivative``.

States are ``[theta1, theta2, omega1, omega2]``; inputs are
``[tau_pivot, tau_motor]`` (``actuation="both"``, the paper's fully actuated
reading) or ``[tau_motor]`` (``actuation="motor"``, the real pendulum).

The equations (corrected eq. 15), with ``I = m1 l1^2 + m2 l2^2 + i1`` and
``mgl = (m1 l1 + m2 l2) g``::

    theta1'' = (tau_pivot - tau_motor + mgl sin(theta1)) / I
    theta2'' = (-i2 tau_pivot + (I + i2) tau_motor - i2 mgl sin(theta1)) / (I i2)
"""

import numpy as np

import control

__all__ = ["PARAMETER_NAMES", "STATE_NAMES", "INPUT_NAMES", "ACTUATIONS",
           "OUTPUT_MATRICES", "plant_parameters", "derived_constants", "rhs",
           "jacobian", "input_to_acceleration", "output_matrix",
           "upright_model", "FMUDerivatives", "fmu_nlsys", "linearize_fmu",
           "compare_jacobians"]

PARAMETER_NAMES = ("m1", "m2", "l1", "l2", "i1", "i2", "g")
STATE_NAMES = ("theta1", "theta2", "omega1", "omega2")
INPUT_NAMES = ("tau_pivot", "tau_motor")
ACTUATIONS = {"both": (0, 1), "motor": (1,)}

#: named output matrices over the states [theta1, theta2, omega1, omega2]
OUTPUT_MATRICES = {
    "states": np.eye(4),
    "positions": np.hstack([np.eye(2), np.zeros((2, 2))]),
    "velocities": np.hstack([np.zeros((2, 2)), np.eye(2)]),
}


def plant_parameters(params=None):
    """Table 1 parameters as a dict, completed from the FMU where missing.

    Parameters
    ----------
    params : dict, optional
        Values for some or all of ``m1 m2 l1 l2 i1 i2 g``.  Missing ones are
        read from the plant FMU's model description
        (:func:`ilc.fmus.default_parameters`), the single source of Table 1.
        Other keys (start values, tolerances, gains) are ignored.

    Returns
    -------
    dict
        ``{name: float}`` for the seven physical parameters.
    """
    params = {} if params is None else dict(params)
    missing = [k for k in PARAMETER_NAMES if k not in params]
    if missing:
        from ilc.fmus import default_parameters

        defaults = default_parameters()
        for k in missing:
            if k not in defaults:
                raise ValueError(f"parameter {k!r} is neither given nor declared by the FMU")
            params[k] = defaults[k]
    out = {}
    for k in PARAMETER_NAMES:
        try:
            v = float(params[k])
        except (TypeError, ValueError):
            raise ValueError(f"parameter {k!r} must be a number, got {params[k]!r}") from None
        if not np.isfinite(v) or v < 0 or (v == 0 and k in ("i1", "i2")):
            raise ValueError(f"parameter {k!r} must be finite and positive, got {v!r}")
        out[k] = v
    return out


def derived_constants(params=None):
    """Total pendulum inertia ``I`` and gravity moment ``mgl``.

    Returns
    -------
    inertia, mgl, i2 : float
    """
    p = plant_parameters(params)
    inertia = p["m1"] * p["l1"] ** 2 + p["m2"] * p["l2"] ** 2 + p["i1"]
    mgl = (p["m1"] * p["l1"] + p["m2"] * p["l2"]) * p["g"]
    return inertia, mgl, p["i2"]


def _check_actuation(actuation):
    if actuation not in ACTUATIONS:
        raise ValueError(f"actuation must be one of {sorted(ACTUATIONS)}, got {actuation!r}")
    return ACTUATIONS[actuation]


def _full_input(u, actuation):
    cols = _check_actuation(actuation)
    u = np.atleast_1d(np.asarray(u, dtype=float))
    if u.shape != (len(cols),):
        raise ValueError(f"input must have {len(cols)} entries for actuation "
                         f"{actuation!r}, got shape {u.shape}")
    full = np.zeros(2)
    full[list(cols)] = u
    return full


def rhs(x, u, params=None, actuation="both"):
    """State derivative of the corrected eq. 15.

    Parameters
    ----------
    x : array_like, shape (4,)
        ``[theta1, theta2, omega1, omega2]``.
    u : array_like, shape (2,) or (1,)
        Torques for the chosen ``actuation``.
    params : dict, optional
        See :func:`plant_parameters`.
    actuation : {"both", "motor"}

    Returns
    -------
    ndarray, shape (4,)
    """
    inertia, mgl, i2 = derived_constants(params)
    x = np.asarray(x, dtype=float)
    tp, tm = _full_input(u, actuation)
    s = np.sin(x[0])
    return np.array([x[2], x[3], (tp - tm + mgl * s) / inertia,
                     (-i2 * tp + (inertia + i2) * tm - i2 * mgl * s) / (inertia * i2)])


def input_to_acceleration(params=None, actuation="both"):
    """Input-to-acceleration matrix ``CB`` for velocity outputs.

    This is the first Markov parameter of the map from torques to
    ``[omega1, omega2]`` (relative degree one), i.e. the lower half of ``B``.

    Returns
    -------
    ndarray, shape (2, 2) or (2, 1)
    """
    cols = list(_check_actuation(actuation))
    inertia, _, i2 = derived_constants(params)
    full = np.array([[1.0 / inertia, -1.0 / inertia],
                     [-1.0 / inertia, (inertia + i2) / (inertia * i2)]])
    return full[:, cols]


def jacobian(params=None, x=None, actuation="both"):
    """Analytic Jacobians ``A = df/dx`` and ``B = df/du`` of eq. 15.

    Parameters
    ----------
    params : dict, optional
        See :func:`plant_parameters`.
    x : array_like, shape (4,), optional
        Operating point (default: the upright, all zeros).  ``B`` does not
        depend on it.
    actuation : {"both", "motor"}

    Returns
    -------
    A : ndarray, shape (4, 4)
    B : ndarray, shape (4, 2) or (4, 1)
    """
    _check_actuation(actuation)
    inertia, mgl, _ = derived_constants(params)
    x = np.zeros(4) if x is None else np.asarray(x, dtype=float)
    if x.shape != (4,):
        raise ValueError(f"x must have 4 entries, got shape {x.shape}")
    a = mgl * np.cos(x[0]) / inertia
    A = np.array([[0.0, 0, 1, 0], [0, 0, 0, 1], [a, 0, 0, 0], [-a, 0, 0, 0]])
    B = np.vstack([np.zeros((2, len(ACTUATIONS[actuation]))),
                   input_to_acceleration(params, actuation)])
    return A, B


def output_matrix(outputs="states"):
    """Output matrix: a name from :data:`OUTPUT_MATRICES` or an array (p, 4)."""
    if isinstance(outputs, str):
        if outputs not in OUTPUT_MATRICES:
            raise ValueError(f"outputs must be one of {sorted(OUTPUT_MATRICES)} "
                             f"or a (p, 4) array, got {outputs!r}")
        return OUTPUT_MATRICES[outputs].copy()
    C = np.atleast_2d(np.asarray(outputs, dtype=float))
    if C.ndim != 2 or C.shape[1] != 4:
        raise ValueError(f"outputs matrix must have 4 columns, got shape {C.shape}")
    return C


def _output_names(outputs, C):
    if isinstance(outputs, str):
        return {"states": list(STATE_NAMES), "positions": list(STATE_NAMES[:2]),
                "velocities": list(STATE_NAMES[2:])}[outputs]
    return [f"y[{i}]" for i in range(C.shape[0])]


def upright_model(params=None, actuation="both", outputs="states"):
    """Linear model of the pendulum at the upright from the analytic Jacobian.

    Parameters
    ----------
    params : dict, optional
        Table 1 parameters (default: read from the plant FMU, see
        :func:`plant_parameters`).
    actuation : {"both", "motor"}
        ``"both"``: inputs ``[tau_pivot, tau_motor]`` (the paper's 2x2 gains);
        ``"motor"``: input ``[tau_motor]`` only (the real pendulum).
    outputs : {"states", "velocities", "positions"} or array_like (p, 4)
        Output matrix ``C`` (default identity, ``D = 0``).

    Returns
    -------
    control.StateSpace
        Continuous-time model with named states, inputs and outputs.

    Examples
    --------
    >>> sys = upright_model({"m1": 3.3081, "m2": 0.33081, "l1": 0.06,
    ...                      "l2": 0.044, "i1": 0.03146, "i2": 0.00041,
    ...                      "g": 9.81})
    >>> sorted(round(float(p.real), 2) for p in sys.poles())
    [-6.89, 0.0, 0.0, 6.89]
    """
    A, B = jacobian(params, actuation=actuation)
    C = output_matrix(outputs)
    D = np.zeros((C.shape[0], B.shape[1]))
    inputs = [INPUT_NAMES[i] for i in ACTUATIONS[actuation]]
    return control.ss(A, B, C, D, states=list(STATE_NAMES), inputs=inputs,
                      outputs=_output_names(outputs, C), name=f"iwip_upright_{actuation}")


class FMUDerivatives:
    """Model-exchange access to the plant FMU's right-hand side.

    Instantiates the FMU once (``instantiate``, ``setupExperiment``,
    initialisation mode, continuous-time mode) and then evaluates
    ``f(x, u)`` with ``setTime``, ``setContinuousStates``, ``setReal`` and
    ``getDerivatives``.  Use as a context manager or call :meth:`close`.

    Parameters
    ----------
    fmu : str or Path, optional
        Plant FMU (default :func:`ilc.fmus.fmu_path`).
    params : dict, optional
        Parameter values to set before initialisation (any FMU parameter).
    """

    def __init__(self, fmu=None, params=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Model

        from ilc.fmus import PLANT, fmu_path

        self.fmu = str(fmu if fmu is not None else fmu_path(PLANT))
        md = read_model_description(self.fmu)
        if md.modelExchange is None:
            raise ValueError(f"{self.fmu} does not support model exchange")
        self.model_description = md
        self._vr = {v.name: v.valueReference for v in md.modelVariables}
        for name in STATE_NAMES + INPUT_NAMES:
            if name not in self._vr:
                raise ValueError(f"FMU {self.fmu} has no variable {name!r}")
        self.state_names = [d.variable.derivative.name for d in md.derivatives]
        if self.state_names != list(STATE_NAMES):
            raise ValueError(f"FMU states are {self.state_names}, expected {list(STATE_NAMES)}")
        self._deriv_vr = [d.variable.valueReference for d in md.derivatives]
        self._state_vr = [self._vr[n] for n in STATE_NAMES]
        self._input_vr = [self._vr[n] for n in INPUT_NAMES]
        self.provides_directional_derivative = bool(
            md.modelExchange.providesDirectionalDerivative)
        self._unzip = extract(self.fmu)
        self._model = FMU2Model(guid=md.guid, unzipDirectory=self._unzip,
                                modelIdentifier=md.modelExchange.modelIdentifier,
                                instanceName="linearize")
        m = self._model
        m.instantiate()
        m.setupExperiment(startTime=0.0)
        for name, value in (params or {}).items():
            if name not in self._vr:
                raise ValueError(f"FMU {self.fmu} has no parameter {name!r}")
            m.setReal([self._vr[name]], [float(value)])
        m.enterInitializationMode()
        m.exitInitializationMode()
        m.enterContinuousTimeMode()
        self._closed = False

    def derivatives(self, x, u, t=0.0):
        """``f(x, u)`` from ``fmi2GetDerivatives`` (``u`` = both torques)."""
        import ctypes

        m = self._model
        m.setTime(float(t))
        m.setContinuousStates((ctypes.c_double * 4)(*np.asarray(x, dtype=float).ravel()), 4)
        m.setReal(self._input_vr, [float(v) for v in u])
        dx = (ctypes.c_double * 4)()
        m.getDerivatives(dx, 4)
        return np.array(dx[:])

    def jacobian(self, x=None, u=None, t=0.0):
        """``A`` and ``B`` (both torques) from ``fmi2GetDirectionalDerivative``."""
        if not self.provides_directional_derivative:
            raise ValueError(f"{self.fmu} does not provide directional derivatives")
        x = np.zeros(4) if x is None else x
        u = np.zeros(2) if u is None else u
        self.derivatives(x, u, t)  # sets the operating point
        known = self._state_vr + self._input_vr
        J = np.zeros((4, len(known)))
        for j in range(len(known)):
            seed = np.zeros(len(known))
            seed[j] = 1.0
            J[:, j] = self._model.getDirectionalDerivative(self._deriv_vr, known, list(seed))
        return J[:, :4], J[:, 4:]

    def close(self):
        """Free the FMU instance and its extracted files."""
        if not self._closed:
            import shutil

            self._closed = True
            try:
                self._model.terminate()
                self._model.freeInstance()
            finally:
                shutil.rmtree(self._unzip, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def fmu_nlsys(fmu=None, params=None, actuation="both", outputs="states"):
    """Nonlinear I/O system whose update function is the FMU's ``getDerivatives``.

    Parameters
    ----------
    fmu : str or Path, optional
        Plant FMU (default :func:`ilc.fmus.fmu_path`).
    params : dict, optional
        FMU parameter values set before initialisation.
    actuation : {"both", "motor"}
        For ``"motor"`` the pivot torque is held at zero.
    outputs : see :func:`upright_model`

    Returns
    -------
    control.NonlinearIOSystem
        With attribute ``fmu_model`` (the :class:`FMUDerivatives` it uses).
    """
    cols = list(_check_actuation(actuation))
    C = output_matrix(outputs)
    model = FMUDerivatives(fmu, params)

    def updfcn(t, x, u, p):
        return model.derivatives(x, _full_input(u, actuation), t)

    def outfcn(t, x, u, p):
        return C @ np.asarray(x, dtype=float)

    sys = control.nlsys(updfcn, outfcn, states=list(STATE_NAMES),
                        inputs=[INPUT_NAMES[i] for i in cols],
                        outputs=_output_names(outputs, C), name=f"iwip_fmu_{actuation}")
    sys.fmu_model = model
    return sys


def linearize_fmu(fmu=None, params=None, actuation="both", outputs="states",
                  x0=None, u0=None, eps=1e-6):
    """Linearise the plant FMU with :func:`control.linearize`.

    Parameters
    ----------
    fmu, params, actuation, outputs
        See :func:`fmu_nlsys`.
    x0 : array_like, shape (4,), optional
        Operating point (default: the upright).
    u0 : array_like, optional
        Operating input (default zero).
    eps : float
        Finite-difference step of :func:`control.linearize`.

    Returns
    -------
    control.StateSpace
    """
    sys = fmu_nlsys(fmu, params, actuation, outputs)
    try:
        x0 = np.zeros(4) if x0 is None else np.asarray(x0, dtype=float)
        u0 = np.zeros(sys.ninputs) if u0 is None else np.asarray(u0, dtype=float)
        lin = control.linearize(sys, x0, u0, eps=eps, copy_names=True)
    finally:
        sys.fmu_model.close()
    return lin


def _rel_err(X, Y):
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    scale = max(np.abs(Y).max(), np.finfo(float).tiny)
    return float(np.abs(X - Y).max() / scale)


def compare_jacobians(fmu=None, params=None, actuation="both"):
    """Compare the analytic, ``control.linearize`` and directional Jacobians.

    Parameters
    ----------
    fmu : str or Path, optional
        Plant FMU.
    params : dict, optional
        Parameter values; the FMU is set to these and the analytic model uses
        them (missing ones from the FMU's defaults).
    actuation : {"both", "motor"}

    Returns
    -------
    dict
        ``A``/``B`` of each route (keys ``analytic``, ``linearize``,
        ``directional``) and relative max-abs differences
        ``err_linearize``, ``err_directional`` (each against the analytic
        Jacobian, relative to its largest entry, for A and B separately).
    """
    p = plant_parameters(params)
    cols = list(_check_actuation(actuation))
    A0, B0 = jacobian(p, actuation=actuation)
    lin = linearize_fmu(fmu, p, actuation)
    with FMUDerivatives(fmu, p) as model:
        Ad, Bd = model.jacobian()
    Bd = Bd[:, cols]
    return {
        "analytic": (A0, B0), "linearize": (lin.A, lin.B), "directional": (Ad, Bd),
        "err_linearize": {"A": _rel_err(lin.A, A0), "B": _rel_err(lin.B, B0)},
        "err_directional": {"A": _rel_err(Ad, A0), "B": _rel_err(Bd, B0)},
    }
