"""Acceptance of the FMUs as FMI 2.0 artefacts, independent of our own build.

* fmpy's validator reports nothing for either FMU;
* the FMU's ``sources/`` alone, compiled by fmpy's own CMake project (the way an
  importer on another platform would build it), yields a binary that simulates
  identically to the shipped one.
"""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.build import build_platform_binary
from fmpy.util import create_zip_archive
from fmpy.validation import validate_fmu

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "ci" / "importers"))
import runners  # noqa: E402

from ilc.fmi import fmi_headers_dir, fmu_path  # noqa: E402
from ilc.plant import CLOSED_LOOP, PLANT  # noqa: E402

pytestmark = [pytest.mark.fmu, pytest.mark.importers]

MODELS = [PLANT, CLOSED_LOOP]


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validation_reports_nothing(model):
    problems = validate_fmu(str(fmu_path(model)))
    assert problems == [], "\n".join(problems)


@pytest.mark.parametrize("model", MODELS)
def test_both_interfaces_and_sources_declared(model):
    md = read_model_description(str(fmu_path(model)))
    assert md.fmiVersion == "2.0"
    assert md.coSimulation is not None and md.modelExchange is not None
    assert md.coSimulation.modelIdentifier == md.modelExchange.modelIdentifier == model
    with zipfile.ZipFile(fmu_path(model)) as z:
        names = set(z.namelist())
    sources = [f for b in md.buildConfigurations for fs in b.sourceFileSets for f in fs.sourceFiles]
    assert sources
    for src in sources:
        assert f"sources/{src}" in names, src


@pytest.fixture(scope="module")
def source_built(tmp_path_factory):
    """model -> FMU rebuilt by fmpy from a copy whose binaries/ was deleted."""
    built = {}

    def get(model):
        if model not in built:
            work = tmp_path_factory.mktemp(f"srconly_{model}")
            unzipdir = work / "fmu"
            extract(str(fmu_path(model)), unzipdir=str(unzipdir))
            shutil.rmtree(unzipdir / "binaries")
            assert validate_fmu(str(unzipdir)) == []  # source-only FMU is valid as such
            (work / "cmake").mkdir()
            build_platform_binary(unzipdir.resolve(), build_dir=work / "cmake")
            target = work / f"{model}.fmu"
            create_zip_archive(str(target), str(unzipdir))
            built[model] = target
        return built[model]

    return get


@pytest.mark.parametrize("model", MODELS)
def test_source_only_fmu_compiles_and_simulates_identically(model, source_built):
    rebuilt = source_built(model)
    with zipfile.ZipFile(rebuilt) as z:
        binaries = [n for n in z.namelist() if n.startswith("binaries/") and n.endswith(".so")]
    assert binaries == [f"binaries/linux64/{model}.so"]
    assert validate_fmu(str(rebuilt)) == []

    sc = runners.SCENARIOS[model]
    args = (sc["step"], sc["n_steps"], sc["outputs"], sc["values"])
    shipped = runners.run_fmpy(fmu_path(model), *args)
    compiled = runners.run_fmpy(rebuilt, *args)
    deviation = runners.max_deviation(compiled, shipped)
    print(f"{model}: source-built vs shipped binary, bitwise equal: "
          f"{np.array_equal(compiled, shipped)}, max relative deviation {deviation:.3g}")
    assert deviation <= 1e-14


@pytest.mark.parametrize("model", MODELS)
def test_sources_compile_without_warnings_as_strict_c99(model, tmp_path):
    """An importer compiling sources/ with strict flags gets no warning: every
    listed source file, C99, -Wall -Wextra -Wpedantic -Werror, at -O0 and -O2."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    extract(str(fmu_path(model)), str(tmp_path))
    md = read_model_description(str(tmp_path))
    sources = tmp_path / "sources"
    for opt in ("-O0", "-O2"):
        files = [f for b in md.buildConfigurations for fs in b.sourceFileSets
                 for f in fs.sourceFiles]
        for f in files:
            res = subprocess.run([cc, opt, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                                  "-c", str(sources / f), "-I", str(sources),
                                  "-I", str(fmi_headers_dir()), "-o", str(tmp_path / "x.o")],
                                 capture_output=True, text=True)
            assert res.returncode == 0, f"{f} {opt}:\n{res.stderr}"
