"""``python -m ilc.cli``: the ``ilc`` command."""

import sys

from .main import main

sys.exit(main())
