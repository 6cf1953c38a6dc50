"""ftaudit: offline force/torque collision-detection audit for collaborative robots."""

__version__ = "0.1.0"
