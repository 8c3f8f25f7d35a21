"""``python -m app``: the ``vfi-teleop`` command line."""

import sys

from .cli import main

sys.exit(main())
