"""`imulab fit`, `import`, `apply` and `export`."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
from dataclasses import replace
from pathlib import Path

from pydantic import ValidationError

from imulab.calibration.contract import (
    Calibration,
    CalibrationError,
    FitReport,
    load_calibration,
    load_noise_model,
    parse_calibration,
)
from imulab.calibration.fit import fit, source_entry
from imulab.calibration.quality import describe_gates
from imulab.data.sweep_csv import (
    SweepCsvError,
    SweepData,
    read_sweep_csv,
    sweep_meta_path,
    write_sweep_csv,
)
from imulab.interop.calibration_exports import c_header, imucal_json, px4_thermal_params
from imulab.interop.imu_tk import read_imu_tk
from imulab.interop.imucal import import_imucal
from imulab.interop.unit_choices import CountsToUnits
from imulab.interop.units import parse_units
from imulab.learning.model_file import ModelError, NetworkModel, parse_model
from imulab.learning.network_exports import c_header as net_c_header
from imulab.learning.network_exports import weights_json
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import load_rig_config
from imulab.versioned_json import first_problem

log = logging.getLogger("imulab")


def cmd_fit(args: argparse.Namespace) -> int:
    sweeps, sources = [], []
    for path in args.sweeps:
        sweeps.append(_read_sweep_or_say_which_import(path))
        sources.append(source_entry(Path(path).name, Path(path).read_bytes()))
    device = args.device or recorded_device(args.sweeps)
    rig_prior = load_rig_calibration(Path(args.rig_prior)) if args.rig_prior else None
    rig = load_rig_config(args.rig_config)
    if args.thermal_order is not None:
        order = args.thermal_order if args.thermal_order == "auto" else int(args.thermal_order)
        rig = rig.model_copy(update={"fit": rig.fit.model_copy(update={"thermal_order": order})})
    noise_model = load_noise_model(args.noise) if args.noise else None
    cal = fit(
        sweeps,
        args.method,
        sources,
        rig=rig,
        device=device,
        rig_prior=rig_prior,
        noise_model=noise_model,
        mounts=args.mounts,
    )
    if args.rig_out and (cal.report is None or cal.report.rig is None):
        raise CalibrationError(
            f"the {args.method} method does not calibrate the rig (use --method full) "
            "or this rig's config takes its nominal chain as exact (fit.rig_model = false); "
            f"nothing written to {args.rig_out}"
        )
    out = Path(args.out)
    write_atomically(out, cal.to_json())
    report = cal.report or FitReport()
    mag = report.magnetometer_norm_residual_uT_rms
    log.info(
        "%s fit of %d pose(s)%s: the norm residual of each pose's mean (|a| − 1 g; |m| − the "
        "field), RMS over the poses: accelerometer %.2f mg%s",
        args.method,
        report.poses or 0,
        f" of {device}" if device else "",
        _or_nan(report.accelerometer_norm_residual_mg_rms),
        f", magnetometer {mag:.3f} µT" if mag is not None and math.isfinite(mag) else "",
    )
    if report.quality is not None:
        verdicts = report.quality.verdicts()
        for line, (_, verdict) in zip(describe_gates(report.quality), verdicts, strict=True):
            (log.info if verdict.pass_ else log.warning)("quality gate, %s", line)
    for line in getattr(report, "mountings", None) or []:
        log.info("mounts: %s", line)
    for note in report.notes:
        log.warning("%s", note)
    log.info("calibration written to %s", out)
    if args.rig_out and cal.report is not None and cal.report.rig is not None:
        rig_out = Path(args.rig_out)
        write_atomically(rig_out, cal.report.rig.model_dump_json(indent=2) + "\n")
        for words in cal.report.rig.words:
            log.info("rig: %s", words)
        log.info("the rig's calibration written to %s", rig_out)
    return 0


# Other tools' capture files, by the columns that give them away: the import that reads each.
FOREIGN_CAPTURES = {
    ("gyr_x", "acc_x"): "an imucal session: import it with `imulab import imucal SESSION.csv "
    "SECTIONS.json --out run.csv`, then fit run.csv",
}


def _read_sweep_or_say_which_import(path: str) -> SweepData:
    """The sweep CSV; a file of another tool's format is refused naming its import."""
    try:
        return read_sweep_csv(path)
    except SweepCsvError as exc:
        if "missing column" in str(exc):
            with contextlib.suppress(OSError):
                header = Path(path).read_text().splitlines()[0]
                for columns, words in FOREIGN_CAPTURES.items():
                    if all(c in header for c in columns):
                        raise SweepCsvError(f"{path} is not a sweep CSV but {words}") from None
        raise


