"""``python -m calibration.camera``: the overhead camera's intrinsics and distortion.

The documented command stays here; the code lives in :mod:`tracking.camera_calibration`, beside what it calibrates.
"""

import sys

from tracking.camera_calibration import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
