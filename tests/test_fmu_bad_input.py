"""Bad input and calls in the wrong state (issue 2, section 7).

Every case in ``CASES`` does one offending FMI call on an instance brought to
a given stage.  Required: the call returns fmi2Error (fmpy raises
``FMICallException`` with ``status == fmi2Error``; raw ctypes calls return 3),
the FMU logs an error-status message through the logger callback (instances
are created with loggingOn=True) that matches the case's pattern (it names the
offending variable, function or argument), nothing crashes, and the instance
still recovers with fmi2Reset and simulates.  Failed fmi2Instantiate calls
return NULL (fmpy raises ``Exception("Failed to instantiate model")``).

The NULL-pointer cases (NULL component, NULL arrays) are in the C harness
(tests/c/harness.c), where they can be made without ctypes.

fmpy's logger proxy (fmpy.logging.addLoggerProxy, which formats the
variadic message) keeps ONE process-wide Python callback: installing ours
redirects every fmpy instance's log.  The module fixture therefore installs
the collector for this module and restores fmpy's printing logger after it.
"""

import math
import re
from ctypes import POINTER, byref, c_double, c_int, c_size_t, c_uint, c_void_p

import pytest
from fmpy import calloc, free
from fmpy.fmi1 import FMICallException, printLogMessage
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Error,
)
from fmpy.logging import addLoggerProxy

from ilc.plant import CLOSED_LOOP, PLANT

pytestmark = pytest.mark.fmu

NAN, INF = math.nan, math.inf


class Collector:
    """Records (status, category, message) of every FMU log call."""

    def __init__(self):
        self.records = []
        self.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self.logger
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    def _log(self, env, instance_name, status, category, message):
        self.records.append((status, (category or b"").decode(), (message or b"").decode()))

    def errors(self):
        return [m for s, _, m in self.records if s == fmi2Error]


_KEEP_ALIVE = []  # ctypes callbacks the native proxy may still point to


@pytest.fixture(scope="module")
def log():
    col = Collector()
    _KEEP_ALIVE.append(col)
    addLoggerProxy(byref(col.callbacks))
    yield col
    # restore fmpy's default behaviour (print) for whatever runs after this module
    restore = fmi2CallbackFunctions()
    restore.logger = fmi2CallbackLoggerTYPE(printLogMessage)
    _KEEP_ALIVE.append(restore)
    addLoggerProxy(byref(restore))


@pytest.fixture(scope="module")
def fmus(extracted_fmus):
    """Both FMUs, extracted once per session (tests/conftest.py)."""
    return extracted_fmus


# ----------------------------------------------------------------------------- raw calls

SIGNATURES = {
    "fmi2GetDerivatives": [c_void_p, POINTER(c_double), c_size_t],
    "fmi2GetContinuousStates": [c_void_p, POINTER(c_double), c_size_t],
    "fmi2SetContinuousStates": [c_void_p, POINTER(c_double), c_size_t],
    "fmi2SetTime": [c_void_p, c_double],
    "fmi2EnterEventMode": [c_void_p],
    "fmi2DoStep": [c_void_p, c_double, c_double, c_int],
    "fmi2SetRealInputDerivatives": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int),
                                    POINTER(c_double)],
    "fmi2SetFMUstate": [c_void_p, c_void_p],
    "fmi2GetEventIndicators": [c_void_p, POINTER(c_double), c_size_t],
    "fmi2Reset": [c_void_p],
}


def raw(inst, fname, *args):
    """Call an FMI function directly (also ones fmpy does not offer for this interface)."""
    f = getattr(inst.dll, fname)
    f.argtypes = SIGNATURES[fname]
    f.restype = c_int
    return f(inst.component, *args)


def dbl(*v):
    return (c_double * max(1, len(v)))(*v)


# ----------------------------------------------------------------------------- cases

def set_(name, value):
    return lambda i, f: i.setReal([f.vr[name]], [value])


def step(t, h):
    return lambda i, f: i.doStep(t, h)


def deriv(name, order, value):
    return lambda i, f: i.setRealInputDerivatives([f.vr[name]], [order], [value])


