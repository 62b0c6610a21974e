"""In-process simulated rig: AX-12A servos and an MPU-9250 with a known error model.

Runtime code never imports this package directly; it is reached through
`imulab.devices.registry` by the rig name "sim".
"""
