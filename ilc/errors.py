"""The exception hierarchy of the package and the command line's exit codes.

Every error the package raises on purpose is an :class:`ILCError`; the
command line maps each class to an exit code and prints its message on one
line (a traceback only with ``--debug``).  :class:`ConfigurationError` is
also a :class:`ValueError`, so callers catching bad values keep working.
"""

__all__ = ["ILCError", "ConfigurationError", "FMUError", "BuildError", "SolverError",
           "EXIT_CODES", "EXIT_STOPPED"]


class ILCError(Exception):
    """Base class of the errors raised by :mod:`ilc`."""


class ConfigurationError(ILCError, ValueError):
    """An experiment, option or argument is invalid (names what is wrong)."""


class FMUError(ILCError, RuntimeError):
    """An FMU is missing, cannot be loaded, or a call into it failed."""


class BuildError(ILCError, RuntimeError):
    """Building the FMUs failed or a build tool is missing."""


class SolverError(ILCError, RuntimeError):
    """A numerical solve (linear solve, eigenvalue or norm iteration) did not converge."""


#: exit code of the command line per error class (checked in this order)
EXIT_CODES = ((ConfigurationError, 2), (BuildError, 4), (FMUError, 5), (SolverError, 6),
              (ILCError, 1))
#: exit code of a run that stopped early (divergence or an FMU failure); its trials are kept
EXIT_STOPPED = 3
