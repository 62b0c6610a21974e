"""The calibration methods' names, apart from their code: the command line lists them
without importing the fits (numpy, scipy), so it starts at once."""

from __future__ import annotations

METHOD_NAMES = ("full", "seed", "ellipsoid")
DEFAULT_METHOD = "full"
