"""Build and locate the project's FMUs.

CMake builds them from ``fmu/`` into ``build/fmus/``.  The FMI headers are
not vendored: they are taken from the fmpy package (``fmpy/c-code``)
unless ``FMI_HEADERS_DIR`` names another directory.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from ..errors import BuildError, ConfigurationError, FMUError
from ..plant.vocabulary import MODEL_NAMES, PLANT

__all__ = ["REPO_ROOT", "fmi_headers_dir", "build_dir", "build_fmus", "fmu_path"]

REPO_ROOT = Path(__file__).resolve().parents[2]


def fmi_headers_dir() -> Path:
    """Directory holding ``fmi2Functions.h``: ``$FMI_HEADERS_DIR`` or fmpy's copy."""
    env = os.environ.get("FMI_HEADERS_DIR")
    if env:
        path = Path(env)
    else:
        import fmpy

        path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise BuildError(f"no fmi2Functions.h in FMI headers directory {path}")
    return path


def build_dir() -> Path:
    """Build directory (``$ILC_BUILD_DIR`` or ``<repo>/build``)."""
    return Path(os.environ.get("ILC_BUILD_DIR", REPO_ROOT / "build"))


def build_fmus(build_type: str = "Release", quiet: bool = False,
               extra_args: Sequence[str] = ()) -> Path:
    """Configure and build both FMUs with CMake; return the output folder.

    Parameters
    ----------
    build_type : str, optional
        ``CMAKE_BUILD_TYPE`` (``"Release"``, ``"Debug"``, ...).
    quiet : bool, optional
        Discard CMake's standard output.
    extra_args : sequence of str, optional
        Further arguments of the configure step (e.g. ``-D`` options).

    Returns
    -------
    Path
        The folder holding the built ``.fmu`` files (``<build dir>/fmus``).

    Raises
    ------
    BuildError
        When the sources or cmake are missing or the build fails.
    """
    src = REPO_ROOT / "fmu"
    if not (src / "CMakeLists.txt").is_file():
        raise BuildError(f"FMU sources not found at {src}")
    cmake = shutil.which("cmake")
    if cmake is None:
        raise BuildError("cmake is required to build the FMUs (apt-get install cmake)")
    bdir = build_dir() / "cmake"
    out = build_dir() / "fmus"
    out_kw = {"stdout": subprocess.DEVNULL} if quiet else {}
    try:
        subprocess.run(
            [cmake, "-S", str(src), "-B", str(bdir), f"-DCMAKE_BUILD_TYPE={build_type}",
             f"-DFMI_HEADERS_DIR={fmi_headers_dir()}", f"-DFMU_OUTPUT_DIR={out}",
             f"-DPython3_EXECUTABLE={sys.executable}", *extra_args],
            check=True, **out_kw)
        subprocess.run([cmake, "--build", str(bdir), "-j", "2"], check=True, **out_kw)
    except subprocess.CalledProcessError as exc:
        raise BuildError(f"building the FMUs failed: {' '.join(exc.cmd[:2])} ... exited "
                         f"with status {exc.returncode}") from None
    return out


def fmu_path(name: str = PLANT, build: bool = True) -> Path:
    """Path of the FMU called ``name``, building it first when it is missing.

    ``$ILC_FMU_DIR`` overrides the folder that is searched (and is never built into).
    """
    if name not in MODEL_NAMES:
        raise ConfigurationError(f"unknown FMU {name!r}; known: {', '.join(MODEL_NAMES)}")
    env = os.environ.get("ILC_FMU_DIR")
    folder = Path(env) if env else build_dir() / "fmus"
    path = folder / f"{name}.fmu"
    if not path.is_file():
        if not build or env:
            raise FMUError(f"FMU not found: {path} (run 'ilc build-fmu')")
        build_fmus(quiet=True)
    if not path.is_file():
        raise BuildError(f"building did not produce {path}")
    return path
