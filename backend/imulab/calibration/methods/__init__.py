"""The calibration methods, one module each: `full` (rig-referenced, the default), `seed`
(the thesis's per-axis model) and `ellipsoid` (no rig). Each turns a sweep's per-pose
statistics into a calibration and its report; `imulab.calibration.fit` picks one by name."""
