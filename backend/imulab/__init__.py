"""imulab: IMU calibration on a 2-DoF servo rig."""

__version__ = "0.1.0"
