"""The ``ilc`` console script: the command line, and a Ctrl-C while it starts.

Importing the command line takes a few tenths of a second (numpy, fmpy, the
package); an interrupt in that window would print Python's traceback.  This
module imports nothing of the package until :func:`main` runs, and turns such
an interrupt into the command line's own one-line exit.
"""

from __future__ import annotations

import sys

from .errors import EXIT_INTERRUPTED  # a standard-library-only module

__all__ = ["main"]


def main() -> int:
    """Import the command line and run it; 130 with one line if interrupted while importing.

    Returns
    -------
    int
        The exit code of :func:`ilc.cli.main.main`.
    """
    try:
        from .cli.main import main as run
    except KeyboardInterrupt:
        sys.stderr.write("ilc: interrupted while starting; nothing was done\n")
        return EXIT_INTERRUPTED
    return run()
