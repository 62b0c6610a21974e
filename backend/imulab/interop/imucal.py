"""imucal's Ferraris session (CSV + JSON list of sections) to the sweep CSV.

The session CSV has n_samples, gyr_x/y/z [deg/s] and acc_x/y/z [m/s²]; the list names the
sample ranges of the six still poses (x_p, x_a, y_p, y_a, z_p, z_a) and the three turns.
The still poses become poses 0–5, everything else is recorded as moving (pose = −1).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from imulab.data.sweep_csv import Row, SweepCsvError, SweepData

STILL_SECTIONS = ("x_p", "x_a", "y_p", "y_a", "z_p", "z_a")
COLUMNS = ("n_samples", "gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z")


def import_imucal(
    session_csv: str | Path,
    sections_json: str | Path,
    sampling_hz: float,
    gravity_mps2: float = 9.81,
) -> list[Row]:
    """Sweep rows from imucal's example session; acc in g = m/s² / gravity_mps2."""
    try:
        with open(session_csv, newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise SweepCsvError(f"{session_csv} is missing column(s): {', '.join(missing)}")
            table = np.array([[float(r[c]) for c in COLUMNS] for r in reader])
        sections = json.loads(Path(sections_json).read_text())
    except OSError as exc:
        raise SweepCsvError(f"cannot read {exc.filename}: {exc.strerror}") from exc
    except (ValueError, json.JSONDecodeError) as exc:
        raise SweepCsvError(f"imucal session is malformed: {exc}") from exc
    absent = [s for s in STILL_SECTIONS if s not in sections]
    if absent:
        raise SweepCsvError(f"{sections_json} does not list the section(s) {', '.join(absent)}")
    if not np.isfinite(table).all():
        raise SweepCsvError(f"{session_csv} holds NaN or infinite values")
    n = table[:, 0]
    pose = np.full(len(n), -1, dtype=np.int64)
    for index, name in enumerate(STILL_SECTIONS):
        start, end = sections[name]["start"], sections[name]["end"]
        pose[(n >= start) & (n < end)] = index
    t = (n - n[0]) / sampling_hz
    gyro = table[:, 1:4]
    acc = table[:, 4:7] / gravity_mps2
    return SweepData.without_rig(t, pose, acc, gyro, str(session_csv)).rows()
