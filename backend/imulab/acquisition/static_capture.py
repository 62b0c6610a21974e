"""A long static capture for the IMU's noise (Allan deviation): one pose held for minutes
or hours, its samples handed on in chunks so memory stays flat and a crash keeps them."""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

from imulab.acquisition.documents import Document
from imulab.acquisition.executor import SweepControl, SweepExecutor
from imulab.acquisition.plans import GridAxis, PlanError, SweepPlan
from imulab.acquisition.sweep_csv import Row
from imulab.devices.interfaces import RigBackend
from imulab.rig.config import RigConfig

CHUNK_S = 10.0
SETTLE_S = 2.0  # the arm's ringing is long gone; the hold starts still
MAX_DURATION_S = 48 * 3600.0
_UNITS = {"": 1.0, "s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0}


def parse_duration(text: str) -> float:
    """'3h', '90m', '600s' or '600' into seconds; PlanError naming the text otherwise."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*(s|m|min|h|)\s*", text)
    seconds = float(match.group(1)) * _UNITS[match.group(2)] if match else float("nan")
    if not 0 < seconds <= MAX_DURATION_S:
        raise PlanError(
            f"--duration {text!r}: give a length like 3h, 90m or 600s, up to "
            f"{MAX_DURATION_S / 3600:.0f} h"
        )
    return seconds


@dataclass
class StaticProgress:
    recorded_s: float
    duration_s: float
    samples: int


def capture_static(
    rig: RigBackend,
    config: RigConfig,
    q_deg: tuple[float, float],
    duration_s: float,
    write: Callable[[list[Row]], None],
    progress: Callable[[StaticProgress], None] | None = None,
    control: SweepControl | None = None,
    mount: int = 0,
) -> StaticProgress:
    """Move to `q_deg`, settle, then record `duration_s` of samples as pose 0, handing them
    to `write` every CHUNK_S. Returns what was recorded (less when aborted: Ctrl-C, or
    `control.abort()`, keeps what is written)."""
    control = control or SweepControl()
    axis = [GridAxis(start_deg=q, stop_deg=q, step_deg=1.0) for q in q_deg]
    plan = SweepPlan(
        name="static", q1=axis[0], q2=axis[1], samples_per_pose=1, settle_s=SETTLE_S, mounts=1
    )

    def ignore(_: Document) -> None:  # the move's documents: only the hold is kept
        pass

    stop = SweepExecutor(
        rig, config, plan, "static", ignore, control, auto_remount=True, installed_mount=mount
    ).run()
    if stop.exit_status != "success":
        raise PlanError(f"the rig did not reach the static pose: {stop.reason}")
    j1, j2 = config.joints
    q = (
        j1.deg_from_unit(rig.servos.present_position(j1.servo_id)),
        j2.deg_from_unit(rig.servos.present_position(j2.servo_id)),
    )
    done = StaticProgress(0.0, duration_s, 0)
    t0: float | None = None
    chunk: list[Row] = []
    try:
        while done.recorded_s < duration_s and not control.aborted:
            s = rig.imu.read()
            t0 = s.t_s if t0 is None else t0
            t = s.t_s - t0
            chunk.append((t, mount, 0, *q_deg, *q, *s.acc_g, *s.gyro_dps, *s.mag_uT, s.temp_c, 1.0))
            done.recorded_s, done.samples = t, done.samples + 1
            if t - float(chunk[0][0]) >= CHUNK_S:  # type: ignore[arg-type]
                write(chunk)
                chunk = []
                if progress is not None:
                    progress(done)
    finally:  # Ctrl-C, a device fault: what was read is kept
        if chunk:
            write(chunk)
    return done
