"""The wheel carries the FMUs: built from the checkout, installed into a fresh virtual
environment outside it, it runs the main job and exports its FMUs with no checkout."""

import importlib.util
import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MODELS = ("InertiaWheelPendulum", "InertiaWheelPendulumClosedLoop")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q",
                    "--disable-pip-version-check", "-w", str(out)], check=True, timeout=600)
    (path,) = out.glob("ilc-*.whl")
    return path


@pytest.mark.slow
def test_the_wheel_contains_the_fmus_with_their_sources(wheel):
    assert "linux" in wheel.name                      # platform code inside: a platform wheel
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for model in MODELS:
            fmu = zipfile.ZipFile(io.BytesIO(z.read(f"ilc/_fmus/{model}.fmu")))
            inside = fmu.namelist()
            assert "modelDescription.xml" in inside
            assert f"binaries/linux64/{model}.so" in inside
            assert "sources/model.c" in inside and "sources/fmi2_wrapper.c" in inside
        assert {"ilc/_spec/table1.toml", "ilc/_spec/InertiaWheelPendulum.toml"} <= names


@pytest.mark.slow
def test_installed_wheel_runs_the_main_job_without_a_checkout(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "--disable-pip-version-check",
                    str(wheel)], check=True, timeout=900)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ILC_FMU_DIR",
                                                            "ILC_BUILD_DIR")}
    run = dict(cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=True)
    where = subprocess.run([str(venv / "bin" / "python"), "-c",
                            "import json, ilc; print(json.dumps([ilc.__file__, ilc.__version__]))"],
                           **run)
    file, version = json.loads(where.stdout)
    assert file.startswith(str(venv)) and version == "0.1.0"
    paths = subprocess.run([str(venv / "bin" / "ilc"), "fmu", "path"], **run).stdout.split()
    assert len(paths) == 2 and all(p.startswith(str(venv)) for p in paths)
    out = tmp_path / "reproduce"
    subprocess.run([str(venv / "bin" / "ilc"), "reproduce", "--out", str(out), "--trials", "2",
                    "--no-verify"], **run)
    assert "| d-type | Error 1 |" in (out / "report.md").read_text()
    exported = subprocess.run([str(venv / "bin" / "ilc"), "fmu", "export",
                               str(tmp_path / "fmus")], **run).stdout.split()
    assert sorted(Path(p).name for p in exported) == [f"{m}.fmu" for m in MODELS]


def test_building_without_cmake_names_what_is_missing(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("cmake_build", ROOT / "fmu" / "cmake_build.py")
    cmake_build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cmake_build)
    monkeypatch.setenv("PATH", str(tmp_path))       # neither cmake nor a C compiler
    with pytest.raises(cmake_build.BuildError,
                       match="needs cmake, make, a C compiler .* apt-get install cmake make gcc"):
        cmake_build.build(tmp_path / "out", tmp_path, tmp_path / "work")
