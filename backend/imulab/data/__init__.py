"""The data every layer shares, at the bottom of the package graph: the sweep (contract 1's
columns, `SweepData`, its CSV), the run's documents, the sweep plans and the physical
mountings. It imports only `imulab.rig` (the rig's config); nothing here imports a device,
a fit, storage or the server."""
