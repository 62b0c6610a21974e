"""The sweep on the emulated rig against its physical limit.

The limit is what no planner can beat: every move at the plan's speed, the settle time,
and each pose's samples at the serial line's rate (imulab plan check computes it). The
serpentine order keeps the moves short; the executor adds what it takes to notice that the
servos stopped. Runs at 4× real time (the emulators' clock), so the ratio, not the seconds,
is the figure.

Then a slow servo adapter (an FTDI's default latency timer holds each status packet 16 ms, four
per poll of the servos, while the IMU sends a line every 14.7 ms), in real time: the lines each
pose records while moving, against a prompt adapter's. A reader that took one line per read
would fall behind by the port's whole buffer (48 lines and more); this one stays within a poll
or two. Real time on a shared machine: another process's load adds lines, hence a bench.
"""

from __future__ import annotations

import time

import numpy as np

from imulab.acquisition.memory import record
from imulab.calibration.plan_check import plan_duration_s
from imulab.data.plans import PRESETS, GridAxis, SweepPlan
from imulab.data.sweep_csv import SweepData
from imulab.devices.emulated import EmulatedRig
from imulab.rig.config import load_rig_config

SPEED = 4.0
PLAN = SweepPlan(
    name="bench",
    q1=GridAxis(start_deg=0, stop_deg=270, step_deg=30),
    q2=GridAxis(start_deg=0, stop_deg=300, step_deg=30),
    samples_per_pose=20,
    settle_s=0.5,
)

THREE_POSES = PRESETS["quick"].model_copy(
    update={
        "q1": GridAxis(start_deg=0, stop_deg=0, step_deg=90),
        "q2": GridAxis(start_deg=0, stop_deg=120, step_deg=60),
        "speed_rpm": 60.0,
    }
)


def moving_lines_per_pose(data: SweepData) -> list[int]:
    """How many lines each pose recorded while moving and settling (pose −1 before it)."""
    firsts = [int(np.argmax(data.pose == k)) for k in range(int(data.pose.max()) + 1)]
    moving = np.cumsum(data.pose == -1)
    return np.diff([0] + [int(moving[i]) for i in firsts]).tolist()


def slow_adapter() -> None:
    config = load_rig_config()
    counts = {}
    for delay_s in (0.0, 0.016):
        rig = EmulatedRig(config, seed=6, speed=1.0)
        rig.servo_emulator.faults.response_delay_s = delay_s
        try:
            _, data = record(rig, config, THREE_POSES, "bench")
        finally:
            rig.close()
        counts[delay_s] = moving_lines_per_pose(data)
    extra = [s - p for s, p in zip(counts[0.016], counts[0.0], strict=True)]
    print(
        f"moving lines per pose, prompt adapter {counts[0.0]}, 16 ms per status packet "
        f"{counts[0.016]}: {extra} more (a reader one line behind per read: 48 and more)"
    )


def main() -> None:
    config = load_rig_config()
    rig = EmulatedRig(config, seed=0, speed=SPEED)
    try:
        t0 = time.perf_counter()
        stop, data = record(rig, config, PLAN, "bench")
        wall = time.perf_counter() - t0
    finally:
        rig.close()
    limit = plan_duration_s(PLAN, config)
    actual = float(data.t[-1] - data.t[0])
    print(
        f"emulated rig, {stop.poses_done} poses × {PLAN.samples_per_pose} samples: "
        f"{actual:.1f} s of sensor time against a physical limit of {limit:.1f} s "
        f"(ratio {actual / limit:.3f}); {wall:.1f} s wall at {SPEED:g}× real time; "
        f"{rig.imu.corrupt_lines} corrupt and {rig.imu.dropped_lines} dropped lines"
    )
    slow_adapter()


if __name__ == "__main__":
    main()
