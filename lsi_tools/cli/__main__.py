"""``python -m lsi_tools.cli``: the same as the ``lsi`` console script (``lsi_tools.cli`` imports only the
standard library, so ``main`` blocks the stop signals before anything heavy loads)."""

import sys

from lsi_tools.cli import main

sys.exit(main())
