"""Cross-check of the Modelica package (models/, compiled by pymoca) against the FMUs.

The Modelica models state the dynamics in Lagrange (mass-matrix) form; the
FMUs implement the solved equations in C.  At random states, inputs,
parameters and times the two must give the same state derivatives to
within rounding: per element ``|a - b| <= 1e-12 * max(1, |b|)``
(``a`` Modelica, ``b`` FMU model exchange).
"""

import shutil

import modelica
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model, fmi2Real

from ilc.fmi import fmu_path
from ilc.plant import CLOSED_LOOP, PLANT

MODELS = (PLANT, CLOSED_LOOP)
RELATIVE_TOLERANCE = 1e-12
SAMPLES_PER_MODEL = 120
# FMU parameters with no Modelica counterpart: the co-simulation integrator's
# tolerance is a solver setting, not part of the physics.
FMU_ONLY_PARAMETERS = {"rel_tolerance"}
# Modelica parameters the FMU does not expose: final derived parameters.
MODELICA_ONLY_PARAMETERS = {"I", "mgl"}
PERTURBED_PARAMETERS = ("m1", "m2", "l1", "l2", "i1", "i2")


@pytest.fixture(scope="module")
def compiled():
    return {name: modelica.compile_model(name) for name in MODELS}


@pytest.fixture(scope="module")
def descriptions():
    return {name: read_model_description(str(fmu_path(name))) for name in MODELS}


def fmu_real_parameters(description):
    return {v.name: float(v.start) for v in description.modelVariables
            if v.causality == "parameter" and v.type == "Real"}


def fmu_state_names(description):
    return [d.variable.derivative.name for d in description.derivatives]


class ModelExchangeInstance:
    """A model-exchange instance of one FMU that evaluates derivatives at given points."""

    def __init__(self, name):
        path = fmu_path(name)
        self.description = read_model_description(str(path))
        self.unzip_dir = extract(str(path))
        self.refs = {v.name: v.valueReference for v in self.description.modelVariables}
        self.states = fmu_state_names(self.description)
        self.fmu = FMU2Model(guid=self.description.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.description.modelExchange.modelIdentifier,
                             instanceName="modelica_cross_check")
        self.fmu.instantiate()

    def derivatives(self, time, states, inputs, parameters):
        """State derivatives in the order of ``self.states`` (states given in that order)."""
        fmu = self.fmu
        fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        fmu.setReal([self.refs[n] for n in parameters], list(parameters.values()))
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.enterContinuousTimeMode()
        fmu.setTime(time)
        n = len(self.states)
        x = (fmi2Real * n)(*states)
        fmu.setContinuousStates(x, n)
        fmu.setReal([self.refs[k] for k in inputs], list(inputs.values()))
        dx = (fmi2Real * n)()
        fmu.getDerivatives(dx, n)
        return np.array(dx[:])

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzip_dir, ignore_errors=True)


def random_point(rng, name, defaults, inputs):
    """Random (time, states, inputs, parameters); states as a dict by name."""
    parameters = dict(defaults)
    for p in PERTURBED_PARAMETERS:
        parameters[p] *= rng.uniform(0.5, 1.5)
    parameters["g"] *= rng.uniform(0.9, 1.1)
    for p in ("theta1_start", "theta2_start", "omega1_start", "omega2_start"):
        parameters[p] = rng.uniform(-1.0, 1.0)
    if name == CLOSED_LOOP:
        parameters.update(Kp1=rng.uniform(-50, 200), Kd1=rng.uniform(-5, 20),
                          Kp2=rng.uniform(-1, 5), Kd2=rng.uniform(-0.1, 0.5),
                          Kp12=rng.uniform(-5, 5), Kd12=rng.uniform(-0.5, 0.5),
                          Kp21=rng.uniform(-50, 50), Kd21=rng.uniform(-5, 5),
                          gain_rate=rng.uniform(-1.0, 1.0))
    states = {"theta1": rng.uniform(-np.pi, np.pi), "theta2": rng.uniform(-50, 50),
              "omega1": rng.uniform(-10, 10), "omega2": rng.uniform(-300, 300)}
    scale = {"tau_pivot": 2.0, "tau_motor": 1.0, "u_ff_pivot": 2.0, "u_ff_motor": 1.0,
             "theta1_ref": np.pi, "theta2_ref": 50.0, "omega1_ref": 10.0, "omega2_ref": 300.0}
    input_values = {n: rng.uniform(-1, 1) * scale[n] for n in inputs}
    return rng.uniform(0.0, 3.0), states, input_values, parameters


