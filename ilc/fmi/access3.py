"""FMI 3.0 access: the FMI 3.0 variants of the FMUs, driven as the FMI 2.0 ones are.

``ilc build-fmu`` builds beside each FMI 2.0 FMU its FMI 3.0 variant
(``<build>/fmus/fmi3/<Model>.fmu``, :func:`fmu3_path`): the same physics and
variables, the FMI 3.0 wrapper.  FMI 3.0 co-simulation has no input
derivatives; the FMI 3.0 FMUs take each input's first and second derivative
over a step as two more inputs (``der_u``, ``der2_u``, :func:`rate_name`), so
the master sends exactly the input polynomial it sends an FMI 2.0 FMU.

:class:`CoSimulation3` is the master's fast path with the interface of
:class:`ilc.fmi.access.CoSimulation`: ``setReal``, ``getReal``, ``setDer``
and ``doStep`` are C-callable functions with the FMI 2.0 signatures, which
call ``fmi3SetFloat64``, ``fmi3GetFloat64`` (the rates for ``setDer``) and
``fmi3DoStep``; ``slave`` takes the FMI 2.0 calls of the runner
(``setupExperiment``, ``getFMUstate``...).  So the trial runner (and its
native loop) drive either version; :func:`open_cosimulation` picks the one
an FMU file is.
"""

from __future__ import annotations

import ctypes
import os
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from ..errors import FMUError
from .access import FMU, CoSimulation, ModelInfo, extracted, instantiate, read_model
from .build import (
    FMI3_FOLDER,
    PACKAGED_DIR,
    build_dir,
    export_fmus,
    fmu_path,
)

__all__ = ["FMI3_FOLDER", "fmu3_path", "export_fmus3", "fmi_version", "read_model3",
           "read_model_any", "rate_name", "adapter_library", "FMU3", "CoSimulation3",
           "open_cosimulation"]

#: the input derivative orders the FMI 3.0 FMUs take as rate inputs
RATE_ORDERS = (1, 2)
#: the C adapter of the master's calls, built beside the FMI 3.0 FMUs (fmu/fmi3/adapter.c)
ADAPTER_LIBRARY = "libilc_fmi3_adapter.so"
ADAPTER_VERSION = 1

# the FMI 2.0 prototypes of the runner's four calls
_SET_REAL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint),
                             ctypes.c_size_t, ctypes.POINTER(ctypes.c_double))
_SET_DER = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint),
                            ctypes.c_size_t, ctypes.POINTER(ctypes.c_int),
                            ctypes.POINTER(ctypes.c_double))
_DO_STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                            ctypes.c_int)


def rate_name(name: str, order: int) -> str:
    """The FMI 3.0 rate input of input ``name``: ``der_name`` (order 1), ``der2_name`` (2).

    Parameters
    ----------
    name : str
    order : int

    Returns
    -------
    str
    """
    return f"der_{name}" if order == 1 else f"der{order}_{name}"


def export_fmus3(folder: str | os.PathLike) -> list[Path]:
    """Copy the FMI 3.0 FMUs into ``folder`` (``export_fmus(folder, fmi=3)``).

    Parameters
    ----------
    folder : str or Path
        Created when missing.

    Returns
    -------
    list of Path
        The copies (``<folder>/<Model>.fmu``).
    """
    return export_fmus(folder, fmi=3)


def fmi_version(path: str | Path) -> str | None:
    """The ``fmiVersion`` of an FMU file or extracted folder (``"2.0"``, ``"3.0"``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    str or None
        None when ``path`` holds no readable model description (the readers
        of each version say what is wrong with it).
    """
    p = Path(path)
    try:
        if p.is_dir():
            xml = (p / "modelDescription.xml").read_bytes()
        else:
            with zipfile.ZipFile(p) as z:
                xml = z.read("modelDescription.xml")
        return ET.fromstring(xml).get("fmiVersion")
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError, EOFError):
        return None


def fmu3_path(name: str, build: bool = True) -> Path:
    """Path of the FMI 3.0 variant of the FMU called ``name`` (``fmu_path(..., fmi=3)``).

    Parameters
    ----------
    name : str
        ``PLANT`` or ``CLOSED_LOOP``.
    build : bool, optional
        Build in a checkout when the FMU is missing.

    Returns
    -------
    Path

    Raises
    ------
    FMUError
        When the FMU is not there (and cannot be built).
    """
    return fmu_path(name, build, fmi=3)


