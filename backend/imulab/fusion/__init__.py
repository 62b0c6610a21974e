"""Orientation from calibrated gyroscope + accelerometer + magnetometer (sensor fusion)."""
