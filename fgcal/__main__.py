"""``python -m fgcal``: the same command as the ``fgcal`` console script."""

import sys

from fgcal.cli.main import main

sys.exit(main())
