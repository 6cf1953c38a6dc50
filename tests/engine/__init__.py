"""The independent engine of the calibration suite: MuJoCo scenes built from the URDF text,
a controller that tracks planned motions, sensors sampled on their own clocks, real logs out."""
