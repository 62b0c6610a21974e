"""`imulab import rosbag` and `imulab mcap`'s options (argparse only: the command line
builds its parser without importing the readers; commands.ros runs them)."""

from __future__ import annotations

import argparse

from imulab.commands.lazy import lazy
from imulab.interop.rosbag_names import NO_TOPIC


def add_rosbag_options(imp: argparse.ArgumentParser) -> None:
    """`imulab import rosbag BAG`'s options, on the import command's parser."""
    for sensor, kind in (
        ("imu", "sensor_msgs/Imu"),
        ("mag", "sensor_msgs/MagneticField"),
        ("temp", "sensor_msgs/Temperature"),
    ):
        none = f"; {NO_TOPIC}: leave its columns empty" if sensor != "imu" else ""
        imp.add_argument(
            f"--{sensor}-topic",
            help=f"rosbag: the {kind} topic (default: the bag's only one{none})",
        )


def add_mcap_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """`imulab mcap RUN.csv [--calibration CAL.json] --out run.mcap`."""
    mc = sub.add_parser("mcap", help="a run as MCAP for Foxglove (readings, joints, 3D rig)")
    mc.add_argument("sweep", help="sweep CSV")
    mc.add_argument("--calibration", help="calibration JSON: calibrated readings, fitted mounts")
    mc.add_argument("--rig-config", help="rig config TOML the sweep ran on (default: seed)")
    mc.add_argument("--out", required=True, help="MCAP file to write")
    mc.set_defaults(func=lazy("ros", "cmd_mcap"))
