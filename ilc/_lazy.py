"""Names a package exports from submodules that load on first use (PEP 562)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, MutableMapping, Sequence

__all__ = ["lazy_exports"]


def lazy_exports(namespace: MutableMapping[str, object], exports: Mapping[str, str],
                 submodules: Sequence[str] = ()
                 ) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of a package whose names load on first use.

    Parameters
    ----------
    namespace : dict
        The package's ``globals()``: a loaded name is kept there, so the
        import happens once.
    exports : mapping
        ``{exported name: submodule}``.
    submodules : sequence of str
        Submodules reachable as attributes (``package.submodule``) before
        they are imported.

    Returns
    -------
    (__getattr__, __dir__)
    """
    package = namespace["__name__"]

    def __getattr__(name: str) -> object:
        if name in submodules:
            return importlib.import_module(f"{package}.{name}")
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(namespace.get("__all__", ())))

    return __getattr__, __dir__
