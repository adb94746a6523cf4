"""One way into an FMU: its model description, its extracted folder and its instances.

:func:`read_model` reads a model description once (:class:`ModelInfo`:
variables, value references, parameter defaults, capabilities).
:class:`FMU` extracts an FMU once and makes instances from it: fmpy's
:class:`~fmpy.fmi2.FMU2Slave` and :class:`~fmpy.fmi2.FMU2Model` set up and
initialised (:meth:`FMU.slave`, :meth:`FMU.model`), the master's
co-simulation fast path (:meth:`FMU.cosimulation`, :class:`CoSimulation`)
and the model-exchange right-hand side (:meth:`FMU.model_exchange`,
:class:`ModelExchange`).  Tests, benchmarks and importer runners use it too.
"""

from __future__ import annotations

import contextlib
import ctypes
import shutil
import tempfile
import weakref
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ConfigurationError, FMUError
from ..plant.vocabulary import INPUT_NAMES, N_STATES, STATE_NAMES

__all__ = ["ModelInfo", "read_model", "FMU", "CoSimulation", "ModelExchange",
           "FMI_VERSION"]

#: the FMI version this package drives
FMI_VERSION = "2.0"


@dataclass(frozen=True)
class ModelInfo:
    """What a model description says, read once.

    Attributes
    ----------
    path : str
    model_description : fmpy.model_description.ModelDescription
    value_references : dict
        ``{name: value reference}`` of every variable.
    types : dict
        ``{name: "Real" | "Integer" | ...}``.
    parameters : dict
        Start values of the real parameters.
    can_interpolate : bool
        Co-simulation ``canInterpolateInputs``.
    """

    path: str
    model_description: object
    value_references: dict
    types: dict
    parameters: dict
    can_interpolate: bool

    def has(self, *names: str) -> bool:
        """Whether the FMU declares every one of ``names``."""
        return all(n in self.value_references for n in names)

    def vr(self, names) -> list[int]:
        """Value references of ``names``; an error naming the missing ones."""
        missing = [n for n in names if n not in self.value_references]
        if missing:
            raise ConfigurationError(f"{self.path} has no variable(s) {', '.join(missing)}")
        return [self.value_references[n] for n in names]


def read_model(path: str | Path) -> ModelInfo:
    """Read the model description of an FMU file or extracted folder.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file, or a folder it was extracted into.

    Returns
    -------
    ModelInfo

    Raises
    ------
    FMUError
        When ``path`` does not exist or holds no readable model description.
    """
    from fmpy import read_model_description

    path = str(path)
    _check_fmi_version(path, _model_description_bytes(path))
    try:
        md = read_model_description(path)
    except Exception as exc:   # fmpy raises plain exceptions for broken archives
        lines = str(exc).strip().splitlines() or [type(exc).__name__]
        more = f" (and {len(lines) - 2} more)" if len(lines) > 2 else ""
        raise FMUError(f"cannot read the model description of {path}: "
                       f"{' '.join(lines[:2])}{more}") from None
    variables = md.modelVariables
    cs = md.coSimulation
    return ModelInfo(
        path=path, model_description=md,
        value_references={v.name: v.valueReference for v in variables},
        types={v.name: v.type for v in variables},
        parameters={v.name: float(v.start) for v in variables
                    if v.causality == "parameter" and v.type == "Real"},
        can_interpolate=bool(cs is not None and getattr(cs, "canInterpolateInputs", False)))


def _model_description_bytes(path: str) -> bytes:
    """The ``modelDescription.xml`` of an FMU file or folder; an error naming the defect."""
    p = Path(path)
    if not p.exists():
        raise FMUError(f"FMU not found: {path}")
    try:
        if p.is_dir():
            md = p / "modelDescription.xml"
            if not md.is_file():
                raise FMUError(f"{path} is a folder without modelDescription.xml (not an "
                               f"extracted FMU)")
            return md.read_bytes()
        if not zipfile.is_zipfile(p):
            raise FMUError(f"{path} is not an FMU: not a zip archive")
        with zipfile.ZipFile(p) as z:
            if "modelDescription.xml" not in z.namelist():
                raise FMUError(f"{path} is not an FMU: the archive has no modelDescription.xml")
            return z.read("modelDescription.xml")
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise FMUError(f"cannot read the FMU {path}: {exc}") from None


def _check_fmi_version(path: str, xml: bytes) -> None:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise FMUError(f"{path}: its modelDescription.xml is not well-formed XML "
                       f"({exc})") from None
    version = root.get("fmiVersion")
    if version != FMI_VERSION:
        raise FMUError(f"{path} is an FMI {version or '(no fmiVersion)'} FMU, not FMI "
                       f"{FMI_VERSION}")


