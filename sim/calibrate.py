"""``python -m sim.calibrate``: fit the simulator's physical parameters to tracked runs.

The fit is :mod:`sim.reality.calibrate`, its command line :mod:`sim.reality.calibrate_cli`
(docs/calibration.md).
"""

import sys

from sim.reality.calibrate_cli import main

if __name__ == "__main__":
    sys.exit(main())
