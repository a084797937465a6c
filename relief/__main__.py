"""``python -m relief``: the command line, as the ``relief`` script."""

import sys

from relief.engine.commands.cli import main

sys.exit(main())
