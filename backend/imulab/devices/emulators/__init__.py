"""Emulated devices on POSIX pseudo-terminals, so the real drivers run unmodified.

They share the simulator's physics (imulab.devices.sim) and speak the real wire protocols:
Dynamixel Protocol 1.0 for the servos, the imulab line protocol for the IMU.
"""