def steps_then(n, action):
    def run(i, f):
        for k in range(n):
            i.doStep(k * 1e-3, 1e-3)
        return action(i, f)
    return run


def deserialize(blob_fn):
    return lambda i, f: i.deSerializeFMUstate(blob_fn(i, f))


def state_blob(i, f):
    st = i.getFMUstate()
    blob = i.serializeFMUstate(st)
    i.freeFMUstate(st)
    return blob


def foreign_state_blob(fmus):
    """A serialized closed-loop state, to be fed to a plant instance."""
    def make(i, f):
        other = fmus[CLOSED_LOOP]
        s = FMU2Slave(guid=other.md.guid, unzipDirectory=other.dir,
                      modelIdentifier=other.md.coSimulation.modelIdentifier, instanceName="foreign")
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        blob = state_blob(s, other)
        s.freeInstance()
        return blob
    return make


# (id, model, interface, stage, action, pattern)
#   stage: "instantiated" | "init" (in initialization mode) | "ready" (CS: step
#   complete at t = 0; ME: continuous-time mode) | "terminated"
P, CL = PLANT, CLOSED_LOOP
CASES = [
    # --- non-finite inputs and input derivatives
    ("input-nan", P, "cs", "ready", set_("tau_motor", NAN), r"tau_motor"),
    ("input-inf", P, "cs", "ready", set_("tau_pivot", INF), r"tau_pivot"),
    ("input-minus-inf-cl", CL, "cs", "ready", set_("theta1_ref", -INF), r"theta1_ref"),
    ("input-nan-cl", CL, "cs", "ready", set_("omega2_ref", NAN), r"omega2_ref"),
    ("input-nan-me", P, "me", "ready", set_("tau_motor", NAN), r"tau_motor"),
    ("input-nan-init", P, "cs", "init", set_("tau_pivot", NAN), r"tau_pivot"),
    ("input-derivative-nan", P, "cs", "ready", deriv("tau_motor", 1, NAN), r"tau_motor"),
    ("input-derivative-inf-order2", CL, "cs", "ready", deriv("u_ff_pivot", 2, INF), r"u_ff_pivot"),
    ("input-derivative-order-3", P, "cs", "ready", deriv("tau_motor", 3, 1.0), r"order"),
    ("input-derivative-order-0", P, "cs", "ready", deriv("tau_motor", 0, 1.0), r"order"),
    ("input-derivative-of-output", P, "cs", "ready", deriv("theta1", 1, 1.0), r"not an input"),
    ("input-derivative-of-parameter", P, "cs", "ready", deriv("m1", 1, 1.0), r"not an input"),
    ("input-derivative-me", P, "me", "ready",
     lambda i, f: raw(i, "fmi2SetRealInputDerivatives", (c_uint * 1)(f.vr["tau_motor"]), 1,
                      (c_int * 1)(1), dbl(1.0)), r"fmi2SetRealInputDerivatives"),
    # --- parameters: non-finite, non-positive masses and inertias, bad tolerance
    ("param-m1-nan", P, "cs", "init", set_("m1", NAN), r"\bm1\b"),
    ("param-m2-inf", P, "cs", "init", set_("m2", INF), r"\bm2\b"),
    ("param-l1-nan", P, "cs", "init", set_("l1", NAN), r"\bl1\b"),
    ("param-l2-inf", CL, "cs", "init", set_("l2", INF), r"\bl2\b"),
    ("param-g-minus-inf", P, "cs", "init", set_("g", -INF), r"\bg\b"),
    ("param-theta1_start-nan", P, "cs", "init", set_("theta1_start", NAN), r"theta1_start"),
    ("param-omega2_start-inf", CL, "cs", "init", set_("omega2_start", INF), r"omega2_start"),
    ("param-m1-zero", P, "cs", "init", set_("m1", 0.0), r"\bm1\b"),
    ("param-m2-negative", P, "cs", "init", set_("m2", -0.3), r"\bm2\b"),
    ("param-i1-zero", P, "cs", "init", set_("i1", 0.0), r"\bi1\b"),
    ("param-i2-zero", P, "cs", "init", set_("i2", 0.0), r"\bi2\b"),
    ("param-i2-negative", CL, "cs", "init", set_("i2", -4.1e-4), r"\bi2\b"),
    ("param-i1-negative-me", P, "me", "init", set_("i1", -1.0), r"\bi1\b"),
    ("param-m1-zero-instantiated", P, "cs", "instantiated", set_("m1", 0.0), r"\bm1\b"),
    ("param-rel_tolerance-zero", P, "cs", "init", set_("rel_tolerance", 0.0), r"rel_tolerance"),
    ("param-rel_tolerance-nan", P, "cs", "init", set_("rel_tolerance", NAN), r"rel_tolerance"),
    ("param-rel_tolerance-too-big", P, "cs", "init", set_("rel_tolerance", 0.5), r"rel_tolerance"),
    ("param-Kp1-nan", CL, "cs", "init", set_("Kp1", NAN), r"Kp1"),
    ("param-Kd2-inf", CL, "cs", "init", set_("Kd2", INF), r"Kd2"),
    ("param-gain_rate-nan", CL, "cs", "init", set_("gain_rate", NAN), r"gain_rate"),
    ("param-several-one-bad", P, "cs", "init",
     lambda i, f: i.setReal([f.vr["m1"], f.vr["i2"]], [5.0, -1.0]), r"\bi2\b"),
    ("setup-tolerance-negative", P, "cs", "instantiated",
     lambda i, f: i.setupExperiment(tolerance=-1e-6, startTime=0.0), r"tolerance"),
    ("setup-tolerance-nan", P, "cs", "instantiated",
     lambda i, f: i.setupExperiment(tolerance=NAN, startTime=0.0), r"tolerance"),
    ("setup-start-inf", P, "cs", "instantiated",
     lambda i, f: i.setupExperiment(startTime=INF), r"start time"),
    ("setup-stop-before-start", P, "cs", "instantiated",
     lambda i, f: i.setupExperiment(startTime=1.0, stopTime=0.5), r"stop time"),
    # --- communication steps
    ("step-zero", P, "cs", "ready", step(0.0, 0.0), r"step size"),
    ("step-negative", P, "cs", "ready", step(0.0, -1e-3), r"step size"),
    ("step-nan", CL, "cs", "ready", step(0.0, NAN), r"step size"),
    ("step-inf", P, "cs", "ready", step(0.0, INF), r"step size"),
    ("step-point-nan", P, "cs", "ready", step(NAN, 1e-3), r"communication point"),
    ("step-not-at-current-time", P, "cs", "ready", step(0.5, 1e-3), r"0\.5.*time|time.*0\.5"),
    ("step-from-the-past", CL, "cs", "ready", steps_then(3, step(1e-3, 1e-3)),
     r"0\.001.*time|time.*0\.001"),
    ("step-slightly-ahead", P, "cs", "ready", step(1e-6, 1e-3), r"time"),
    # --- wrong state
    ("step-before-init", P, "cs", "instantiated", step(0.0, 1e-3), r"fmi2DoStep.*state"),
    ("step-in-init-mode", P, "cs", "init", step(0.0, 1e-3), r"fmi2DoStep.*state"),
    ("step-after-terminate", P, "cs", "terminated", step(0.0, 1e-3), r"fmi2DoStep.*state"),
    ("terminate-twice", P, "cs", "terminated", lambda i, f: i.terminate(), r"fmi2Terminate"),
    ("exit-init-without-enter", P, "cs", "instantiated",
     lambda i, f: i.exitInitializationMode(), r"fmi2ExitInitializationMode"),
    ("enter-init-twice", CL, "cs", "init",
     lambda i, f: i.enterInitializationMode(), r"fmi2EnterInitializationMode"),
    ("setup-in-init-mode", P, "cs", "init",
     lambda i, f: i.setupExperiment(startTime=0.0), r"fmi2SetupExperiment"),
    ("setup-after-init", P, "cs", "ready",
     lambda i, f: i.setupExperiment(startTime=0.0), r"fmi2SetupExperiment"),
    ("get-before-init", P, "cs", "instantiated",
     lambda i, f: i.getReal([f.vr["theta1"]]), r"fmi2GetReal"),
    ("fixed-param-after-init", P, "cs", "ready", set_("m1", 3.0), r"\bm1\b.*fixed"),
    ("fixed-start-after-init", CL, "cs", "ready", set_("theta1_start", 0.1), r"theta1_start"),
    ("fixed-gain-after-init", CL, "cs", "ready", set_("Kp1", 10.0), r"Kp1"),
    ("fixed-param-after-init-me", P, "me", "ready", set_("l2", 0.05), r"\bl2\b"),
    ("set-output", P, "cs", "ready", set_("theta1", 0.1), r"theta1"),
    ("set-output-cl-torque", CL, "cs", "ready", set_("tau_motor", 0.1), r"tau_motor"),
    ("set-derivative", P, "me", "ready", set_("der_omega1", 0.1), r"der_omega1"),
    ("set-state-via-setreal-me", P, "me", "ready", set_("omega2", 0.1), r"omega2"),
    ("set-integer-counter", P, "cs", "ready",
     lambda i, f: i.setInteger([f.ivr["integrator_steps"]], [5]), r"integrator_steps"),
    ("get-derivatives-on-cs", P, "cs", "ready",
     lambda i, f: raw(i, "fmi2GetDerivatives", dbl(0, 0, 0, 0), 4),
     r"fmi2GetDerivatives"),
    ("get-states-on-cs", CL, "cs", "ready",
     lambda i, f: raw(i, "fmi2GetContinuousStates", dbl(0, 0, 0, 0), 4),
     r"fmi2GetContinuousStates"),
    ("set-states-on-cs", P, "cs", "ready",
     lambda i, f: raw(i, "fmi2SetContinuousStates", dbl(0, 0, 0, 0), 4), r"state|model exchange"),
    ("set-time-on-cs", P, "cs", "ready", lambda i, f: raw(i, "fmi2SetTime", 1.0), r"fmi2SetTime"),
    ("enter-event-mode-on-cs", P, "cs", "ready",
     lambda i, f: raw(i, "fmi2EnterEventMode"), r"fmi2EnterEventMode"),
    ("do-step-on-me", P, "me", "ready",
     lambda i, f: raw(i, "fmi2DoStep", 0.0, 1e-3, 1), r"fmi2DoStep"),
    ("me-get-derivatives-before-init", P, "me", "instantiated",
     lambda i, f: i.getDerivatives(dbl(0, 0, 0, 0), 4), r"fmi2GetDerivatives"),
    ("me-set-states-in-init-mode", P, "me", "init",
     lambda i, f: i.setContinuousStates(dbl(0, 0, 0, 0), 4), r"fmi2SetContinuousStates"),
    ("output-derivatives-not-provided", P, "cs", "ready",
     lambda i, f: i.getRealOutputDerivatives([f.vr["theta1"]], [1]), r"output derivative"),
    ("cancel-step", P, "cs", "ready", lambda i, f: i.cancelStep(), r"cancel"),
    ("debug-logging-unknown-category", P, "cs", "ready",
     lambda i, f: i.setDebugLogging(True, ["logNonsense"]), r"logNonsense"),
    # --- model-exchange argument checks
    ("me-derivatives-wrong-count", P, "me", "ready",
     lambda i, f: i.getDerivatives(dbl(0, 0, 0), 3), r"3"),
    ("me-states-wrong-count", CL, "me", "ready",
     lambda i, f: i.setContinuousStates(dbl(0, 0, 0, 0, 0), 5), r"5"),
    ("me-state-nan", P, "me", "ready",
     lambda i, f: i.setContinuousStates(dbl(0, NAN, 0, 0), 4), r"theta2"),
    ("me-time-nan", P, "me", "ready", lambda i, f: i.setTime(NAN), r"time"),
    ("me-event-indicators", P, "me", "ready",
     lambda i, f: raw(i, "fmi2GetEventIndicators", dbl(0), 1), r"event indicator"),
    # --- unknown value references
    ("get-real-unknown-vr", P, "cs", "ready", lambda i, f: i.getReal([9999]), r"9999"),
    ("set-real-unknown-vr", P, "cs", "init", lambda i, f: i.setReal([9999], [1.0]), r"9999"),
    ("set-real-unknown-vr-after-good", CL, "cs", "ready",
     lambda i, f: i.setReal([f.vr["theta1_ref"], 4242], [0.1, 1.0]), r"4242"),
    ("get-integer-unknown-vr", P, "cs", "ready", lambda i, f: i.getInteger([77]), r"77"),
    ("get-boolean-unknown-vr", P, "cs", "ready",
     lambda i, f: i.getBoolean([0]), r"value reference"),
    ("set-string-unknown-vr", P, "cs", "ready",
     lambda i, f: i.setString([3], ["x"]), r"value reference"),
    ("directional-unknown-unknown", P, "me", "ready",
     lambda i, f: i.getDirectionalDerivative([9999], [f.vr["theta1"]], [1.0]), r"9999"),
    ("directional-known-is-parameter", CL, "me", "ready",
     lambda i, f: i.getDirectionalDerivative([f.vr["der_omega1"]], [f.vr["m1"]], [1.0]),
     r"m1|not a state"),
    ("directional-seed-nan", P, "me", "ready",
     lambda i, f: i.getDirectionalDerivative([f.vr["der_omega1"]], [f.vr["theta1"]], [NAN]),
     r"seed"),
    # --- FMU states
    ("set-null-fmu-state", P, "cs", "ready",
     lambda i, f: raw(i, "fmi2SetFMUstate", None), r"FMUstate"),
    ("deserialize-garbage", P, "cs", "ready",
     deserialize(lambda i, f: b"\x01" * len(state_blob(i, f))), r"not from this FMU|corrupt"),
    ("deserialize-truncated", CL, "cs", "ready",
     deserialize(lambda i, f: state_blob(i, f)[:-8]), r"bytes"),
    # header (magic, size, GUID: assumed to fit in 64 bytes) kept, body all 0xff
    ("deserialize-corrupt-body", P, "cs", "ready",
     deserialize(lambda i, f: (lambda b: b[:64] + b"\xff" * (len(b) - 64))(state_blob(i, f))),
     r"corrupt"),
]
FOREIGN = ("deserialize-other-fmu", P, "cs", "ready", None, r"not from this FMU|bytes")