@pytest.mark.fmu
@pytest.mark.parametrize("name", MODELS)
def test_modelica_derivatives_match_fmu_model_exchange(name, compiled):
    model = compiled[name]
    derivatives = modelica.derivative_function(model)
    modelica_states = modelica.state_names(model)
    inputs = modelica.input_names(model)
    defaults = modelica.parameter_defaults(model)
    rng = np.random.default_rng(20240601 + MODELS.index(name))
    instance = ModelExchangeInstance(name)
    try:
        assert sorted(instance.states) == sorted(modelica_states)
        assert set(inputs) == {v.name for v in instance.description.modelVariables
                               if v.causality == "input"}
        for _ in range(SAMPLES_PER_MODEL):
            time, states, input_values, parameters = random_point(rng, name, defaults, inputs)
            expected = instance.derivatives(time, [states[n] for n in instance.states],
                                            input_values, parameters)
            actual = derivatives(time, [states[n] for n in modelica_states], input_values,
                                 parameters)
            actual = np.array([actual[modelica_states.index(n)] for n in instance.states])
            ratio = np.abs(actual - expected) / (
                RELATIVE_TOLERANCE * np.maximum(1.0, np.abs(expected)))
            assert np.all(ratio <= 1.0), (
                f"{name} at t={time}, states={states}, inputs={input_values}, "
                f"parameters={parameters}: Modelica {actual} vs FMU {expected}")
    finally:
        instance.close()


@pytest.mark.fmu
@pytest.mark.parametrize("name", MODELS)
def test_modelica_defaults_equal_fmu_start_values(name, compiled, descriptions):
    model = compiled[name]
    modelica_defaults = modelica.parameter_defaults(model)
    fmu_defaults = fmu_real_parameters(descriptions[name])
    assert set(modelica_defaults) == set(fmu_defaults) - FMU_ONLY_PARAMETERS
    for parameter, value in modelica_defaults.items():
        assert value == fmu_defaults[parameter], parameter
    # the initial states are bound to the *_start parameters
    for state in model.states:
        state_name = modelica.fmu_variable_name(state.symbol.name())
        assert state.fixed
        assert modelica.fmu_variable_name(str(state.start)) == f"{state_name}_start"


@pytest.mark.fmu
@pytest.mark.parametrize("name", MODELS)
def test_modelica_units_equal_fmu_units(name, descriptions):
    modelica_units = modelica.variable_units(name)
    fmu_units = {v.name: v.unit or (v.declaredType.unit if v.declaredType else None)
                 for v in descriptions[name].modelVariables}
    fmu_units = {k: u for k, u in fmu_units.items() if u}
    modelica_units = {k: u for k, u in modelica_units.items() if k not in MODELICA_ONLY_PARAMETERS}
    shared = set(modelica_units) & set(fmu_units)
    assert {"m1", "i2", "theta1", "tau_motor"} <= shared
    assert set(modelica_units) <= set(fmu_units)
    assert {k: modelica_units[k] for k in shared} == {k: fmu_units[k] for k in shared}


def test_derivative_function_rejects_unknown_names(compiled):
    derivatives = modelica.derivative_function(compiled[PLANT])
    with pytest.raises(ValueError, match="tau_wheel"):
        derivatives(0.0, [0.0] * 4, {"tau_wheel": 1.0}, {})
    with pytest.raises(ValueError, match="expected 4 states"):
        derivatives(0.0, [0.0] * 3, {}, {})


def test_unknown_model_name_is_rejected():
    with pytest.raises(ValueError, match="unknown model"):
        modelica.compile_model("InertiaWheel")


def test_modelica_plant_matches_lagrangian_at_upright():
    # Independent of the FMU: linearised about theta1 = 0 the plant's
    # pendulum poles are +-sqrt(mgl/I) = +-6.89 rad/s (Table 1, the paper).
    model = modelica.compile_model(PLANT)
    derivatives = modelica.derivative_function(model)
    order = modelica.state_names(model)
    step = 1e-7
    state = np.zeros(4)
    state[order.index("theta1")] = step
    accel = derivatives(0.0, state, {}, {})[order.index("omega1")] / step
    assert accel == pytest.approx(6.89 ** 2, rel=2e-3)
