"""The IMU's noise from a static capture: Allan deviation and the standard noise terms."""
