"""``python -m sim.gap``: the reality gap, tracked runs against the same robots simulated.

The command's code is :mod:`sim.reality.gap` (docs/tracking.md).
"""

import sys

from sim.reality.gap import main

if __name__ == "__main__":
    sys.exit(main())
