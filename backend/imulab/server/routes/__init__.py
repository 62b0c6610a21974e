"""The REST API, one module per resource: the rig, plans, sweeps, runs (and their fits),
uploads, calibrations (and the results behind the pages), jobs, trainings; `common` holds
what every route uses. Routes stay thin: the work is in acquisition, calibration, jobs."""
