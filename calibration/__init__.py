"""The calibration commands, one per thing calibrated (guide: ``docs/tracking.md``, ``docs/firmware.md``).

* ``python -m calibration.camera`` - the overhead camera's intrinsics and distortion from
  chessboard or ChArUco views, refused above 1 px RMS (code: :mod:`tracking.camera_calibration`);
* ``python -m calibration.floor`` - the camera's pose over the floor from tags at known places
  (code: :mod:`tracking.floor_calibration`);
* ``python -m calibration.servo`` - centre, direction and limits of each servo, written to the
  firmware's hardware file (code: :mod:`firmware_pi.servo_calibration`).

This package holds only these entry points: camera and floor calibration live with the tracker
that uses them, servo calibration with the servos. Nothing in the toolkit imports it.
"""
