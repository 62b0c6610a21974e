"""Device interfaces and their back-ends (simulated now; real drivers and emulators later).

Runtime code depends only on `imulab.devices.interfaces`; back-ends are chosen by name in
`imulab.devices.registry`.
"""