def _binary(folder: str, model_identifier: str) -> Path:
    """The shared library of ``model_identifier`` for this platform in an FMU folder."""
    from fmpy import platform, sharedLibraryExtension

    return Path(folder) / "binaries" / platform / f"{model_identifier}{sharedLibraryExtension}"


def extracted(owner, path: str, folder=None, prefix: str = "ilc-fmu-"):
    """``(folder, cleanup)``: an FMU file extracted for ``owner`` (a folder is used as it is).

    ``cleanup`` removes a temporary folder this made (None otherwise): called
    by the owner's ``close()``, else when ``owner`` is collected or the
    interpreter exits (a failed instantiation, a SIGTERM), so extracted
    folders never leak.

    Raises
    ------
    FMUError
        When the archive cannot be extracted.
    """
    from fmpy import extract

    if Path(path).is_dir():
        return path, None
    target = str(folder) if folder is not None else tempfile.mkdtemp(prefix=prefix)
    cleanup = (None if folder is not None
               else weakref.finalize(owner, shutil.rmtree, target, True))
    try:
        return extract(path, target), cleanup
    except Exception as exc:
        if cleanup is not None:
            cleanup()
        raise FMUError(f"cannot extract the FMU {path}: {exc}") from None


def instantiate(kind, md, folder: str, path: str, model_identifier: str, instance_name: str,
                call: str):
    """An fmpy instance of ``kind`` (FMI 2.0 or 3.0), instantiated; failures as one line.

    Parameters
    ----------
    kind : type
        ``FMU2Slave``, ``FMU2Model`` or ``FMU3Slave``.
    md : fmpy ModelDescription
    folder, path : str
        The extracted folder, and the FMU as named in messages.
    model_identifier, instance_name : str
    call : str
        The FMI function named when instantiation fails.

    Raises
    ------
    FMUError
        When the binary cannot be loaded or the instantiation fails.
    """
    try:
        inst = kind(guid=md.guid, unzipDirectory=folder, modelIdentifier=model_identifier,
                    instanceName=instance_name)
    except Exception as exc:          # fmpy: a library it cannot load
        raise FMUError(f"cannot load the binary of {path}: {exc}") from None
    try:
        inst.instantiate()
    except Exception:
        with contextlib.suppress(Exception):
            inst.freeLibrary()
        raise FMUError(f"{call} of {path} failed (the FMU's log says why, e.g. a GUID that "
                       f"is not its binary's)") from None
    return inst


