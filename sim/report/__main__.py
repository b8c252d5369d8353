"""``python -m sim.report``."""

import sys

from sim.report.cli import main

sys.exit(main())