INSTANTIATE_CASES = [
    ("wrong-guid", dict(guid="{00000000-0000-0000-0000-000000000000}"), r"GUID"),
    ("empty-instance-name", dict(instance_name=""), r"instance name"),
    ("unknown-fmu-type", dict(fmu_type=7), r"type"),
]


def new_instance(fmu, interface, log):
    cls = FMU2Slave if interface == "cs" else FMU2Model
    ident = (fmu.md.coSimulation if interface == "cs" else fmu.md.modelExchange).modelIdentifier
    inst = cls(guid=fmu.md.guid, unzipDirectory=fmu.dir, modelIdentifier=ident,
               instanceName=f"{fmu.name}-{interface}")
    inst.instantiate(callbacks=log.callbacks, loggingOn=True)
    return inst


def bring_to(inst, interface, stage):
    if stage == "instantiated":
        return
    inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    if stage == "init":
        return
    inst.exitInitializationMode()
    if interface == "me":
        inst.enterContinuousTimeMode()
    if stage == "terminated":
        inst.terminate()


def expect_error(action):
    """Run action; return the FMI status it produced (exception or raw return)."""
    try:
        result = action()
    except FMICallException as exc:
        return exc.status
    return result if isinstance(result, int) else 0


def recovers(inst, interface):
    """After the error: fmi2Reset, initialise, compute once -- all fine."""
    assert raw(inst, "fmi2Reset") == 0
    bring_to(inst, interface, "ready")
    if interface == "cs":
        inst.doStep(0.0, 1e-3)
        return all(math.isfinite(v) for v in inst.getReal([0, 1, 2, 3]))
    dx = dbl(0, 0, 0, 0)
    inst.getDerivatives(dx, 4)
    return all(math.isfinite(v) for v in dx)


