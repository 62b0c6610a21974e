"""`imulab import rosbag` and `imulab mcap`: ROS bags in, MCAP for Foxglove out."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Iterator
from pathlib import Path

from imulab.calibration.contract import load_calibration
from imulab.commands.calibration import cmd_import
from imulab.data.sweep_csv import Row, SweepData, read_sweep_csv, write_sweep_csv
from imulab.interop.mcap_export import write_run_mcap_file
from imulab.interop.rosbag import RosbagError, stream_rosbag
from imulab.rig.config import load_rig_config

log = logging.getLogger("imulab")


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
    """The bag to a sweep CSV, streamed: the rows are written as they come, to OUT.partial
    renamed to OUT at the end (a failure leaves nothing under OUT)."""

    said = -1

    def progress(done: int, total: int) -> None:  # every 10 % of the messages
        nonlocal said
        if done * 10 // total > said:
            said = done * 10 // total
            log.info(
                "reading %s: %3.0f %% (%d of %d messages)", bag, 100 * done / total, done, total
            )

    with stream_rosbag(bag, imu, mag, temp, progress) as imported:
        for topic in imported.topics.available:
            log.info("topic %s", topic.words())
        for note in imported.notes:
            log.info("%s", note)
        n = write_sweep_csv(out, _rows(imported.chunks(), imported.rows, str(out)))
    log.info("%d rows, %d still intervals written to %s", n, imported.poses, out)
    return 0


def _rows(chunks: Iterator[SweepData], total: int, out: str) -> Iterator[Row]:
    """The chunks' rows, the progress said every 10 %."""
    written, said = 0, 0
    for chunk in chunks:
        yield from chunk.rows()
        written += len(chunk)
        if written * 10 // max(total, 1) > said or written == total:
            said = written * 10 // max(total, 1)
            log.info(
                "writing %s: %3.0f %% (%d of %d rows)", out, 100 * written / total, written, total
            )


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
