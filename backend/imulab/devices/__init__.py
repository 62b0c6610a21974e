"""Device interfaces and their back-ends: `sim` (in-process physics), `emulated` (the real
drivers against emulated devices on pseudo-terminals) and `real` (dynamixel-sdk and pyserial
on the rig's ports).

Runtime code depends only on `imulab.devices.interfaces`; back-ends are chosen by name in
`imulab.devices.registry`, which imports a back-end only when it is opened.
"""
