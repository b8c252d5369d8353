"""``python -m calibration.floor``: the overhead camera's pose over the floor.

The documented command stays here; the code lives in :mod:`tracking.floor_calibration`, beside what it calibrates.
"""

import sys

from tracking.floor_calibration import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
