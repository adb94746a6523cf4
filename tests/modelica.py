"""The Modelica models in ``models/`` compiled with pymoca, as numerical functions.

The Modelica package ``InertiaWheelPendulum`` (``models/``) states the
pendulum in Lagrange form, independently of the FMU's C code.  This module
compiles its classes with pymoca's CasADi backend and evaluates the state
derivatives, so that they can be compared with the FMUs' model-exchange
derivatives.

Variables are named as in the FMU: in ``ClosedLoop`` the plant is a
component, so its Modelica names carry the prefix ``plant.``
(``plant.m1``, ``plant.theta1``), which the FMU does not have.
"""

from pathlib import Path

import numpy as np

from ilc.fmi.build import REPO_ROOT
from ilc.plant import CLOSED_LOOP, PLANT

MODELS_DIR = REPO_ROOT / "models"
MODELICA_PACKAGE = "InertiaWheelPendulum"
MODELICA_CLASSES = {
    PLANT: f"{MODELICA_PACKAGE}.Plant",
    CLOSED_LOOP: f"{MODELICA_PACKAGE}.ClosedLoop",
}
PLANT_COMPONENT_PREFIX = "plant."

# Default pymoca options, plus: bind the derived parameters (I, mgl) into
# the equations so that the residual depends on the Table 1 parameters only.
COMPILER_OPTIONS = {"replace_parameter_expressions": True}


def modelica_class(name):
    """Modelica class name of the FMU called ``name`` (e.g. ``InertiaWheelPendulum.Plant``)."""
    if name not in MODELICA_CLASSES:
        raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELICA_CLASSES)}")
    return MODELICA_CLASSES[name]


def fmu_variable_name(modelica_name):
    """FMU name of a flattened Modelica variable: ``plant.m1`` -> ``m1``."""
    if modelica_name.startswith(PLANT_COMPONENT_PREFIX):
        return modelica_name[len(PLANT_COMPONENT_PREFIX):]
    return modelica_name


def compile_model(name=PLANT, models_dir=MODELS_DIR):
    """Compile one Modelica class with pymoca's CasADi backend.

    Parameters
    ----------
    name : str
        FMU name, ``ilc.plant.PLANT`` or ``ilc.plant.CLOSED_LOOP``.
    models_dir : path-like
        Folder holding the Modelica package.

    Returns
    -------
    pymoca.backends.casadi.model.Model
        Flattened model: states, derivatives, algebraic states, inputs,
        parameters and the residual equations as CasADi ``MX``.
    """
    from pymoca.backends.casadi.api import transfer_model

    class_name = modelica_class(name)
    models_dir = Path(models_dir)
    if not models_dir.is_dir():
        raise FileNotFoundError(f"Modelica folder not found: {models_dir}")
    return transfer_model(str(models_dir), class_name, dict(COMPILER_OPTIONS))


def _names(variables):
    return [fmu_variable_name(v.symbol.name()) for v in variables]


def state_names(model):
    """FMU names of the continuous states of a compiled model, in pymoca's order."""
    return _names(model.states)


def input_names(model):
    """FMU names of the inputs of a compiled model."""
    return _names(model.inputs)


def parameter_defaults(model):
    """Default values of the parameters of a compiled model.

    Returns
    -------
    dict
        ``{FMU parameter name: float}``.

    Raises
    ------
    ValueError
        If a default is not a number (a binding pymoca left symbolic).
    """
    defaults = {}
    for p in model.parameters:
        name = fmu_variable_name(p.symbol.name())
        try:
            defaults[name] = float(p.value)
        except (TypeError, ValueError, NotImplementedError, RuntimeError):
            raise ValueError(f"parameter {name} has no numeric default: {p.value}") from None
    return defaults


