"""``python -m rrc``: the same as the ``rrc`` command."""

import sys

from rrc.cli import main

sys.exit(main())
