"""Overhead tracking of the physical robot (SPEC 9; guide: ``docs/tracking.md``).

* :mod:`tracking.track` - ``python -m tracking.track``: tag -> floor pose per frame, outliers,
  gaps, 5 Hz trajectory in the robot's start frame, fitness, MCAP log, plot;
* :mod:`tracking.detect` - pupil-apriltags detection (pixel and corner conventions) and the
  search-window tracker;
* :mod:`tracking.trajectory` - outlier rejection, gaps, smoothing, resampling, start frame;
* :mod:`tracking.source` - camera index / video / image frame sources;
* :mod:`tracking.camera_calibration` - ``python -m calibration.camera``: intrinsics and distortion
  from chessboard or ChArUco views, refused above 1 px RMS;
* :mod:`tracking.floor_calibration` - ``python -m calibration.floor``: the camera's pose over the
  floor from tags at known places;
* :mod:`tracking.calibration_files` - the ``camera-calibration``, ``floor-layout`` and
  ``floor-calibration`` JSON files;
* :mod:`tracking.geometry` - undistortion and pixel rays cut by the plane of the tag;
* :mod:`tracking.twin` - the digital twin: rendered overhead videos with ground truth;
* :mod:`tracking.bench` - ``python -m tracking.bench``: accuracy and throughput on the twin.

Needs the ``[tracking]`` extra.
"""
