"""``python -m qfwall`` is the ``qfwall`` command."""

import sys

from qfwall.cli import main

sys.exit(main())