def variable_units(name=PLANT, models_dir=MODELS_DIR):
    """Units declared in the Modelica model, read from pymoca's flattened tree.

    Returns
    -------
    dict
        ``{FMU variable name: unit string}`` for every variable with a unit,
        except the plant's internal connections in ``ClosedLoop``
        (``plant.tau_pivot`` would clash with the output ``tau_pivot``).
    """
    from pymoca import ast, parser, tree

    class_name = modelica_class(name)
    root = None
    for path in sorted(Path(models_dir).rglob("*.mo")):
        parsed = parser.parse(path.read_text(encoding="utf-8"))
        if root is None:
            root = parsed
        else:
            root.extend(parsed)
    if root is None:
        raise FileNotFoundError(f"no Modelica files in {models_dir}")
    flat = tree.flatten(root, ast.ComponentRef.from_string(class_name))
    units = {}
    for symbol in flat.classes[class_name].symbols.values():
        unit = getattr(symbol.unit, "value", None)
        fmu_name = fmu_variable_name(symbol.name)
        if unit is None or (fmu_name != symbol.name and fmu_name in units):
            continue
        units.setdefault(fmu_name, unit)
    return units


def derivative_function(model):
    """Numerical state-derivative function of a compiled model.

    The DAE residual ``F(t, x, der(x), y, u, p) = 0`` of the models is
    affine in the unknowns ``z = (der(x), y)`` (state derivatives and
    algebraic variables), so ``z = -J^-1 F(t, x, 0, 0, u, p)`` with
    ``J = dF/dz`` -- one linear solve, no iteration.

    Parameters
    ----------
    model : pymoca.backends.casadi.model.Model
        Result of :func:`compile_model`.

    Returns
    -------
    callable
        ``derivatives(time, states, inputs, parameters)`` returning the state
        derivatives as a float array in the order of :func:`state_names`.
        ``states`` is a sequence in that order, ``inputs`` and
        ``parameters`` are dicts keyed by FMU name; missing inputs are 0,
        missing parameters take their defaults.

    Raises
    ------
    ValueError
        If the residual has free symbols, is not square or not affine in ``z``.
    """
    import casadi as ca

    def stack(variables):
        return ca.vertcat(*[v.symbol for v in variables]) if variables else ca.MX(0, 1)

    t = model.time
    x, u, p = stack(model.states), stack(model.inputs), stack(model.parameters)
    z = ca.vertcat(stack(model.der_states), stack(model.alg_states))
    residual = ca.vertcat(*model.equations)
    if residual.numel() != z.numel():
        raise ValueError(f"{residual.numel()} equations for {z.numel()} unknowns")
    known = {s.name() for s in ca.symvar(ca.vertcat(t, x, u, p, z))}
    free = sorted({s.name() for s in ca.symvar(residual)} - known)
    if free:
        raise ValueError(f"residual depends on unbound symbols: {', '.join(free)}")
    jac = ca.jacobian(residual, z)
    if ca.depends_on(jac, z):
        raise ValueError("residual is not affine in the state derivatives and algebraic variables")
    offset = ca.substitute(residual, z, ca.DM.zeros(z.shape))
    affine_parts = ca.Function("affine_residual", [t, x, u, p], [jac, offset])

    n_states = len(model.states)
    inputs_order = input_names(model)
    parameters_order = [fmu_variable_name(v.symbol.name()) for v in model.parameters]
    defaults = parameter_defaults(model)

    def derivatives(time, states, inputs=None, parameters=None):
        inputs = dict(inputs or {})
        parameters = dict(parameters or {})
        unknown = (set(inputs) - set(inputs_order)) | (set(parameters) - set(parameters_order))
        if unknown:
            raise ValueError(f"unknown inputs/parameters: {', '.join(sorted(unknown))}")
        states = np.asarray(states, dtype=float).reshape(-1)
        if states.size != n_states:
            raise ValueError(f"expected {n_states} states, got {states.size}")
        u_value = [float(inputs.get(n, 0.0)) for n in inputs_order]
        p_value = [float(parameters.get(n, defaults[n])) for n in parameters_order]
        jac_value, offset_value = affine_parts(float(time), states, u_value, p_value)
        solution = np.linalg.solve(np.asarray(jac_value), -np.asarray(offset_value).reshape(-1))
        return solution[:n_states]

    return derivatives