def load_rig_calibration(path: Path) -> RigCalibration:
    """A rig calibration JSON (from `imulab fit --rig-out` or GET /api/rig/calibration's
    latest.calibration); a CalibrationError naming the file and the problem otherwise."""
    try:
        return RigCalibration.model_validate_json(path.read_bytes())
    except OSError as exc:
        raise CalibrationError(f"cannot read the rig calibration {path}: {exc.strerror}") from exc
    except ValidationError as exc:
        raise CalibrationError(
            f"{path} is not an imulab rig calibration: {first_problem(exc)}"
        ) from exc


def _or_nan(value: float | None) -> float:
    return math.nan if value is None else value


def recorded_device(paths: list[str]) -> str | None:
    """The IMU's name from the sweeps' metadata files (`RUN.meta.json`, written by `imulab
    sweep`), when they agree; None without them."""
    devices = set()
    for path in paths:
        meta = sweep_meta_path(path)
        if meta.is_file():
            try:
                devices.add(json.loads(meta.read_text())["rig"]["device_id"])
            except (ValueError, KeyError, TypeError):
                log.warning("%s is not a sweep's metadata file: ignored", meta)
    if len(devices) > 1:
        raise SweepCsvError(
            f"the sweeps were recorded with different IMUs ({', '.join(sorted(devices))}): "
            "fit them separately, or name the device with --device"
        )
    return devices.pop() if devices else None


def write_atomically(path: str | Path, text: str) -> None:
    out = Path(path)
    tmp = out.with_name(out.name + ".partial")
    tmp.write_text(text)
    tmp.replace(out)


def cmd_import(args: argparse.Namespace) -> int:
    if args.format == "imu-tk":
        if len(args.inputs) != 2:
            raise SweepCsvError("imu-tk import takes two files: ACC.mat GYRO.mat")
        counts = CountsToUnits(
            acc_counts_per_g=args.acc_counts_per_g, gyro_counts_per_dps=args.gyro_counts_per_dps
        )
        imported = read_imu_tk(args.inputs[0], args.inputs[1], counts, parse_units(args.units))
        for note in imported.notes:
            log.info("%s", note)
        rows = imported.rows
    else:
        if len(args.inputs) != 2:
            raise SweepCsvError("imucal import takes two files: SESSION.csv SECTIONS.json")
        rows = import_imucal(args.inputs[0], args.inputs[1], args.sampling_hz)
    n = write_sweep_csv(args.out, rows)
    poses = len({r[2] for r in rows if r[2] is not None and r[2] >= 0})
    log.info("%d rows, %d still intervals written to %s", n, poses, args.out)
    return 0


def cmd_apply(args: argparse.Namespace) -> int:
    cal = load_calibration(args.calibration)
    data = read_sweep_csv(args.sweep)
    acc, gyro, mag = cal.apply(data.acc_g, data.gyro_dps, data.mag_uT, data.temp_c)
    note = cal.thermal_note(data.temp_c)
    if note is not None:
        log.warning("%s", note)
    rows = replace(data, acc_g=acc, gyro_dps=gyro, mag_uT=mag).rows()
    n = write_sweep_csv(args.out, rows)
    log.info("%d calibrated rows written to %s", n, args.out)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    source = load_model_or_calibration(args.calibration)
    if isinstance(source, NetworkModel):
        if args.format == "imucal":
            raise ModelError("imucal's format holds calibrations, not networks")
        rig = load_rig_config(args.rig_config)
        text = net_c_header(source, rig) if args.format == "c-header" else weights_json(source)
    elif args.format == "weights-json":
        raise CalibrationError("weights-json is for trained networks; this is a calibration")
    elif args.format == "px4-params":
        text = px4_thermal_params(source, args.px4_accel_id, args.px4_gyro_id)
    else:
        text = c_header(source) if args.format == "c-header" else imucal_json(source)
    write_atomically(args.out, text)
    log.info("%s written to %s", args.format, args.out)
    return 0


def load_model_or_calibration(path: str) -> NetworkModel | Calibration:
    text = Path(path).read_text() if Path(path).is_file() else ""
    if not text:
        raise ModelError(f"cannot read {path}")
    if '"imulab-model"' in text:
        return parse_model(text, path)
    return parse_calibration(text, path)
