"""`imulab import rosbag` and `imulab mcap`: ROS bags in, MCAP for Foxglove out."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from imulab.calibration.contract import load_calibration
from imulab.commands.calibration import cmd_import
from imulab.data.sweep_csv import Row, SweepData, read_sweep_csv, write_sweep_csv
from imulab.interop.mcap_export import write_run_mcap_file
from imulab.interop.rosbag import RosbagError, read_rosbag
from imulab.rig.config import load_rig_config

log = logging.getLogger("imulab")
CHUNK_ROWS = 50_000


def cmd_import_any(args: argparse.Namespace) -> int:
    """`imulab import FORMAT`: rosbag here, the other formats in `commands.calibration`."""
    if args.format != "rosbag":
        return cmd_import(args)
    if len(args.inputs) != 1:
        raise RosbagError("rosbag import takes one bag: a ROS 1 .bag or a ROS 2 bag's folder")
    return import_rosbag(args.inputs[0], args.imu_topic, args.mag_topic, args.temp_topic, args.out)


def import_rosbag(
    bag: str, imu: str | None, mag: str | None, temp: str | None, out: str | Path
) -> int:
    def progress(done: int, total: int) -> None:
        log.info("reading %s: %3.0f %% (%d of %d messages)", bag, 100 * done / total, done, total)

    imported = read_rosbag(bag, imu, mag, temp, progress)
    for topic in imported.topics.available:
        log.info("topic %s", topic.words())
    for note in imported.notes:
        log.info("%s", note)
    data = imported.data
    n = write_sweep_csv(out, chunked_rows(data))
    poses = len({int(p) for p in np.unique(data.pose) if p >= 0})
    log.info("%d rows, %d still intervals written to %s", n, poses, out)
    return 0


def chunked_rows(data: SweepData, chunk: int = CHUNK_ROWS) -> Iterator[Row]:
    """The sweep's rows, built a chunk at a time (a multi-hour capture never exists as one
    list of Python tuples)."""
    for start in range(0, len(data), chunk):
        keep = np.zeros(len(data), dtype=bool)
        keep[start : start + chunk] = True
        yield from data.select(keep).rows()


def cmd_mcap(args: argparse.Namespace) -> int:
    data = read_sweep_csv(args.sweep)
    cal = load_calibration(args.calibration) if args.calibration else None
    summary = write_run_mcap_file(args.out, data, load_rig_config(args.rig_config), cal)
    for note in summary.notes:
        log.info("%s", note)
    for topic, count in summary.messages.items():
        log.info("%s: %d messages", topic, count)
    log.info("MCAP written to %s", args.out)
    return 0
