"""Configure and build the FMUs with CMake (standard library only).

One implementation for both callers: ``ilc build-fmu`` in a checkout
(:func:`ilc.fmi.build.build_fmus`) and the package build (``setup.py``), which
puts the FMUs inside the wheel.
"""

import shutil
import subprocess
import sys
from pathlib import Path

SOURCE_DIR = Path(__file__).resolve().parent


class BuildError(RuntimeError):
    """CMake or a C compiler is missing, or the build failed (the message says which)."""


def missing_tools() -> list[str]:
    """The build tools that are not on the PATH."""
    missing = [] if shutil.which("cmake") else ["cmake"]
    if not shutil.which("make"):      # CMake's default generator (Unix Makefiles)
        missing.append("make")
    if not any(shutil.which(cc) for cc in ("cc", "gcc", "clang")):
        missing.append("a C compiler (cc, gcc or clang)")
    return missing


def build(out, headers, work, build_type="Release", quiet=False, extra_args=(),
          python=sys.executable):
    """Build every FMU of ``fmu/models`` into folder ``out``; return ``out`` as a Path.

    ``headers``: the folder with ``fmi2Functions.h``; ``work``: CMake's build folder.
    """
    missing = missing_tools()
    if missing:
        raise BuildError(f"building the FMUs needs {', '.join(missing)} "
                         f"(Debian: apt-get install cmake make gcc)")
    cmake = shutil.which("cmake")
    out, work = Path(out).resolve(), Path(work).resolve()   # CMake runs in its own folder
    kw = {"stdout": subprocess.DEVNULL} if quiet else {}
    try:
        subprocess.run([cmake, "-S", str(SOURCE_DIR), "-B", str(work),
                        f"-DCMAKE_BUILD_TYPE={build_type}", f"-DFMI_HEADERS_DIR={headers}",
                        f"-DFMU_OUTPUT_DIR={out}", f"-DPython3_EXECUTABLE={python}",
                        *extra_args], check=True, **kw)
        subprocess.run([cmake, "--build", str(work), "-j", "2"], check=True, **kw)
    except subprocess.CalledProcessError as exc:
        raise BuildError(f"building the FMUs failed: {' '.join(map(str, exc.cmd[:2]))} ... "
                         f"exited with status {exc.returncode}") from None
    return out
