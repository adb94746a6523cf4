"""Shared test data of the tests/test_fmu_*.py modules.

The FMU access itself is the package's (:class:`ilc.fmi.access.FMU`); both
FMUs are extracted once per session by the ``extracted_fmus`` fixture of
``tests/conftest.py``.
"""

from ilc.fmi import FMU
from ilc.plant import STATE_NAMES

STATES = STATE_NAMES
PAPER_GAINS = {"Kp1": 80.0, "Kp2": 80.0, "Kd1": 400.0, "Kd2": 400.0}

Fmu = FMU
