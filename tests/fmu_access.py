"""Shared test access to the extracted FMUs (used by the tests/test_fmu_*.py modules)."""

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model, FMU2Slave

from ilc.fmus import CLOSED_LOOP, PLANT, fmu_path

STATES = ("theta1", "theta2", "omega1", "omega2")
PAPER_GAINS = {"Kp1": 80.0, "Kp2": 80.0, "Kd1": 400.0, "Kd2": 400.0}


class Fmu:
    """An extracted FMU: model description, folder and name -> value reference."""

    def __init__(self, name, folder):
        self.name = name
        self.dir = str(folder)
        self.md = read_model_description(self.dir)
        self.var = {v.name: v for v in self.md.modelVariables}
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables if v.type == "Real"}
        self.ivr = {v.name: v.valueReference for v in self.md.modelVariables if v.type == "Integer"}
        self.params = {v.name: float(v.start) for v in self.md.modelVariables
                       if v.causality == "parameter" and v.type == "Real"}

    def setup(self, inst, params=None, tolerance=None, start_time=0.0):
        inst.setupExperiment(tolerance=tolerance, startTime=start_time)
        inst.enterInitializationMode()
        if params:
            inst.setReal([self.vr[k] for k in params], list(params.values()))
        inst.exitInitializationMode()

    def slave(self, params=None, tolerance=None, start_time=0.0, instance_name=None):
        """Instantiated, initialised co-simulation slave at ``start_time``."""
        s = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                      modelIdentifier=self.md.coSimulation.modelIdentifier,
                      instanceName=instance_name or self.name)
        s.instantiate()
        self.setup(s, params, tolerance, start_time)
        return s

    def model(self, params=None):
        """Instantiated model-exchange instance in continuous-time mode."""
        m = FMU2Model(guid=self.md.guid, unzipDirectory=self.dir,
                      modelIdentifier=self.md.modelExchange.modelIdentifier,
                      instanceName=self.name + "_me")
        m.instantiate()
        self.setup(m, params)
        m.enterContinuousTimeMode()
        return m

    def steps_counter(self):
        """Value reference of the internal-step counter, if the FMU exposes one."""
        for name, vr in self.ivr.items():
            if "step" in name and "reject" not in name:
                return vr
        return None


def extract_fmus(tmp_path_factory):
    """Both FMUs, extracted once into temporary folders: {name: Fmu}."""
    out = {}
    for name in (PLANT, CLOSED_LOOP):
        folder = tmp_path_factory.mktemp(name)
        extract(str(fmu_path(name)), str(folder))
        out[name] = Fmu(name, folder)
    return out
