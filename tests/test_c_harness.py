"""Build and run the C harness (tests/c/harness.c) against the FMUs' shared libraries.

Variants, each must exit 0 with zero findings:

* plain build (gcc -O1 -g) against the normal FMU build;
* harness built with -fsanitize=address,undefined (no recovery, leak check on)
  against the normal FMU build (ASan's allocator and interceptors still see the
  FMU's heap use);
* plain harness under ``valgrind --error-exitcode=1 --leak-check=full``;
* the FMUs rebuilt with ``-DILC_SANITIZE=ON`` (ASan/UBSan inside the FMU) into a
  separate ``ILC_BUILD_DIR``, run by the sanitizer-built harness.

The harness runs as its own executable (ASan inside a non-ASan python is not
workable).  Value references come from each FMU's modelDescription.xml.
"""

import os
import shutil
import subprocess
from pathlib import Path

import pytest
from fmpy import extract, read_model_description

from ilc.fmi import build_fmus, fmi_headers_dir, fmu_path
from ilc.plant import CLOSED_LOOP, PLANT

pytestmark = pytest.mark.fmu

HERE = Path(__file__).resolve().parent / "c"
MODELS = [PLANT, CLOSED_LOOP]
SAN_FLAGS = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
SAN_ENV = {
    "ASAN_OPTIONS": ("detect_leaks=1:halt_on_error=1:abort_on_error=0:"
                     "detect_stack_use_after_return=1"),
    "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1",
}


def compile_harness(out, extra):
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.fail("no C compiler (ci/install.sh installs gcc)")
    cmd = [cc, "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-Wall", "-Wextra", "-Werror", "-g", "-O1",
           *extra, f"-I{fmi_headers_dir()}", f"-I{HERE}", str(HERE / "harness.c"),
           "-pthread", "-ldl", "-lm", "-o", str(out)]
    subprocess.run(cmd, check=True)
    return out


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    d = tmp_path_factory.mktemp("harness")
    return {"plain": compile_harness(d / "harness", []),
            "asan": compile_harness(d / "harness_asan", SAN_FLAGS)}


def unpack(fmu_file, folder):
    extract(str(fmu_file), str(folder))
    md = read_model_description(str(folder))
    ident = md.coSimulation.modelIdentifier
    args = [f"{v.name}={v.valueReference}" for v in md.modelVariables if v.type == "Real"]
    args += [f"int:{v.name}={v.valueReference}" for v in md.modelVariables if v.type == "Integer"]
    lib = Path(folder) / "binaries" / "linux64" / f"{ident}.so"
    return [str(lib), md.guid, (Path(folder) / "resources").as_uri(), *args]


@pytest.fixture(scope="module")
def fmu_args(tmp_path_factory):
    return {name: unpack(fmu_path(name), tmp_path_factory.mktemp(name)) for name in MODELS}


@pytest.fixture(scope="module")
def sanitized_fmu_args(tmp_path_factory):
    """Both FMUs built with -DILC_SANITIZE=ON in a build directory of their own."""
    src = Path(__file__).resolve().parent.parent / "fmu" / "CMakeLists.txt"
    if "ILC_SANITIZE" not in src.read_text():
        pytest.fail("fmu/CMakeLists.txt has no ILC_SANITIZE option")
    bdir = tmp_path_factory.mktemp("asan_build")
    old = os.environ.get("ILC_BUILD_DIR")
    os.environ["ILC_BUILD_DIR"] = str(bdir)
    try:
        out = build_fmus(quiet=True, extra_args=["-DILC_SANITIZE=ON"])
    finally:
        if old is None:
            del os.environ["ILC_BUILD_DIR"]
        else:
            os.environ["ILC_BUILD_DIR"] = old
    args = {}
    for name in MODELS:
        args[name] = unpack(Path(out) / f"{name}.fmu", tmp_path_factory.mktemp(name + "_asan"))
        # the library really is instrumented
        nm = subprocess.run(["nm", "-D", args[name][0]], capture_output=True, text=True)
        assert "__asan" in nm.stdout, "ILC_SANITIZE=ON did not produce an ASan-instrumented library"
    return args


def run(cmd, env=None):
    r = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, **(env or {})),
                       timeout=600)
    report = f"exit {r.returncode}\n--- stdout\n{r.stdout}\n--- stderr\n{r.stderr[-20000:]}"
    return r, report


def check(r, report):
    assert r.returncode == 0, report
    assert " 0 failures" in r.stdout, report
    # sanitizer and valgrind findings, should one not have set the exit status
    for marker in ("runtime error:", "AddressSanitizer", "LeakSanitizer", "definitely lost",
                   "Invalid read", "Invalid write", "uninitialised", "Invalid free"):
        assert marker not in r.stderr, report
    print(r.stdout.strip())


@pytest.mark.parametrize("name", MODELS)
def test_harness_plain(harness, fmu_args, name):
    check(*run([str(harness["plain"]), *fmu_args[name]]))


@pytest.mark.parametrize("name", MODELS)
def test_harness_sanitized_harness(harness, fmu_args, name):
    check(*run([str(harness["asan"]), *fmu_args[name]], SAN_ENV))


@pytest.mark.parametrize("name", MODELS)
def test_harness_valgrind(harness, fmu_args, name):
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind not installed (ci/install.sh installs it)")
    check(*run([valgrind, "--error-exitcode=1", "--leak-check=full", "--track-origins=yes",
                "--errors-for-leak-kinds=definite,indirect,possible", "-q",
                str(harness["plain"]), *fmu_args[name]]))


@pytest.mark.parametrize("name", MODELS)
def test_harness_sanitized_fmu(harness, sanitized_fmu_args, name):
    check(*run([str(harness["asan"]), *sanitized_fmu_args[name]], SAN_ENV))