class FMU:
    """An FMU extracted once, and the instances made from it.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file, or a folder it was extracted into.
    folder : str or Path, optional
        Where to extract it (default: a new temporary folder, removed by
        :meth:`close`).
    info : ModelInfo, optional
        Its model description, when already read.
    """

    def __init__(self, path, folder=None, info: ModelInfo | None = None):
        self.path = str(path)
        self.info = info or read_model(self.path)
        self.md = self.info.model_description
        iface = self.md.coSimulation or self.md.modelExchange
        self.name = iface.modelIdentifier if iface is not None else self.md.modelName
        self.dir, self._cleanup = extracted(self, self.path, folder)
        if iface is not None and not _binary(self.dir, iface.modelIdentifier).is_file():
            found = sorted(str(b.relative_to(self.dir))
                           for b in (Path(self.dir) / "binaries").glob("*/*")) \
                if (Path(self.dir) / "binaries").is_dir() else []
            self.close()
            raise FMUError(f"{self.path} has no binary for this platform "
                           f"({_binary('', iface.modelIdentifier)}); it has "
                           f"{', '.join(found) if found else 'no binaries'}")
        self.var = {v.name: v for v in self.md.modelVariables}
        self.vr = {n: r for n, r in self.info.value_references.items()
                   if self.info.types[n] == "Real"}
        self.ivr = {n: r for n, r in self.info.value_references.items()
                    if self.info.types[n] == "Integer"}
        self.params = dict(self.info.parameters)

    def _slave(self, instance_name):
        from fmpy.fmi2 import FMU2Slave

        if self.md.coSimulation is None:
            raise FMUError(f"{self.path} has no co-simulation interface")
        return self._instantiate(FMU2Slave, self.md.coSimulation.modelIdentifier,
                                 instance_name or self.name)

    def _instantiate(self, kind, model_identifier: str, instance_name: str):
        """An fmpy instance of ``kind``; failures as :class:`FMUError` naming the FMU."""
        return instantiate(kind, self.md, self.dir, self.path, model_identifier, instance_name,
                           "fmi2Instantiate")

    def setup(self, inst, params: Mapping[str, float] | None = None,
              tolerance: float | None = None, start_time: float = 0.0) -> None:
        """Set up and initialise an instance (again, e.g. after ``reset``).

        Parameters
        ----------
        inst : fmpy.fmi2.FMU2Slave or fmpy.fmi2.FMU2Model
            An instantiated instance of this FMU.
        params : mapping, optional
            ``{name: value}`` of real variables set in initialisation mode.
        tolerance : float, optional
            Relative tolerance for ``fmi2SetupExperiment`` (None: the FMU's default).
        start_time : float, optional
            Start time for ``fmi2SetupExperiment``.
        """
        inst.setupExperiment(tolerance=tolerance, startTime=start_time)
        inst.enterInitializationMode()
        if params:
            inst.setReal([self.vr[k] for k in params], [float(v) for v in params.values()])
        inst.exitInitializationMode()

    def slave(self, params: Mapping[str, float] | None = None, tolerance: float | None = None,
              start_time: float = 0.0, instance_name: str | None = None):
        """An instantiated, initialised co-simulation instance.

        Parameters
        ----------
        params : mapping, optional
            Real variables set in initialisation mode (see :meth:`setup`).
        tolerance : float, optional
            Relative tolerance for ``fmi2SetupExperiment``.
        start_time : float, optional
            Start time for ``fmi2SetupExperiment``.
        instance_name : str, optional
            Default: the model identifier.

        Returns
        -------
        fmpy.fmi2.FMU2Slave

        Raises
        ------
        FMUError
            If the FMU has no co-simulation interface.
        """
        s = self._slave(instance_name)
        self.setup(s, params, tolerance, start_time)
        return s

    def model(self, params: Mapping[str, float] | None = None,
              instance_name: str | None = None):
        """An instantiated, initialised model-exchange instance in continuous-time mode.

        Parameters
        ----------
        params : mapping, optional
            Real variables set in initialisation mode (see :meth:`setup`).
        instance_name : str, optional
            Default: the model identifier with ``_me`` appended.

        Returns
        -------
        fmpy.fmi2.FMU2Model

        Raises
        ------
        FMUError
            If the FMU does not support model exchange.
        """
        from fmpy.fmi2 import FMU2Model

        if self.md.modelExchange is None:
            raise FMUError(f"{self.path} does not support model exchange")
        m = self._instantiate(FMU2Model, self.md.modelExchange.modelIdentifier,
                              instance_name or self.name + "_me")
        self.setup(m, params, None, 0.0)
        m.enterContinuousTimeMode()
        return m

    def cosimulation(self, instance_name: str = "ilc") -> CoSimulation:
        """The master's co-simulation fast path (instantiated, not initialised).

        Parameters
        ----------
        instance_name : str, optional
            Name of the FMU instance.

        Returns
        -------
        CoSimulation
        """
        return CoSimulation(self, self._slave(instance_name))

    def model_exchange(self, params: Mapping[str, float] | None = None) -> ModelExchange:
        """The plant's right-hand side and Jacobian through model exchange.

        Parameters
        ----------
        params : mapping, optional
            Parameter values set in initialisation mode (any FMU parameter).

        Returns
        -------
        ModelExchange
            Close it (or use it as a context manager) to free the instance.
        """
        return ModelExchange(self, params)

    def steps_counter(self):
        """Value reference of the internal-step counter, if the FMU exposes one."""
        for name, vr in self.ivr.items():
            if "step" in name and "reject" not in name:
                return vr
        return None

    def close(self):
        """Remove the extracted files (when this object extracted them)."""
        if self._cleanup is not None:
            self._cleanup()
            self._cleanup = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class CoSimulation:
    """One co-simulation instance with the stepping loops' fast FMI calls.

    The loops call four FMI functions through fresh ctypes function objects
    of the already loaded library, without argtypes: every argument is passed
    as a prebuilt ctypes object, which skips ctypes' per-call argument
    conversion (about 3x cheaper per call).

    Attributes
    ----------
    fmu : FMU
    slave : fmpy.fmi2.FMU2Slave
    c : ctypes.c_void_p
        The component.
    setReal, getReal, setDer, doStep : ctypes functions
    """

    def __init__(self, fmu: FMU, slave):
        self.fmu, self.slave = fmu, slave
        self.path = fmu.path
        self.can_interpolate = fmu.info.can_interpolate
        dll = slave.dll
        lib = ctypes.CDLL(dll._name, handle=dll._handle)
        self.c = ctypes.c_void_p(slave.component)
        self.setReal = lib.fmi2SetReal
        self.getReal = lib.fmi2GetReal
        self.setDer = lib.fmi2SetRealInputDerivatives
        self.doStep = lib.fmi2DoStep
        for fn in (self.setReal, self.getReal, self.setDer, self.doStep):
            fn.restype = ctypes.c_int
        self.closed = False
        self.used = False      # set by the first initialisation: later users reset first

    def vr(self, names) -> list[int]:
        """Value references of ``names`` (an error naming missing ones)."""
        return self.fmu.info.vr(names)

    def close(self):
        """Terminate and free the instance, then the extracted files."""
        if self.closed:
            return
        self.closed = True
        try:
            # never initialised: free it directly (fmi2Terminate is not allowed before);
            # an instance in the error state cannot terminate: free it anyway
            if self.used:
                with contextlib.suppress(Exception):
                    self.slave.terminate()
            self.slave.freeInstance()
        finally:
            self.fmu.close()


