"""Session fixtures of the test suite and the marks it applies.

Markers (registered in ``pyproject.toml``, ``--strict-markers``):

* ``fmu``: the test opens the built FMUs (``build/fmus``, ``ilc build-fmu``);
* ``importers``: third-party FMI importers and FMI tools (``ci/install_importers.sh``);
* ``slow``: long-running (more than about 10 s, or a whole paper reproduction).

The quick loop is ``python3 -m pytest -q -m "not slow and not importers"``.

Fixtures (session scope): ``fmu_paths`` (model name -> built ``.fmu``) and
``extracted_fmus`` (model name -> :class:`ilc.fmi.FMU`, both FMUs extracted
once per session into a temporary folder); a test using either is marked ``fmu``.
"""

import pytest

from ilc.fmi import FMU, fmu_path
from ilc.plant import MODEL_NAMES

FMU_FIXTURES = {"fmu_paths", "extracted_fmus"}


@pytest.hookimpl(tryfirst=True)   # before -m deselects, so the marks added here count
def pytest_collection_modifyitems(config, items):
    for item in items:
        if FMU_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.fmu)


@pytest.fixture(scope="session")
def fmu_paths():
    """Model name -> path of the built FMU (built first when missing)."""
    return {name: fmu_path(name) for name in MODEL_NAMES}


@pytest.fixture(scope="session")
def extracted_fmus(fmu_paths, tmp_path_factory):
    """Model name -> :class:`ilc.fmi.FMU`, each extracted once per session.

    Tests only instantiate from the extracted folders; none may write to them.
    """
    return {name: FMU(path, tmp_path_factory.mktemp(name)) for name, path in fmu_paths.items()}
