"""`imulab noise`: the IMU's noise model from a static capture."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from imulab.commands.calibration import write_atomically
from imulab.data.sweep_csv import read_sweep_csv
from imulab.interop.kalibr import TO_SI, imu_yaml, report_json
from imulab.noise.capture import analyse_capture

log = logging.getLogger("imulab")


def cmd_noise(args: argparse.Namespace) -> int:
    data = read_sweep_csv(args.capture)
    report = analyse_capture(data)
    log.info(
        "%s: %.2f h static at %.2f Hz (%d samples)",
        report.source,
        report.duration_s / 3600,
        report.rate_hz,
        report.samples,
    )
    for name, noise in report.sensors.items():
        for axis, term in zip("xyz", noise.terms, strict=True):
            walk = (
                f"random walk {term.random_walk:.3g} ± {term.random_walk_std:.2g} {noise.unit}/√s"
                if term.random_walk_determined
                else f"random walk not determined (≤ {term.random_walk_upper:.2g} {noise.unit}/√s)"
            )
            log.info(
                "%s %s: white %.3g ± %.2g %s/√Hz (%.3g SI), bias instability %.3g %s at %.0f s, %s",
                name,
                axis,
                term.white,
                term.white_std,
                noise.unit,
                term.white * TO_SI[name],
                term.bias_instability,
                noise.unit,
                term.bias_instability_tau_s,
                walk,
            )
    for warning in report.warnings:
        log.warning("%s", warning)
    if args.out:
        write_atomically(Path(args.out), imu_yaml(report, args.rostopic))
        log.info("Kalibr imu.yaml written to %s", args.out)
    if args.json:
        text = json.dumps(report_json(report), indent=2) + "\n"
        if args.json == "-":
            sys.stdout.write(text)
        else:
            write_atomically(Path(args.json), text)
            log.info("noise report written to %s", args.json)
    return 0
