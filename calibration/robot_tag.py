"""``python -m calibration.robot_tag``: how the robot's tag is mounted (yaw on the robot, height).

The documented command stays here; the code lives in :mod:`tracking.robot_tag`, beside the tracker that reads it.
"""

import sys

from tracking.robot_tag import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
