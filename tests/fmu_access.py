"""Shared test access to the extracted FMUs (used by the tests/test_fmu_*.py modules).

The FMU access itself is the package's (:class:`ilc.fmi.access.FMU`); this
module only extracts both FMUs once per test module and holds test data.
"""

from ilc.fmi import FMU, fmu_path
from ilc.plant import CLOSED_LOOP, PLANT, STATE_NAMES

STATES = STATE_NAMES
PAPER_GAINS = {"Kp1": 80.0, "Kp2": 80.0, "Kd1": 400.0, "Kd2": 400.0}

Fmu = FMU


def extract_fmus(tmp_path_factory):
    """Both FMUs, extracted once into temporary folders: {name: FMU}."""
    return {name: FMU(fmu_path(name), tmp_path_factory.mktemp(name))
            for name in (PLANT, CLOSED_LOOP)}
