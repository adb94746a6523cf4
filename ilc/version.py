"""The package version, read from the installed package's metadata (pyproject.toml has it)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ilc")
except PackageNotFoundError:      # a source tree that was never installed
    __version__ = "0+unknown"
