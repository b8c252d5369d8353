"""``python -m calibration.servo``: each servo's centre, direction and limits, written to hardware.json.

The documented command stays here; the code lives in :mod:`firmware_pi.servo_calibration`,
beside the servos it calibrates.
"""

import sys

from firmware_pi.servo_calibration import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
