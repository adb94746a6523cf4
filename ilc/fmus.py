"""Locate (and if needed build) the project's FMUs.

The FMUs are built by CMake from ``fmu/`` into ``build/fmus/``.  The FMI
headers are not vendored: they are taken from the fmpy package
(``fmpy/c-code``) unless ``FMI_HEADERS_DIR`` names another directory.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

PLANT = "InertiaWheelPendulum"
CLOSED_LOOP = "InertiaWheelPendulumClosedLoop"
MODEL_NAMES = (PLANT, CLOSED_LOOP)

REPO_ROOT = Path(__file__).resolve().parent.parent


def fmi_headers_dir():
    """Directory holding ``fmi2Functions.h``: ``$FMI_HEADERS_DIR`` or fmpy's copy."""
    env = os.environ.get("FMI_HEADERS_DIR")
    if env:
        path = Path(env)
    else:
        import fmpy

        path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise FileNotFoundError(f"no fmi2Functions.h in FMI headers directory {path}")
    return path


def build_dir():
    """Build directory (``$ILC_BUILD_DIR`` or ``<repo>/build``)."""
    return Path(os.environ.get("ILC_BUILD_DIR", REPO_ROOT / "build"))


def build_fmus(build_type="Release", quiet=False, extra_args=()):
    """Configure and build both FMUs with CMake; return the output folder."""
    src = REPO_ROOT / "fmu"
    if not (src / "CMakeLists.txt").is_file():
        raise FileNotFoundError(f"FMU sources not found at {src}")
    cmake = shutil.which("cmake")
    if cmake is None:
        raise RuntimeError("cmake is required to build the FMUs (apt-get install cmake)")
    bdir = build_dir() / "cmake"
    out = build_dir() / "fmus"
    out_kw = {"stdout": subprocess.DEVNULL} if quiet else {}
    subprocess.run(
        [cmake, "-S", str(src), "-B", str(bdir), f"-DCMAKE_BUILD_TYPE={build_type}",
         f"-DFMI_HEADERS_DIR={fmi_headers_dir()}", f"-DFMU_OUTPUT_DIR={out}",
         f"-DPython3_EXECUTABLE={sys.executable}", *extra_args],
        check=True, **out_kw)
    subprocess.run([cmake, "--build", str(bdir), "-j", "2"], check=True, **out_kw)
    return out


def fmu_path(name=PLANT, build=True):
    """Path of the FMU called ``name``, building it first when it is missing.

    ``$ILC_FMU_DIR`` overrides the folder that is searched.
    """
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown FMU {name!r}; known: {', '.join(MODEL_NAMES)}")
    folder = Path(os.environ["ILC_FMU_DIR"]) if "ILC_FMU_DIR" in os.environ else build_dir() / "fmus"
    path = folder / f"{name}.fmu"
    if not path.is_file():
        if not build or "ILC_FMU_DIR" in os.environ:
            raise FileNotFoundError(f"FMU not found: {path} (run 'ilc build-fmu')")
        build_fmus(quiet=True)
    if not path.is_file():
        raise FileNotFoundError(f"building did not produce {path}")
    return path


def add_parser(subparsers):
    p = subparsers.add_parser("build-fmu", help="build both FMUs with CMake")
    p.add_argument("--debug", action="store_true", help="debug build")
    p.set_defaults(func=_cmd_build)


def _cmd_build(args):
    out = build_fmus(build_type="Debug" if args.debug else "Release")
    for name in MODEL_NAMES:
        print(out / f"{name}.fmu")
    return 0


def default_parameters(name=PLANT):
    """Parameter start values declared in the FMU's model description.

    The model description is generated from ``fmu/spec`` (Table 1 lives
    there once), so this is the one place Python reads Table 1 from.

    Returns
    -------
    dict
        ``{parameter name: float}`` for every real parameter.
    """
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path(name)))
    return {v.name: float(v.start) for v in md.modelVariables
            if v.causality == "parameter" and v.type == "Real"}
