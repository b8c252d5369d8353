"""The calibration commands, one per thing calibrated (guide: ``docs/tracking.md``, ``docs/firmware.md``).

* ``python -m calibration.camera`` - the overhead camera's intrinsics and distortion from
  chessboard or ChArUco views, refused above 1 px RMS (code: :mod:`tracking.camera_calibration`);
* ``python -m calibration.floor`` - the camera's pose over the floor from tags at known places
  (code: :mod:`tracking.floor_calibration`);
* ``python -m calibration.servo`` - centre, direction and limits of each servo, written to the
  firmware's hardware file (code: :mod:`firmware_pi.servo_calibration`);
* ``python -m calibration.robot_tag`` - how the robot's tag is mounted: its yaw on the robot and
  its height above the floor, measured once per robot with the robot facing a floor tag (code:
  :mod:`tracking.robot_tag`).

This package holds only these entry points: camera and floor calibration live with the tracker
that uses them, servo calibration with the servos. Nothing in the toolkit imports it.
"""
