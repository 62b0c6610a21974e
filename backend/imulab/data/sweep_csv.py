"""Contract 1: the sweep CSV, written by sweeps and read by fits.

Columns (order free, extras ignored): t, mount, pose, q1_cmd, q2_cmd, q1, q2, ax, ay, az,
gx, gy, gz, mx, my, mz, optional temp. Joint columns may be empty (data without a rig).
imulab also writes `torque` (1 while servo 2 holds its pose, 0 with its torque released:
the rig's torque check), an extra column other tools ignore; empty or absent means on.
It also writes `mounting` where it knows it: which physical mounting of the IMU each row was
recorded on (a name; the same name in two files: the IMU was not remounted in between).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, NamedTuple, TextIO

import numpy as np
from numpy.typing import NDArray

Arr = NDArray[np.float64]
CHUNK_ROWS = 4096  # rows read as text before they become arrays


class Row(NamedTuple):
    """One sample of a sweep, the columns' one definition (their order is COLUMNS); None
    for an empty cell: no rig (joints), a 6-axis IMU (mag), an e-compass (gyro), no
    temperature sensor, torque unknown (on). Units: s, deg, g, deg/s, µT, °C."""

    t: float  # s from the run's start
    mount: int
    pose: int  # -1 while moving
    q1_cmd: float | None
    q2_cmd: float | None
    q1: float | None  # measured, deg
    q2: float | None
    ax: float
    ay: float
    az: float
    gx: float | None
    gy: float | None
    gz: float | None
    mx: float | None
    my: float | None
    mz: float | None
    temp: float | None
    torque: float | None  # 1 while servo 2 holds, 0 released


COLUMNS: tuple[str, ...] = Row._fields
CONTRACT_COLUMNS = COLUMNS[:17]  # contract 1 (docs/calibration-model.md); `torque` is our extra
REQUIRED = COLUMNS[:-2]
JOINT_COLUMNS = ("q1_cmd", "q2_cmd", "q1", "q2")
GYRO_COLUMNS = ("gx", "gy", "gz")
MAG_COLUMNS = ("mx", "my", "mz")
# Empty cells allowed: no rig (joints), no temperature sensor, a 6-axis IMU (no mag) or an
# e-compass (no gyro). A sensor's three columns are all filled or all empty, on every row.
OPTIONAL_VALUE_COLUMNS = (*JOINT_COLUMNS, *GYRO_COLUMNS, *MAG_COLUMNS, "temp", "torque")

# Beyond these magnitudes a value is no reading in the contract's units (a 1e308, counts
# where g belong): refused with the line and column, before any fit tries to use it.
PLAUSIBLE_ABS = {
    "t": 1e10,  # s: three centuries
    "mount": 1e6, "pose": 1e9,
    "q1_cmd": 3600.0, "q2_cmd": 3600.0, "q1": 3600.0, "q2": 3600.0,  # deg
    "ax": 1000.0, "ay": 1000.0, "az": 1000.0,  # g: more than any accelerometer's range
    "gx": 1e5, "gy": 1e5, "gz": 1e5,  # deg/s
    "mx": 1e5, "my": 1e5, "mz": 1e5,  # µT: 0.1 T
    "temp": 1000.0,  # °C
    "torque": 1.0,  # on (1) or off (0)
}  # fmt: skip


class SweepCsvError(ValueError):
    """A sweep CSV that breaks the contract; the message names the file, row and column."""


@dataclass(frozen=True)
class SweepData:
    """A sweep as columns; joint columns are NaN where the file left them empty."""

    t: Arr
    mount: NDArray[np.int64]
    pose: NDArray[np.int64]
    q_cmd_deg: Arr  # (n, 2)
    q_deg: Arr  # (n, 2)
    acc_g: Arr  # (n, 3)
    gyro_dps: Arr  # (n, 3)
    mag_uT: Arr  # (n, 3)
    temp_c: Arr
    source: str = "sweep"
    torque: Arr | None = None  # 1 holding, 0 released; None: on throughout
    mounting: NDArray[np.str_] | None = None  # each row's physical mounting ("": unknown)

    @property
    def torque_on(self) -> Arr:
        """Servo 2's torque per row, 1 where the file says nothing."""
        if self.torque is None:
            return np.ones(len(self.t))
        return np.where(np.isnan(self.torque), 1.0, self.torque)

    def __len__(self) -> int:
        return len(self.t)

    def select(self, keep: NDArray[np.bool_]) -> SweepData:
        """The rows where `keep` is true, every per-row array filtered alike."""
        return replace(
            self,
            **{
                f.name: getattr(self, f.name)[keep]
                for f in fields(self)
                if isinstance(getattr(self, f.name), np.ndarray)
            },
        )

    def rows(self) -> list[Row]:
        """The sweep as rows in COLUMNS order (NaN where a value is absent)."""
        columns = np.column_stack(
            [
                self.t,
                self.mount,
                self.pose,
                self.q_cmd_deg,
                self.q_deg,
                self.acc_g,
                self.gyro_dps,
                self.mag_uT,
                self.temp_c,
                self.torque_on,
            ]
        )
        return [Row(r[0], int(r[1]), int(r[2]), *r[3:]) for r in columns.tolist()]

    @classmethod
    def without_rig(
        cls,
        t: Arr,
        pose: NDArray[np.int64],
        acc_g: Arr,
        gyro_dps: Arr,
        source: str,
        mag_uT: Arr | None = None,
    ) -> SweepData:
        """A capture with no joint angles (and, for a 6-axis IMU, no magnetometer)."""
        n = len(t)
        return cls(
            t=t,
            mount=np.zeros(n, dtype=np.int64),
            pose=pose,
            q_cmd_deg=np.full((n, 2), np.nan),
            q_deg=np.full((n, 2), np.nan),
            acc_g=acc_g,
            gyro_dps=gyro_dps,
            mag_uT=np.full((n, 3), np.nan) if mag_uT is None else mag_uT,
            temp_c=np.full(n, np.nan),
            source=source,
        )

    @property
    def has_gyroscope(self) -> bool:
        return bool(np.isfinite(self.gyro_dps).all()) and len(self) > 0

    @property
    def has_magnetometer(self) -> bool:
        return bool(np.isfinite(self.mag_uT).all()) and len(self) > 0

    @property
    def has_joint_angles(self) -> bool:
        return bool(np.isfinite(self.q_deg[self.pose >= 0]).all()) and len(self) > 0