@pytest.mark.parametrize("case", CASES + [FOREIGN], ids=[c[0] for c in CASES + [FOREIGN]])
def test_bad_call_is_rejected(fmus, log, case):
    cid, model, interface, stage, action, pattern = case
    fmu = fmus[model]
    if case is FOREIGN:
        action = deserialize(foreign_state_blob(fmus))
    inst = new_instance(fmu, interface, log)
    try:
        bring_to(inst, interface, stage)
        assert not log.errors(), "setup itself logged errors"
        log.records.clear()
        status = expect_error(lambda: action(inst, fmu))
        assert status == fmi2Error, f"{cid}: status {status}, expected fmi2Error (3)"
        errors = log.errors()
        assert errors, f"{cid}: no error message logged"
        assert any(re.search(pattern, m, re.I) for m in errors), (cid, errors)
        log.records.clear()
        assert recovers(inst, interface)
        assert not log.errors()
    finally:
        inst.freeInstance()
        log.records.clear()


@pytest.mark.parametrize("cid, kw, pattern", INSTANTIATE_CASES,
                         ids=[c[0] for c in INSTANTIATE_CASES])
def test_bad_instantiate_returns_null(fmus, log, cid, kw, pattern):
    fmu = fmus[PLANT]
    inst = FMU2Slave(guid=kw.get("guid", fmu.md.guid), unzipDirectory=fmu.dir,
                     modelIdentifier=fmu.md.coSimulation.modelIdentifier,
                     instanceName=kw.get("instance_name", "x"))
    log.records.clear()
    if "fmu_type" in kw:
        comp = inst.fmi2Instantiate(b"x", kw["fmu_type"], fmu.md.guid.encode(), b"",
                                    byref(log.callbacks), 0, 1)
        assert comp is None
    else:
        with pytest.raises(Exception, match="Failed to instantiate"):
            inst.instantiate(callbacks=log.callbacks, loggingOn=True)
    errors = log.errors()
    assert any(re.search(pattern, m, re.I) for m in errors), errors
    inst.freeLibrary()
    log.records.clear()


