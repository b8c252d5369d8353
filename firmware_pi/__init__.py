"""The Raspberry Pi firmware: run an exported robot's CPG brain on real servos.

* :mod:`firmware_pi.run` - the command line and the control loop (``sudo python -m firmware_pi.run robot.json``);
* :mod:`firmware_pi.hardware` - the ``hardware.json`` file: wiring and servo calibration;
* :mod:`firmware_pi.servos` - calibrated angles -> PCA9685 pulses, slew limit, watchdog;
* :mod:`firmware_pi.fake_bus` - a register-level fake I2C bus with PCA9685 chips (tests, simulation);
* :mod:`firmware_pi.camera` - red-target detection and camera steering in a thread of its own;
* :mod:`firmware_pi.servo_calibration` - ``python -m calibration.servo``: centre, direction and
  limits of each servo, written to the hardware file;
* :mod:`firmware_pi.plant_sim` - software in the loop: the same loop against MuJoCo (loaded only
  for ``--plant sim``; nothing else here imports MuJoCo or :mod:`sim`).

Everything the robot reads is data (JSON); nothing here loads pickles or YAML objects, because
the firmware runs as root. Logs are written with :mod:`mcap_log` (shared with the tracker). The
submodules are imported on demand (no re-exports here) so that a tool needing only the servo
code does not pull in OpenCV or MCAP.
"""