def read_model3(path: str | Path) -> ModelInfo:
    """Read the model description of an FMI 3.0 FMU file or extracted folder.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ModelInfo
        ``types`` are FMI 3.0's (``"Float64"``, ``"Int32"``); ``parameters``
        the Float64 ones; ``can_interpolate`` whether every input has its rates.

    Raises
    ------
    FMUError
        When it is no FMI 3.0 FMU or its model description cannot be read.
    """
    from fmpy import read_model_description

    path = str(path)
    version = fmi_version(path)
    if version != "3.0":
        raise FMUError(f"{path} is an FMI {version or '(no fmiVersion)'} FMU, not FMI 3.0")
    try:
        md = read_model_description(path)
    except Exception as exc:   # fmpy raises plain exceptions for broken archives
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise FMUError(f"cannot read the FMI 3.0 model description of {path}: {first}") from None
    variables = md.modelVariables
    names = {v.name for v in variables}
    rate_names = {rate_name(u, o) for u in names for o in RATE_ORDERS}
    inputs = [v.name for v in variables if v.causality == "input" and v.name not in rate_names]
    rates = all(rate_name(u, o) in names for u in inputs for o in RATE_ORDERS)
    return ModelInfo(
        path=path, model_description=md,
        value_references={v.name: v.valueReference for v in variables},
        types={v.name: v.type for v in variables},
        parameters={v.name: float(v.start) for v in variables
                    if v.causality == "parameter" and v.type == "Float64"},
        can_interpolate=bool(md.coSimulation is not None and rates))


def read_model_any(path: str | Path) -> ModelInfo:
    """The model description of an FMI 2.0 (:func:`ilc.fmi.access.read_model`) or 3.0 FMU.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ModelInfo

    Raises
    ------
    FMUError
        When ``path`` is no readable FMI 2.0 or 3.0 FMU (the message says which).
    """
    if fmi_version(path) == "3.0":
        return read_model3(path)
    return read_model(path)


