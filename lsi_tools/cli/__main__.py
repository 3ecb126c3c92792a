"""``python -m lsi_tools.cli``: the same as the ``lsi`` console script."""

import sys

from lsi_tools.cli import main

sys.exit(main())
