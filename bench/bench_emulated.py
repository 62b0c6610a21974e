"""The sweep on the emulated rig against its physical limit.

The limit is what no planner can beat: every move at the plan's speed, the settle time,
and each pose's samples at the serial line's rate (imulab plan check computes it). The
serpentine order keeps the moves short; the executor adds what it takes to notice that the
servos stopped. Runs at 4× real time (the emulators' clock), so the ratio, not the seconds,
is the figure.
"""

from __future__ import annotations

import time

from imulab.acquisition.memory import record
from imulab.calibration.plan_check import plan_duration_s
from imulab.data.plans import GridAxis, SweepPlan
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


if __name__ == "__main__":
    main()