class _Adapter(ctypes.Structure):
    """fmu/fmi3/adapter.c's Adapter: the instance, its three functions, the rate table."""

    _fields_ = [("instance", ctypes.c_void_p), ("set_float64", ctypes.c_void_p),
                ("get_float64", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
                ("n_rates", ctypes.c_size_t), ("input_vr", ctypes.POINTER(ctypes.c_uint)),
                ("order", ctypes.POINTER(ctypes.c_int)), ("rate_vr", ctypes.POINTER(ctypes.c_uint))]


_ADAPTERS = {}


def adapter_library():
    """The C adapter (``libilc_fmi3_adapter.so``, loaded once), or None when it is not built.

    Looked for beside the FMI 3.0 FMUs: ``$ILC_FMU_DIR/fmi3``, ``<build>/fmus/fmi3`` and
    the package's ``_fmus/fmi3`` (the newest).

    Returns
    -------
    ctypes.CDLL or None
    """
    folders = [build_dir() / "fmus" / FMI3_FOLDER, PACKAGED_DIR / FMI3_FOLDER]
    env = os.environ.get("ILC_FMU_DIR")
    if env:
        folders.insert(0, Path(env) / FMI3_FOLDER)
    found = [f / ADAPTER_LIBRARY for f in folders if (f / ADAPTER_LIBRARY).is_file()]
    if not found:
        return None
    path = str(max(found, key=lambda p: p.stat().st_mtime))
    if path not in _ADAPTERS:
        lib = ctypes.CDLL(path)
        if lib.ilc_fmi3_adapter_version() != ADAPTER_VERSION:
            raise FMUError(f"{path} is adapter version {lib.ilc_fmi3_adapter_version()}, "
                           f"expected {ADAPTER_VERSION}: rebuild ('ilc build-fmu')")
        _ADAPTERS[path] = lib
    return _ADAPTERS[path]


class FMU3:
    """An FMI 3.0 FMU extracted once, and its co-simulation instances.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file, or a folder it was extracted into.
    info : ModelInfo, optional
        Its model description (:func:`read_model3`), when already read.
    """

    def __init__(self, path, info: ModelInfo | None = None):
        from fmpy import platform_tuple, sharedLibraryExtension

        self.path = str(path)
        self.info = info or read_model3(self.path)
        self.md = self.info.model_description
        self.dir, self._cleanup = extracted(self, self.path, prefix="ilc-fmu3-")
        if self.md.coSimulation is None:
            self.close()
            raise FMUError(f"{self.path} has no co-simulation interface")
        self.name = self.md.coSimulation.modelIdentifier
        binary = Path(self.dir, "binaries", platform_tuple, self.name + sharedLibraryExtension)
        if not binary.is_file():
            self.close()
            raise FMUError(f"{self.path} has no binary for this platform ({binary.name} in "
                           f"binaries/{platform_tuple})")
        self.vr = {n: r for n, r in self.info.value_references.items()
                   if self.info.types[n] == "Float64"}

    def cosimulation(self, instance_name: str = "ilc") -> CoSimulation3:
        """The master's co-simulation fast path (instantiated, not initialised).

        Parameters
        ----------
        instance_name : str, optional

        Returns
        -------
        CoSimulation3
        """
        from fmpy.fmi3 import FMU3Slave

        slave = instantiate(FMU3Slave, self.md, self.dir, self.path, self.name, instance_name,
                            "fmi3InstantiateCoSimulation")
        return CoSimulation3(self, slave)

    def close(self):
        """Remove the extracted files (when this object extracted them)."""
        if self._cleanup is not None:
            self._cleanup()
            self._cleanup = None


class _Slave3:
    """The FMI 2.0 calls the trial runner makes, on an fmpy ``FMU3Slave``.

    ``setupExperiment`` keeps its arguments for ``enterInitializationMode``
    (FMI 3.0 gives them there); FMU-state calls keep FMI 2.0's names.
    """

    def __init__(self, slave):
        self._slave = slave
        self._experiment = {"tolerance": None, "startTime": 0.0, "stopTime": None}

    def setupExperiment(self, tolerance=None, startTime=0.0, stopTime=None):  # noqa: N802, N803
        self._experiment = {"tolerance": tolerance, "startTime": startTime, "stopTime": stopTime}

    def enterInitializationMode(self):  # noqa: N802
        self._slave.enterInitializationMode(**self._experiment)

    def getFMUstate(self):  # noqa: N802
        return self._slave.getFMUState()

    def setFMUstate(self, state):  # noqa: N802
        self._slave.setFMUState(state)

    def freeFMUstate(self, state):  # noqa: N802
        self._slave.freeFMUState(state)

    def __getattr__(self, name):   # exitInitializationMode, reset, terminate, freeInstance...
        return getattr(self._slave, name)


class CoSimulation3(CoSimulation):
    """One FMI 3.0 co-simulation instance with the FMI 2.0 fast-path interface.

    ``vr`` and ``close`` are :class:`ilc.fmi.CoSimulation`'s (``slave`` forwards
    ``terminate`` and ``freeInstance`` to fmpy's instance).

    Attributes
    ----------
    fmu : FMU3
    slave : object
        The runner's FMI 2.0 calls on the fmpy ``FMU3Slave``.
    c : ctypes.c_void_p
        The instance.
    setReal, getReal, setDer, doStep : ctypes function pointers
        FMI 2.0 prototypes over ``fmi3SetFloat64``, ``fmi3GetFloat64`` and
        ``fmi3DoStep``; ``setDer`` sets the rate inputs of the given inputs.
        The C adapter's functions (``c`` is then its Adapter) when it is
        built (:func:`adapter_library`), else Python callbacks.
    can_interpolate : bool
        Whether every input has its rate inputs.
    adapter : str
        ``"C"`` or ``"Python"``: which of the two.
    """

    fmi_version = "3.0"

    def __init__(self, fmu: FMU3, slave):
        self.fmu, self.path = fmu, fmu.path
        self._fmpy = slave
        self.slave = _Slave3(slave)
        self.can_interpolate = fmu.info.can_interpolate
        dll = slave.dll
        lib = ctypes.CDLL(dll._name, handle=dll._handle)
        set64, get64, step = lib.fmi3SetFloat64, lib.fmi3GetFloat64, lib.fmi3DoStep
        for fn in (set64, get64):
            fn.restype = ctypes.c_int
            fn.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                           ctypes.POINTER(ctypes.c_double), ctypes.c_size_t]
        step.restype = ctypes.c_int
        step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool] \
            + [ctypes.POINTER(ctypes.c_bool)] * 3 + [ctypes.POINTER(ctypes.c_double)]
        vrs = fmu.info.value_references
        # (input value reference, order) -> value reference of its rate input
        self._rate_vr = {(vrs[u], o): vrs[rate_name(u, o)] for u in vrs for o in RATE_ORDERS
                         if rate_name(u, o) in vrs}
        adapter = adapter_library()
        if adapter is not None:
            self._bind_adapter(adapter, slave, set64, get64, step)
        else:
            self._bind_callbacks(slave, set64, get64, step)
        self.closed = False
        self.used = False

    def _bind_adapter(self, lib, slave, set64, get64, step):
        """The four calls as the C adapter's functions; ``c`` is the Adapter."""
        pairs = list(self._rate_vr.items())
        n = max(len(pairs), 1)
        self._tables = ((ctypes.c_uint * n)(*[vr for (vr, _), _ in pairs]),
                        (ctypes.c_int * n)(*[o for (_, o), _ in pairs]),
                        (ctypes.c_uint * n)(*[r for _, r in pairs]))

        def address(fn):
            return ctypes.cast(fn, ctypes.c_void_p).value

        self._adapter = _Adapter(slave.component, address(set64), address(get64), address(step),
                                 len(pairs), *self._tables)
        self.c = ctypes.c_void_p(ctypes.addressof(self._adapter))
        self.setReal = lib.ilc_fmi3_set_real
        self.getReal = lib.ilc_fmi3_get_real
        self.setDer = lib.ilc_fmi3_set_derivatives
        self.doStep = lib.ilc_fmi3_do_step
        for fn in (self.setReal, self.getReal, self.setDer, self.doStep):
            fn.restype = ctypes.c_int
        self.adapter = "C"

    def _bind_callbacks(self, slave, set64, get64, step):
        """Without the C adapter: the four calls as C-callable Python functions."""
        self.c = ctypes.c_void_p(slave.component)
        self._rate_arrays = {}
        flags = [ctypes.c_bool() for _ in range(3)]
        last = ctypes.c_double()
        step_out = [ctypes.byref(f) for f in flags] + [ctypes.byref(last)]

        def set_real(c, vr, n, values):
            return set64(c, vr, n, values, n)

        def get_real(c, vr, n, values):
            return get64(c, vr, n, values, n)

        def set_der(c, vr, n, order, values):
            rates = self._rates_of(vr, n, order)
            if rates is None:
                return 3   # fmi3Error: no rate input for one of them
            return set64(c, rates, n, values, n)

        def do_step(c, t, h, no_set_prior):
            return step(c, t, h, bool(no_set_prior), *step_out)

        # C-callable, so the native trial loop can call them as it calls FMI 2.0 functions
        self.setReal = _SET_REAL(set_real)
        self.getReal = _SET_REAL(get_real)
        self.setDer = _SET_DER(set_der)
        self.doStep = _DO_STEP(do_step)
        self.adapter = "Python"

    def _rates_of(self, vr, n, order):
        """The rate inputs of (input, order) pairs, as a cached array; None if one is missing."""
        key = ctypes.string_at(vr, 4 * n) + ctypes.string_at(order, 4 * n)
        rates = self._rate_arrays.get(key)
        if rates is None:
            try:
                refs = [self._rate_vr[(vr[i], order[i])] for i in range(n)]
            except KeyError:
                return None
            rates = self._rate_arrays[key] = (ctypes.c_uint * max(n, 1))(*refs)
        return rates



def open_cosimulation(path, info: ModelInfo | None = None,
                      instance_name: str = "ilc") -> CoSimulation | CoSimulation3:
    """The master's co-simulation instance of an FMU, FMI 2.0 or 3.0.

    Parameters
    ----------
    path : str or Path
    info : ModelInfo, optional
        Its model description, when already read.
    instance_name : str, optional

    Returns
    -------
    ilc.fmi.access.CoSimulation or CoSimulation3
    """
    if fmi_version(path) == "3.0":
        if info is not None and info.model_description.fmiVersion != "3.0":
            info = None
        return FMU3(path, info=info).cosimulation(instance_name)
    return FMU(path, info=info).cosimulation(instance_name)