class ModelExchange:
    """Model-exchange access to the plant FMU's right-hand side.

    Instantiates the FMU once (continuous-time mode) and then evaluates
    ``f(x, u)`` with ``setTime``, ``setContinuousStates``, ``setReal`` and
    ``getDerivatives``; :meth:`jacobian` uses ``fmi2GetDirectionalDerivative``.
    Use as a context manager or call :meth:`close`.

    Parameters
    ----------
    fmu : FMU
    params : dict, optional
        Parameter values set in initialisation mode (any FMU parameter).
    """

    def __init__(self, fmu: FMU, params=None):
        md = fmu.md
        for name in STATE_NAMES + INPUT_NAMES:
            if name not in fmu.vr:
                raise FMUError(f"FMU {fmu.path} has no variable {name!r}")
        for name in params or {}:
            if name not in fmu.vr:
                raise ConfigurationError(f"FMU {fmu.path} has no parameter {name!r}")
        self.state_names = [d.variable.derivative.name for d in md.derivatives]
        if self.state_names != list(STATE_NAMES):
            raise FMUError(f"FMU states are {self.state_names}, expected {list(STATE_NAMES)}")
        self.fmu = fmu
        self._deriv_vr = [d.variable.valueReference for d in md.derivatives]
        self._state_vr = [fmu.vr[n] for n in STATE_NAMES]
        self._input_vr = [fmu.vr[n] for n in INPUT_NAMES]
        self.provides_directional_derivative = bool(
            md.modelExchange.providesDirectionalDerivative)
        self._model = fmu.model(params, instance_name="linearize")
        self._closed = False

    def derivatives(self, x: ArrayLike, u: ArrayLike, t: float = 0.0) -> np.ndarray:
        """``f(x, u)`` from ``fmi2GetDerivatives``.

        Parameters
        ----------
        x : array_like, shape (4,)
            State ``[theta1, theta2, omega1, omega2]``.
        u : array_like, shape (2,)
            Both torques ``[tau_pivot, tau_motor]``.
        t : float, optional
            Time.

        Returns
        -------
        ndarray, shape (4,)
        """
        m = self._model
        m.setTime(float(t))
        m.setContinuousStates((ctypes.c_double * N_STATES)(*np.asarray(x, float).ravel()),
                              N_STATES)
        m.setReal(self._input_vr, [float(v) for v in u])
        dx = (ctypes.c_double * N_STATES)()
        m.getDerivatives(dx, N_STATES)
        return np.array(dx[:])

    def jacobian(self, x: ArrayLike | None = None, u: ArrayLike | None = None,
                 t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """``A`` and ``B`` (both torques) from ``fmi2GetDirectionalDerivative``.

        Parameters
        ----------
        x : array_like, shape (4,), optional
            Operating point (default: the upright, zeros).
        u : array_like, shape (2,), optional
            Operating torques ``[tau_pivot, tau_motor]`` (default zeros).
        t : float, optional
            Time.

        Returns
        -------
        A : ndarray, shape (4, 4)
        B : ndarray, shape (4, 2)

        Raises
        ------
        FMUError
            If the FMU does not provide directional derivatives.
        """
        if not self.provides_directional_derivative:
            raise FMUError(f"{self.fmu.path} does not provide directional derivatives")
        x = np.zeros(N_STATES) if x is None else x
        u = np.zeros(len(INPUT_NAMES)) if u is None else u
        self.derivatives(x, u, t)  # sets the operating point
        known = self._state_vr + self._input_vr
        J = np.zeros((N_STATES, len(known)))
        for j in range(len(known)):
            seed = np.zeros(len(known))
            seed[j] = 1.0
            J[:, j] = self._model.getDirectionalDerivative(self._deriv_vr, known, list(seed))
        return J[:, :N_STATES], J[:, N_STATES:]

    def close(self):
        """Free the instance and the extracted files."""
        if not self._closed:
            self._closed = True
            try:
                self._model.terminate()
                self._model.freeInstance()
            finally:
                self.fmu.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