# Each cell's text: whole numbers for mount and pose, 9 significant digits elsewhere.
_CELL_FORMATS = tuple("%d" if name in ("mount", "pose") else "%.9g" for name in COLUMNS)
_ROW_FORMAT = ",".join(_CELL_FORMATS) + "\n"


def _cell(value: float | int | None, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return fmt % value


def _line(row: Sequence[float | int | None]) -> str:
    """One row's CSV line: one `%` for the whole row ("nan" is no number's text, so its
    cells can be emptied after), cell by cell only where a cell is None."""
    try:
        return (_ROW_FORMAT % tuple(row)).replace("nan", "")
    except (TypeError, ValueError):  # None, NaN in mount/pose, a row without torque
        return ",".join(_cell(v, f) for v, f in zip(row, _CELL_FORMATS, strict=False)) + "\n"


def _csv_text(cell: str) -> str:
    """A text cell as csv.writer quotes it (a name with a comma or a quote in it)."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(["", cell])  # as a row's last cell
    return buffer.getvalue()[1:-1]


def write_rows(
    stream: TextIO,
    rows: Iterable[Sequence[float | int | None]],
    header: bool = True,
    mountings: Mapping[int, str] | None = None,
) -> int:
    """Write rows (COLUMNS order) as CSV text; returns how many rows were written.
    `mountings` (mount → its physical mounting's name) adds the `mounting` column."""
    if header:
        names = (*COLUMNS, "mounting") if mountings is not None else COLUMNS
        csv.writer(stream, lineterminator="\n").writerow(names)
    mount = COLUMNS.index("mount")
    quoted: dict[int, str] = {}
    n = 0
    for row in rows:
        line = _line(row)
        if mountings is not None:
            m = int(row[mount] or 0)
            if m not in quoted:
                quoted[m] = _csv_text(mountings.get(m, ""))
            line = f"{line[:-1]},{quoted[m]}\n"
        stream.write(line)
        n += 1
    return n


def sweep_meta_path(csv_path: str | Path) -> Path:
    """Where `imulab sweep` keeps what the CSV cannot hold (rig, device, plan): RUN.meta.json."""
    path = Path(csv_path)
    return path.with_name(path.stem + ".meta.json")


def write_sweep_csv(
    path: str | Path,
    rows: Iterable[Sequence[float | int | None]],
    mountings: Mapping[int, str] | None = None,
) -> int:
    """Write a sweep CSV atomically (a crash never leaves half a file under the name)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    with tmp.open("w", newline="") as f:
        n = write_rows(f, rows, mountings=mountings)
    tmp.replace(path)
    return n


def _parse(stream: TextIO, source: str) -> SweepData:
    reader = csv.reader(stream)
    try:
        return _parse_rows(reader, source)
    except csv.Error as exc:  # a field over csv's size limit, a NUL byte, a stray quote
        raise SweepCsvError(f"{source} line {reader.line_num}: not CSV ({exc})") from None


def _parse_rows(reader: Iterator[list[str]], source: str) -> SweepData:
    """The rows read CHUNK_ROWS at a time, each chunk's columns converted to float64
    arrays at once (memory: the arrays, ~150 bytes a sample, and one chunk's text)."""
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise SweepCsvError(f"{source} is empty: no header row") from None
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise SweepCsvError(f"{source} is missing column(s): {', '.join(missing)}")
    index = {name: header.index(name) for name in COLUMNS if name in header}
    pieces: dict[str, list[Arr]] = {name: [] for name in COLUMNS}
    at_mounting = header.index("mounting") if "mounting" in header else None
    mounting: list[NDArray[np.str_]] = []
    chunk: list[list[str]] = []
    lines: list[int] = []

    def convert() -> None:
        columns = _chunk_columns(chunk, lines, index, source)
        for name in COLUMNS:
            pieces[name].append(columns[name])
        if at_mounting is not None:
            mounting.append(np.asarray([row[at_mounting].strip() for row in chunk], dtype=str))
        chunk.clear()
        lines.clear()

    for line_no, row in enumerate(reader, start=2):
        if not row or not "".join(row).strip():
            continue
        if len(row) < len(header):
            if chunk:
                convert()  # a refused cell on an earlier line is named first
            raise SweepCsvError(
                f"{source} line {line_no}: {len(row)} fields, the header has {len(header)}"
            )
        chunk.append(row)
        lines.append(line_no)
        if len(chunk) >= CHUNK_ROWS:
            convert()
    if chunk:
        convert()
    if not pieces["t"]:
        raise SweepCsvError(f"{source} has a header but no samples")
    col: dict[str, Arr] = {}
    for name in COLUMNS:  # joined a column at a time, each column's pieces freed as it goes
        col[name] = np.concatenate(pieces.pop(name))
    for sensor, columns, device in (
        ("magnetometer", MAG_COLUMNS, "a 6-axis IMU"),
        ("gyroscope", GYRO_COLUMNS, "an accelerometer + magnetometer part"),
    ):
        empty = np.isnan(np.column_stack([col[c] for c in columns]))
        if empty.any() and not empty.all():
            first = int(np.flatnonzero(empty.any(axis=1))[0]) + 1
            raise SweepCsvError(
                f"{source}: the {sensor} columns are empty on some rows only (first at data "
                f"row {first}); leave them empty on every row for {device}"
            )
    for name in ("mount", "pose"):
        if not np.all(col[name] == np.round(col[name])):
            raise SweepCsvError(f"{source}: column {name} must hold whole numbers")
    data = sweep_from_columns(col, source, has_torque="torque" in index, consume=True)
    if at_mounting is None:
        return data
    return replace(data, mounting=np.concatenate(mounting))


def _chunk_columns(
    chunk: list[list[str]], lines: list[int], index: dict[str, int], source: str
) -> dict[str, Arr]:
    """A chunk of rows as one float64 array per column (NaN for an empty cell). A chunk
    with any cell the contract refuses is checked again cell by cell, in the file's order,
    so the error names the first such line and column."""
    columns: dict[str, Arr] = {}
    for name in COLUMNS:
        if name not in index:
            columns[name] = np.full(len(chunk), math.nan)
            continue
        cells = [r[index[name]] for r in chunk]
        try:  # numpy parses as float() does, in C; an empty cell makes it give up
            values = np.array(cells, dtype=np.float64)
        except ValueError:
            try:
                values = np.array([float(c) if c.strip() else math.nan for c in cells])
            except ValueError:
                _check_cells(chunk, lines, index, source)
                raise  # pragma: no cover - the cell check raises first
        empty = np.isnan(values)
        bad = ~np.isfinite(values) | (np.abs(values) > PLAUSIBLE_ABS[name])
        if name not in OPTIONAL_VALUE_COLUMNS and empty.any():
            bad |= empty
        elif empty.any():  # an empty cell is NaN; a cell that says "nan" is refused
            bad &= ~np.array([not c.strip() for c in cells])
        if bad.any():
            _check_cells(chunk, lines, index, source)
        columns[name] = values
    return columns


def _check_cells(
    chunk: list[list[str]], lines: list[int], index: dict[str, int], source: str
) -> None:
    """The contract's checks cell by cell: SweepCsvError for the first cell it refuses."""
    for line_no, row in zip(lines, chunk, strict=True):
        for name in COLUMNS:
            cell = row[index[name]].strip() if name in index else ""
            if cell == "":
                if name not in OPTIONAL_VALUE_COLUMNS:
                    raise SweepCsvError(f"{source} line {line_no}: column {name} is empty")
                continue
            try:
                v = float(cell)
            except ValueError:
                raise SweepCsvError(
                    f"{source} line {line_no}: column {name} holds {cell!r}, not a number"
                ) from None
            if not math.isfinite(v):
                raise SweepCsvError(f"{source} line {line_no}: column {name} is {cell}")
            if abs(v) > PLAUSIBLE_ABS[name]:
                raise SweepCsvError(
                    f"{source} line {line_no}: column {name} holds {cell[:30]}, beyond "
                    f"±{PLAUSIBLE_ABS[name]:g}: not a reading in the sweep CSV's units"
                )


def sweep_from_columns(
    col: dict[str, Arr], source: str, has_torque: bool = True, consume: bool = False
) -> SweepData:
    """A sweep from its contract columns by name; `has_torque` False: the table had no
    torque column (servo 2 held throughout). `consume`: each column is taken out of `col`
    once stacked, so a long capture is not held twice."""
    take = col.pop if consume else col.__getitem__

    def stack(*names: str) -> Arr:
        return np.column_stack([take(n) for n in names])

    return SweepData(
        t=take("t"),
        mount=take("mount").astype(np.int64),
        pose=take("pose").astype(np.int64),
        q_cmd_deg=stack("q1_cmd", "q2_cmd"),
        q_deg=stack("q1", "q2"),
        acc_g=stack("ax", "ay", "az"),
        gyro_dps=stack("gx", "gy", "gz"),
        mag_uT=stack("mx", "my", "mz"),
        temp_c=take("temp"),
        source=source,
        torque=take("torque") if has_torque else None,
    )


def parse_sweep_csv(text: str, source: str = "sweep CSV") -> SweepData:
    """Parse sweep CSV text, with errors that name the line and column."""
    return _parse(io.StringIO(text), source)


def read_sweep_csv(path: str | Path) -> SweepData:
    """Read a sweep CSV file, streamed: memory holds its columns as arrays, not its text."""
    try:
        with Path(path).open(newline="") as stream:
            return _parse(stream, str(path))
    except OSError as exc:
        raise SweepCsvError(f"cannot read {path}: {exc.strerror}") from exc


def concat(sweeps: Sequence[SweepData]) -> SweepData:
    """Several sweeps as one session: later files' mounts and poses are renumbered after
    the earlier ones' (each file's mount 0 is a different physical mounting)."""
    if len(sweeps) == 1:
        return sweeps[0]
    parts: list[SweepData] = []
    pose_offset = mount_offset = 0
    for s in sweeps:
        pose = np.where(s.pose >= 0, s.pose + pose_offset, -1)
        mount = s.mount + mount_offset
        parts.append(
            SweepData(
                s.t,
                mount,
                pose,
                s.q_cmd_deg,
                s.q_deg,
                s.acc_g,
                s.gyro_dps,
                s.mag_uT,
                s.temp_c,
                s.source,
                s.torque_on,
            )
        )
        pose_offset = int(pose.max()) + 1 if (pose >= 0).any() else pose_offset
        mount_offset = int(mount.max()) + 1

    def cat(name: str) -> Any:
        return np.concatenate([getattr(p, name) for p in parts])

    return SweepData(
        cat("t"),
        cat("mount"),
        cat("pose"),
        cat("q_cmd_deg"),
        cat("q_deg"),
        cat("acc_g"),
        cat("gyro_dps"),
        cat("mag_uT"),
        cat("temp_c"),
        " + ".join(s.source for s in sweeps),
        cat("torque"),
    )
