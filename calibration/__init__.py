"""Calibration of the tracking camera and of the robot's servos (guide: ``docs/tracking.md``).

* :mod:`calibration.camera` - ``python -m calibration.camera``: intrinsics and distortion from
  chessboard or ChArUco views, refused above 1 px RMS;
* :mod:`calibration.floor` - ``python -m calibration.floor``: the camera's pose over the floor
  from tags at known places;
* :mod:`calibration.servo` - ``python -m calibration.servo``: centre, direction and limits of
  each servo, written to the firmware's hardware file;
* :mod:`calibration.files` - the ``camera-calibration``, ``floor-layout`` and
  ``floor-calibration`` JSON files;
* :mod:`calibration.geometry` - undistortion and pixel rays cut by the plane of the tag.
"""
