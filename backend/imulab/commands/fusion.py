"""`imulab orientation`: sensor fusion scored against the rig."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from imulab.acquisition.sweep_csv import read_sweep_csv
from imulab.calibration.contract import identity_calibration, load_calibration
from imulab.fusion.scoring import score
from imulab.rig.config import load_rig_config


def cmd_orientation(args: argparse.Namespace) -> int:
    """Fused orientation against the rig's, for raw readings and each calibration."""
    rig = load_rig_config(args.rig_config)
    data = read_sweep_csv(args.sweep)
    reference = load_calibration(args.calibration)
    calibrations = {"raw": identity_calibration()}
    for path in args.compare or []:
        calibrations[Path(path).stem] = load_calibration(path)
    calibrations[Path(args.calibration).stem] = reference
    report = score(calibrations, reference, data, rig)
    if args.json:
        sys.stdout.write(json.dumps(report, indent=2) + "\n")
        return 0
    sys.stdout.write(
        f"{'sensors':24s} {'static RMS°':>12s} {'static max°':>12s} "
        f"{'moving RMS°':>12s} {'moving max°':>12s}\n"
    )
    for name, parts in report.items():
        cells = [parts[p][k] for p in ("static", "moving") for k in ("rms_deg", "max_deg")]
        sys.stdout.write(
            f"{name:24s} "
            + " ".join(f"{c:12.3f}" if c is not None else f"{'-':>12s}" for c in cells)
            + "\n"
        )
    return 0
