"""`imulab orientation`: sensor fusion scored against the rig, and the fused track written;
`imulab fuse`: any recording's fused orientation."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from imulab.calibration.contract import Calibration, identity_calibration, load_calibration
from imulab.commands.calibration import write_atomically
from imulab.data.sweep_csv import SweepData, read_sweep_csv
from imulab.fusion.filters import FILTERS, FilterKind, robust_params
from imulab.fusion.robust import FRAMES, FusedTrack
from imulab.fusion.scoring import fuse_track, score, servo_field_imu
from imulab.fusion.track import GAP, FusionInputError, fuse_readings, world_rotation
from imulab.fusion.triad import north_frame_field
from imulab.rig.config import RigConfig, load_rig_config
from imulab.rig.kinematics import RigKinematics
from imulab.so3 import wxyz_from_matrix

log = logging.getLogger("imulab")


def cmd_orientation(args: argparse.Namespace) -> int:
    """Fused orientation against the rig's, for raw readings and each calibration, through
    each filter asked for; `--out` writes the calibration's fused track."""
    rig = load_rig_config(args.rig_config)
    data = read_sweep_csv(args.sweep)
    reference = load_calibration(args.calibration)
    if args.out:
        write_track(Path(args.out), reference, data, rig)
    if not data.has_joint_angles and args.out:
        return 0  # a capture without a rig: the track is all there is to give
    calibrations = {"raw": identity_calibration()}
    for path in args.compare or []:
        calibrations[Path(path).stem] = load_calibration(path)
    calibrations[Path(args.calibration).stem] = reference
    kinds: tuple[FilterKind, ...] = (
        FILTERS
        if args.filter == "all"
        else ("eskf", "mahony")
        if args.filter == "both"
        else (args.filter,)
    )
    report = {}
    for kind in kinds:  # the Python filters take minutes on a long sweep: say what runs
        log.info("scoring %s through the %s filter …", ", ".join(calibrations), kind)
        report[kind] = score(calibrations, reference, data, rig, kind=kind)
    if args.json:  # each name's figures through the first filter, and per filter beside them
        first = report[kinds[0]]
        out = {
            name: {
                **parts.model_dump(),
                "filters": {kind: report[kind][name].model_dump() for kind in kinds},
            }
            for name, parts in first.items()
        }
        sys.stdout.write(json.dumps(out, indent=2) + "\n")
        return 0
    sys.stdout.write(
        f"{'sensors (filter)':28s} {'static RMS°':>12s} {'static max°':>12s} "
        f"{'moving RMS°':>12s} {'moving max°':>12s}\n"
    )
    for kind, by_name in report.items():
        for name, parts in by_name.items():
            cells = [c for p in (parts.static, parts.moving) for c in (p.rms_deg, p.max_deg)]
            sys.stdout.write(
                f"{f'{name} ({kind})':28s} "
                + " ".join(f"{c:12.3f}" if c is not None else f"{'-':>12s}" for c in cells)
                + "\n"
            )
    return 0


def write_track(path: Path, cal: Calibration, data: SweepData, rig: RigConfig) -> None:
    """Every sample's fused orientation through the robust filter: t, qw, qx, qy, qz
    (world ← sensor: the rig's world frame when the calibration has mounts, else a
    magnetic-north frame, x north, z up) and sigma_deg, the orientation's 1σ."""
    if cal.mounts and cal.earth_field is not None:
        mounts, field = cal.rig_frame("the fused track")
        kinematics = RigKinematics(rig, cal.rig_geometry())
        rig_field = servo_field_imu(data, mounts, kinematics) if data.has_joint_angles else None
    else:
        field, rig_field = _north_frame_field(cal, data), None
    R, sigma = fuse_track(
        cal, data, field, rig_field_imu=rig_field, kind="robust", fusion=rig.fusion
    )
    table = np.column_stack([data.t, wxyz_from_matrix(R), sigma])
    lines = ["t,qw,qx,qy,qz,sigma_deg"] + [
        f"{r[0]:.6f},{r[1]:.8f},{r[2]:.8f},{r[3]:.8f},{r[4]:.8f},{r[5]:.4f}" for r in table
    ]
    write_atomically(path, "\n".join(lines) + "\n")
    log.info("fused orientation of %d samples written to %s", len(table), path)


