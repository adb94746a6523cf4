"""The native trial loop: a whole trial in C over the FMU's own FMI functions.

The project's small C library ``libilc_trial.so`` (``fmu/native``, built by
the same CMake as the FMUs, ``ilc build-fmu``, and shipped beside them in
``ilc/_fmus``) runs every communication step of a trial without returning to
Python: it is handed the function pointers of the FMU library fmpy loaded
(``fmi2SetReal``, ``fmi2GetReal``, ``fmi2SetRealInputDerivatives``,
``fmi2DoStep``), the component and the runner's preallocated numpy buffers.
Its calls, their order, the status handling and the sampled controller's
arithmetic are those of the Python loops of :class:`~ilc.master.TrialRunner`,
so both give bitwise the same outputs.  The FMU's log messages still reach
fmpy's logger callback, which the FMU calls itself.

:func:`native_loop` loads the library once (None when it is not built);
:func:`resolve_loop` turns ``"auto" | "native" | "python"`` into the loop a
runner uses.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import ConfigurationError
from ..fmi.build import PACKAGED_DIR, build_dir
from ..fmi.interpolation import _stencil

__all__ = ["LIBRARY_NAME", "LOOPS", "LOOP_ENV", "NativeLoop", "TrialFailure", "library_path",
           "native_loop", "resolve_loop", "default_loop"]

#: the library's file name (in ``<build dir>/fmus`` or ``ilc/_fmus``)
LIBRARY_NAME = "libilc_trial.so"
#: the trial loops a runner can use
LOOPS = ("auto", "native", "python")
#: environment variable giving the default loop (``ilc run --trial-loop`` sets it)
LOOP_ENV = "ILC_TRIAL_LOOP"
#: the interface version this module speaks (``ILC_TRIAL_LOOP_VERSION`` of trial_loop.h)
_VERSION = 2
#: the oldest it still loads: version 1 lacks only the controller's ``previous_gain`` (appended
#: to the structure, which version 1 does not read), so it runs any controller without one
_OLDEST = 1
_MAX_CHANNELS = 16

#: ``where`` codes of trial_loop.h
FAILED_ARGUMENTS, FAILED_START, FAILED_STEP, FAILED_EXCHANGE, FAILED_READ = 1, 2, 3, 4, 5


class _Failure(ctypes.Structure):
    _fields_ = [("status", ctypes.c_int), ("where", ctypes.c_int), ("step", ctypes.c_long)]


class _Controller(ctypes.Structure):
    _fields_ = [("n_measured", ctypes.c_size_t),
                ("gain", ctypes.c_void_p), ("weight", ctypes.c_void_p),
                ("reference", ctypes.c_void_p), ("quantum", ctypes.c_void_p),
                ("noise", ctypes.c_void_p),
                ("period", ctypes.c_int), ("delay", ctypes.c_int),
                ("previous_gain", ctypes.c_void_p)]


class TrialFailure(NamedTuple):
    """A failed native trial.

    Attributes
    ----------
    status : int
        The OR-ed FMI status of the failing step's calls.
    where : int
        Which exchange failed (a ``FAILED_*`` code of trial_loop.h).
    step : int or None
        The step index (None before the first step).
    """

    status: int
    where: int
    step: int | None


def library_path() -> Path | None:
    """The native loop library to load, or None when none is built.

    The newest of ``$ILC_FMU_DIR``, the checkout's build (``<build dir>/fmus``)
    and the package's ``ilc/_fmus`` that holds :data:`LIBRARY_NAME`.

    Returns
    -------
    Path or None
    """
    folders = [build_dir() / "fmus", PACKAGED_DIR]
    env = os.environ.get("ILC_FMU_DIR")
    if env:
        folders.insert(0, Path(env))
    found = [f / LIBRARY_NAME for f in folders if (f / LIBRARY_NAME).is_file()]
    return max(found, key=lambda p: p.stat().st_mtime) if found else None


def _pointer(array) -> ctypes.c_void_p | None:
    return None if array is None else ctypes.c_void_p(array.ctypes.data)


def _doubles(array, shape, what):
    """``array`` as a C-contiguous float64 array of ``shape`` (no copy when it already is)."""
    a = np.ascontiguousarray(array, dtype=np.float64)
    if a.shape != shape:
        raise ConfigurationError(f"{what} must have shape {shape}, got {a.shape}")
    return a


class NativeLoop:
    """The loaded native trial loop library.

    Parameters
    ----------
    path : str or Path
        ``libilc_trial.so``.

    Raises
    ------
    OSError
        When the library cannot be loaded.
    ConfigurationError
        When it speaks another interface version (rebuild: ``ilc build-fmu``).

    Attributes
    ----------
    version : int
        Its interface version.
    """

    def __init__(self, path):
        self.path = str(path)
        lib = ctypes.CDLL(self.path)
        lib.ilc_trial_loop_version.restype = ctypes.c_int
        version = lib.ilc_trial_loop_version()
        if not _OLDEST <= version <= _VERSION:
            raise ConfigurationError(f"{self.path} is the native trial loop version {version}, "
                                     f"this package needs {_VERSION}: rebuild ('ilc build-fmu')")
        self.version = version
        p, size, dbl = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_double
        self._open = lib.ilc_trial_open
        self._open.restype = ctypes.c_int
        self._open.argtypes = [p, p, size, p, dbl, p, size, p, p, p, size, p, p, size, p, p]
        self._sampled = lib.ilc_trial_sampled
        self._sampled.restype = ctypes.c_int
        self._sampled.argtypes = [p, p, size, p, dbl, p, size, p, p, p, p, size, p, p, size, p,
                                  p, p]
        self._polynomials = lib.ilc_input_polynomials
        self._polynomials.restype = ctypes.c_int
        self._polynomials.argtypes = [p, size, size, dbl, ctypes.c_int, dbl, dbl, p, p, size]

    def input_polynomials(self, u, h, order, out, du_column, d2u_column):
        """:func:`ilc.fmi.interpolation.input_polynomials` bit for bit, written into ``out``.

        Parameters
        ----------
        u : ndarray, shape (N+1, m)
            Node samples (finite).
        h : float
        order : {0, 1, 2}
        out : ndarray, shape (N+1, k)
            C-contiguous float64; the first derivatives go to columns ``du_column`` to
            ``du_column + m``, the second to ``d2u_column`` on.
        du_column, d2u_column : int
        """
        u = np.ascontiguousarray(u, dtype=np.float64)
        rows, m = u.shape
        if (out.dtype != np.float64 or not out.flags.c_contiguous or out.shape[0] != rows
                or not out.flags.writeable
                or max(du_column, d2u_column) + m > out.shape[1] or min(du_column,
                                                                         d2u_column) < 0):
            raise ConfigurationError(f"input_polynomials: out must be writeable C-contiguous "
                                     f"float64 with {rows} rows and room for {m} columns at "
                                     f"{du_column} and {d2u_column}, got {out.dtype} "
                                     f"{out.shape}")
        _, (_, db), (_, dc) = _stencil(rows, h, order)   # the divisors' one definition
        base, item = out.ctypes.data, out.itemsize
        if self._polynomials(_pointer(u), rows, m, h, order, db, dc,
                             ctypes.c_void_p(base + item * du_column),
                             ctypes.c_void_p(base + item * d2u_column), out.shape[1]):
            raise ConfigurationError(f"input_polynomials: {rows} nodes cannot carry order "
                                     f"{order}")

    @staticmethod
    def functions(instance) -> ctypes.Array:
        """The four FMI function pointers of a :class:`~ilc.fmi.access.CoSimulation`.

        Parameters
        ----------
        instance : ilc.fmi.access.CoSimulation

        Returns
        -------
        ctypes array of 4 void pointers
            ``fmi2SetReal``, ``fmi2GetReal``, ``fmi2SetRealInputDerivatives``, ``fmi2DoStep``.
        """
        fns = (instance.setReal, instance.getReal, instance.setDer, instance.doStep)
        return (ctypes.c_void_p * 4)(*(ctypes.cast(f, ctypes.c_void_p).value for f in fns))

    @staticmethod
    def _failure(status, failure):
        if status <= 1:
            return None
        return TrialFailure(failure.status, failure.where,
                            None if failure.step < 0 else int(failure.step))

    def run_open(self, functions, component, t, h, vr_in, values, vr_der, order, n_der,
                 derivatives, vr_out, outputs) -> TrialFailure | None:
        """A trial whose inputs are known in advance (set, derivatives, step, get per step).

        Parameters
        ----------
        functions : ctypes array
            :meth:`functions` of the instance.
        component : ctypes.c_void_p
            The FMU component.
        t : ndarray, shape (N+1,)
            Node times (``t[i]`` is step ``i``'s communication point).
        h : float
            Communication step.
        vr_in, vr_der, vr_out : ctypes unsigned int arrays
            Value references of the inputs, of the derivatives (``2 n_in``), of the outputs.
        values : ndarray, shape (N+1, n_in)
            Input values per node.
        order : ctypes int array
            Derivative orders of ``vr_der``.
        n_der : int
            Derivatives set per node (0: none).
        derivatives : ndarray, shape (N+1, n_der) or (N+1, 2 n_in)
        outputs : ndarray, shape (N+1, n_out)
            Filled in place.

        Returns
        -------
        TrialFailure or None
            None when every step succeeded.
        """
        fail = _Failure()
        n_in, n_out = values.shape[1], outputs.shape[1]
        self._check(t, values, outputs, derivatives if n_der else None, n_der)
        self._check_references(vr_in, n_in, vr_der, order, n_der, vr_out, n_out)
        status = self._open(functions, component, t.size - 1, _pointer(t), h, vr_in, n_in,
                            _pointer(values), vr_der, order, n_der, _pointer(derivatives),
                            vr_out, n_out, _pointer(outputs), ctypes.byref(fail))
        return self._failure(status, fail)

    @property
    def has_previous_output(self) -> bool:
        """Whether the library runs a controller's ``previous_gain`` (interface version 2)."""
        return self.version >= 2

    def run_sampled(self, functions, component, t, h, vr_in, values, base, vr_der, order,
                    n_der, derivatives, vr_out, outputs, gain, weight, reference,
                    quantum=None, noise=None, period=1, delay=0,
                    previous_gain=None) -> TrialFailure | None:
        """A trial with the linear sampled controller in the loop.

        Per node ``i`` the controller (every ``period`` steps) measures the first
        ``m`` outputs (quantised to ``quantum``, plus ``noise``), computes
        ``c = weight_i K (reference_i - measured) - previous_gain c'`` over the
        non-zero gains (``c'`` its output of the previous sample) and holds it
        (applied one sample later when ``delay`` is 1); the inputs are
        ``base_i + c``, written into ``values``.

        Parameters
        ----------
        functions, component, t, h, vr_in, vr_der, order, n_der, derivatives, vr_out, outputs
            As in :meth:`run_open`.
        values : ndarray, shape (N+1, n_in)
            Filled in place with the applied inputs.
        base : ndarray, shape (N+1, n_in)
            The inputs without feedback.
        gain : ndarray, shape (n_in, m)
        weight : ndarray, shape (N+1,)
        reference : ndarray, shape (N+1, m)
        quantum : ndarray, shape (m,), optional
            Quantisation steps (0: none).
        noise : ndarray, shape (N+1, m), optional
            Measurement noise.
        period : int
            Communication steps per controller sample.
        delay : {0, 1}
            Controller samples between a measurement and its output.
        previous_gain : ndarray, shape (n_in, n_in), optional
            Gain on the controller's previous output (None: none).

        Returns
        -------
        TrialFailure or None

        Raises
        ------
        ConfigurationError
            For a buffer of the wrong shape, or a ``previous_gain`` given to a
            version-1 library.
        """
        rows, n_in = values.shape
        gain = _doubles(gain, (n_in, np.shape(gain)[1]), "gain")
        m = gain.shape[1]
        if n_in > _MAX_CHANNELS or m > min(_MAX_CHANNELS, outputs.shape[1]):
            raise ConfigurationError(f"the native loop feeds back at most {_MAX_CHANNELS} of the "
                                     f"outputs into {_MAX_CHANNELS} inputs, got {m} into {n_in}")
        weight = _doubles(weight, (rows,), "weight")
        reference = _doubles(reference, (rows, m), "reference")
        base = _doubles(base, (rows, n_in), "base")
        quantum = None if quantum is None else _doubles(quantum, (m,), "quantum")
        noise = None if noise is None else _doubles(noise, (rows, m), "noise")
        if previous_gain is not None:
            if not self.has_previous_output:
                raise ConfigurationError(f"{self.path} is the native trial loop version "
                                         f"{self.version}, without the previous-output gain: "
                                         f"rebuild ('ilc build-fmu')")
            previous_gain = _doubles(previous_gain, (n_in, n_in), "previous_gain")
        self._check(t, values, outputs, derivatives if n_der else None, n_der)
        self._check_references(vr_in, n_in, vr_der, order, n_der, vr_out, outputs.shape[1])
        ctl = _Controller(m, _pointer(gain), _pointer(weight), _pointer(reference),
                          _pointer(quantum), _pointer(noise), int(period), int(delay),
                          _pointer(previous_gain))
        fail = _Failure()
        status = self._sampled(functions, component, rows - 1, _pointer(t), h, vr_in, n_in,
                               _pointer(values), _pointer(base), vr_der, order, n_der,
                               _pointer(derivatives), vr_out, outputs.shape[1],
                               _pointer(outputs), ctypes.byref(ctl), ctypes.byref(fail))
        return self._failure(status, fail)

    @staticmethod
    def _check_references(vr_in, n_in, vr_der, order, n_der, vr_out, n_out):
        """The value reference and order arrays are as long as the C loop reads them."""
        for what, arr, n in (("vr_in", vr_in, n_in), ("vr_der", vr_der, n_der),
                             ("order", order, n_der), ("vr_out", vr_out, n_out)):
            if n and len(arr) < n:
                raise ConfigurationError(f"native loop: {what} has {len(arr)} entries, the "
                                         f"buffers need {n}")

    @staticmethod
    def _check(t, values, outputs, derivatives, n_der):
        """The C loop trusts its buffers: refuse any that is not what it reads or writes."""
        rows = t.size
        arrays = [("t", t, (rows,)), ("values", values, (rows, values.shape[1])),
                  ("outputs", outputs, (rows, outputs.shape[1]))]
        if derivatives is not None:
            arrays.append(("derivatives", derivatives, (rows, n_der)))
        for what, a, shape in arrays:
            if a.dtype != np.float64 or not a.flags.c_contiguous or a.shape != shape:
                raise ConfigurationError(f"native loop buffer {what} must be C-contiguous "
                                         f"float64 of shape {shape}, got {a.dtype} "
                                         f"{a.shape}")
        if not (values.flags.writeable and outputs.flags.writeable):
            raise ConfigurationError("native loop buffers values and outputs must be writeable")


_LOADED: dict[str, NativeLoop | None] = {}


def native_loop() -> NativeLoop | None:
    """The native loop library (loaded once per path), or None when none is built.

    Returns
    -------
    NativeLoop or None

    Raises
    ------
    ConfigurationError
        When the library found speaks another interface version.
    """
    path = library_path()
    if path is None:
        return None
    key = str(path)
    if key not in _LOADED:
        _LOADED[key] = NativeLoop(path)
    return _LOADED[key]


def resolve_loop(loop: str | None, instance, previous_output: bool = False) -> str:
    """The trial loop a runner uses: ``"native"`` or ``"python"``.

    Parameters
    ----------
    loop : {"auto", "native", "python"} or None
        None: ``$ILC_TRIAL_LOOP``, else ``"auto"``.  ``"auto"`` is native
        whenever the library is built and the FMU's functions are in-process
        (fmpy loaded its library into this process).
    instance : ilc.fmi.access.CoSimulation
    previous_output : bool, optional
        The sampled controller feeds back its previous output (``K_prev``),
        which a version-1 library cannot run.

    Returns
    -------
    str

    Raises
    ------
    ConfigurationError
        For an unknown loop, or ``"native"`` when it cannot be used (the reason named).
    """
    if loop is None:
        loop = os.environ.get(LOOP_ENV) or "auto"
    if loop not in LOOPS:
        raise ConfigurationError(f"trial loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    if loop == "python":
        return loop
    reason = None
    lib = native_loop()
    if lib is None:
        reason = (f"no {LIBRARY_NAME} in {build_dir() / 'fmus'} or {PACKAGED_DIR} "
                  f"(build it: 'ilc build-fmu')")
    elif previous_output and not lib.has_previous_output:
        reason = (f"{lib.path} is version {lib.version}, without the previous-output gain "
                  f"K_prev (rebuild it: 'ilc build-fmu')")
    elif not all(getattr(instance, f, None) is not None
                 for f in ("setReal", "getReal", "setDer", "doStep")):
        reason = f"the FMU {instance.path} exposes no in-process FMI functions"
    if reason is None:
        return "native"
    if loop == "native":
        raise ConfigurationError(f"the native trial loop is not available: {reason}")
    return "python"


@contextlib.contextmanager
def default_loop(loop: str | None) -> Iterator[None]:
    """Within the block, runners built without ``loop`` use ``loop`` (None: no change).

    Sets :data:`LOOP_ENV` (so worker processes started inside inherit it) and
    restores it afterwards.

    Parameters
    ----------
    loop : {"auto", "native", "python"} or None

    Raises
    ------
    ConfigurationError
        For an unknown loop.
    """
    if loop is None:
        yield
        return
    if loop not in LOOPS:
        raise ConfigurationError(f"trial loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    before = os.environ.get(LOOP_ENV)
    os.environ[LOOP_ENV] = loop
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(LOOP_ENV, None)
        else:
            os.environ[LOOP_ENV] = before