def test_rejected_set_changes_nothing(fmus, log):
    """A rejected fmi2SetReal (one bad value among good ones) changes no value."""
    fmu = fmus[PLANT]
    inst = new_instance(fmu, "cs", log)
    try:
        bring_to(inst, "cs", "init")
        vrs = [fmu.vr["m1"], fmu.vr["theta1_start"], fmu.vr["i2"]]
        before = inst.getReal(vrs)
        assert expect_error(lambda: inst.setReal(vrs, [5.0, 0.7, 0.0])) == fmi2Error
        assert inst.getReal(vrs) == before  # getters work in the error state
        # and stepping is refused until reset
        assert expect_error(lambda: inst.doStep(0.0, 1e-3)) == fmi2Error
        log.records.clear()
        assert recovers(inst, "cs")
    finally:
        inst.freeInstance()
        log.records.clear()


def test_diverging_step_reports_error_not_garbage(fmus, log):
    """An integration that blows up (absurd gain growth) returns fmi2Error with a
    message, and the outputs stay those of the last good point (finite)."""
    fmu = fmus[CLOSED_LOOP]
    inst = new_instance(fmu, "cs", log)
    try:
        inst.setupExperiment(startTime=0.0)
        inst.enterInitializationMode()
        inst.setReal([fmu.vr[k] for k in ("Kp1", "Kd1", "gain_rate", "theta1_start")],
                     [80.0, -400.0, 1e3, 0.1])  # negative damping, growing exp(1000 t)
        inst.exitInitializationMode()
        log.records.clear()
        status = 0
        for k in range(1000):
            status = expect_error(lambda k=k: inst.doStep(k * 1e-3, 1e-3))
            if status:
                break
        assert status == fmi2Error
        assert any(re.search(r"fmi2DoStep", m) for m in log.errors()), log.errors()
        out = inst.getReal([fmu.vr[n] for n in ("theta1", "theta2", "omega1", "omega2")])
        assert all(math.isfinite(v) for v in out)
    finally:
        inst.freeInstance()
        log.records.clear()
