"""``python -m sim.calibrate``: fit the simulator's physical parameters to tracked runs.

The command's code is :mod:`sim.reality.calibrate` (docs/calibration.md).
"""

import sys

from sim.reality.calibrate import main

if __name__ == "__main__":
    sys.exit(main())