def _north_frame_field(cal: Calibration, data: SweepData) -> np.ndarray:
    """The field in a frame with x magnetic north and z up, from the first still seconds."""
    acc, _, mag = cal.apply(
        data.acc_g[:100], data.gyro_dps[:100], data.mag_uT[:100], data.temp_c[:100]
    )
    return north_frame_field(acc.mean(axis=0), mag.mean(axis=0))


FLAG_COLUMNS = (
    ("rest", 1),
    ("gravity_used", 2),
    ("field_used", 4),
    ("field_disturbed", 8),
    ("heading_free", 16),
    ("gap", GAP),
)


def cmd_fuse(args: argparse.Namespace) -> int:
    """`imulab fuse`: any recording's fused orientation (Contract 3), world ← sensor, in ENU
    (y magnetic north), NED or the rig's frame, with its 1σ and per-sample flags."""
    if args.frame not in FRAMES:
        raise FusionInputError(f"unknown --frame {args.frame!r}: one of {', '.join(FRAMES)}")
    data = read_sweep_csv(args.recording)
    if args.calibration:
        cal = load_calibration(args.calibration)
    else:
        cal = identity_calibration()
        log.info("no calibration given: the readings are taken as calibrated")
    field = (
        np.asarray(cal.earth_field.world_uT, dtype=float)
        if args.frame == "rig" and cal.earth_field is not None
        else None
    )
    q_world_enu = world_rotation(args.frame, field)
    acc, gyro, mag = cal.apply(data.acc_g, data.gyro_dps, data.mag_uT, data.temp_c)
    track, intervals, note = fuse_readings(
        data.t,
        gyro,
        acc,
        mag,
        q_world_enu,
        robust_params(cal) if args.calibration else None,
        progress=_progress(len(data)),
    )
    if note:
        log.info("%s", note)
    table = _track_table(data.t, track)
    if args.out:
        write_atomically(Path(args.out), table)
        log.info("fused orientation of %d samples written to %s", len(data), args.out)
    elif not args.json:
        sys.stdout.write(table)
    if args.json:
        flags = track.flags
        summary = {
            "samples": len(data),
            "rate_hz": intervals.rate_hz,
            "gaps": int(intervals.gaps.sum()),
            "frame": args.frame,
            "calibration": args.calibration,
            "note": note,
            "sigma_deg_median": float(np.median(track.sigma_deg[:, 0])),
            "fractions": {name: float(np.mean(flags & bit > 0)) for name, bit in FLAG_COLUMNS},
            "out": args.out,
        }
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    return 0


def _track_table(t: np.ndarray, track: FusedTrack) -> str:
    """Contract 3: t, q (w, x, y, z), the total 1σ, then its parts and the flags."""
    header = "t,qw,qx,qy,qz,sigma_deg,sigma_inclination_deg,sigma_heading_deg," + ",".join(
        name for name, _ in FLAG_COLUMNS
    )
    cols = [track.flags & bit > 0 for _, bit in FLAG_COLUMNS]
    lines = [header]
    q, s = track.q, track.sigma_deg
    for i in range(len(t)):
        heading = "" if np.isnan(s[i, 2]) else f"{s[i, 2]:.3f}"
        lines.append(
            f"{t[i]:.6f},{q[i, 0]:.8f},{q[i, 1]:.8f},{q[i, 2]:.8f},{q[i, 3]:.8f},"
            f"{s[i, 0]:.3f},{s[i, 1]:.3f},{heading}," + ",".join("1" if c[i] else "0" for c in cols)
        )
    return "\n".join(lines) + "\n"


PROGRESS_FROM = 200_000  # samples: shorter recordings fuse in well under a second


def _progress(n: int) -> Callable[[int, int], None] | None:
    """Progress on stderr for long recordings."""
    if n < PROGRESS_FROM:
        return None

    def report(done: int, total: int) -> None:
        sys.stderr.write(f"\rimulab: fused {done}/{total} samples ({100 * done // total} %)")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return report
