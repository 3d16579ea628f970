"""``python -m qpcom``: the :mod:`qpcom.cli` command line."""

import sys

from qpcom.cli import main

sys.exit(main())
