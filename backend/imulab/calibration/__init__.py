"""Calibration: the JSON contract (load/save/apply) and the fitting methods."""
