"""The simulated rig back-end: servo bus + IMU + clock, with its ground truth on record."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.devices import faults
from imulab.devices.sim.clock import SimClock
from imulab.devices.sim.error_model import ImuErrorModel
from imulab.devices.sim.imu import SimImu
from imulab.devices.sim.servo import SimServoBus
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics, mount_transform

Arr = NDArray[np.float64]

# Earth's field at Medellín (≈30 µT, inclination 25° down, declination −8°), world x = north.
MEDELLIN_FIELD_WORLD_UT = (26.9, -3.8, -12.7)
MOUNT_ERROR_DEG = 1.0  # how far the box sits from the nominal mount, per axis


class SimRig:
    """An in-process rig whose true IMU error model and mounts are known.

    The true mount of each remount is the config's nominal mount turned by a small random
    rotation (the box never sits exactly as drawn).
    """

    name = "sim"

    def __init__(
        self, config: RigConfig, seed: int = 0, speed: float = math.inf, run_seed: int | None = None
    ) -> None:
        """seed draws the part (error model, mount errors); run_seed the noise and the servos'
        scatter of one sweep (default: seed), so the same IMU can be swept again."""
        self.config = config
        self.seed = seed
        self.kinematics = RigKinematics(config)
        rng = np.random.default_rng(seed)
        self.error_model = ImuErrorModel.draw(rng)
        self.true_T_tool_imu = [self._perturbed(mount_transform(m), rng) for m in config.mounts]
        self.field_world_uT = np.array(MEDELLIN_FIELD_WORLD_UT)
        self.mount = 0
        self.clock = SimClock(speed)
        start = {
            j.servo_id: round(j.unit_from_deg((j.min_deg + j.max_deg) / 2)) for j in config.joints
        }
        run = seed if run_seed is None else run_seed
        self.run_seed = run
        self.servos = SimServoBus(self.clock, start, np.random.default_rng([run, 1]))
        self.imu = SimImu(
            self.clock,
            self.T_world_imu_at,
            self.servos.all_quiet,
            self.error_model,
            self.field_world_uT,
            config.imu.sample_rate_hz,
            np.random.default_rng([run, 2]),
        )

    @staticmethod
    def _perturbed(T: Arr, rng: np.random.Generator) -> Arr:
        out = T.copy()
        error = Rotation.from_rotvec(np.radians(rng.uniform(-MOUNT_ERROR_DEG, MOUNT_ERROR_DEG, 3)))
        out[:3, :3] = T[:3, :3] @ error.as_matrix()
        return out

    def true_joint_deg(self, t: float) -> tuple[float, float]:
        """The links' true DH angles at simulated time t."""
        j1, j2 = self.config.joints
        return (
            j1.deg_from_unit(self.servos.link_unit(j1.servo_id, t)),
            j2.deg_from_unit(self.servos.link_unit(j2.servo_id, t)),
        )

    def T_world_imu_at(self, t: float) -> Arr:
        """The IMU box's true pose at simulated time t, 4×4."""
        q1, q2 = self.true_joint_deg(t)
        return self.kinematics.T_world_imu(q1, q2, self.true_T_tool_imu[self.mount])

    def remounted(self, mount: int) -> None:
        if not 0 <= mount < len(self.true_T_tool_imu):
            raise ValueError(f"the rig config defines mounts 0–{len(self.true_T_tool_imu) - 1}")
        self.mount = mount

    def truth(self) -> dict[str, Any]:
        """Everything a fit should recover, JSON-ready."""
        return {
            "calibration": self.error_model.as_calibration().model_dump(mode="json"),
            "R_tool_imu": [T[:3, :3].tolist() for T in self.true_T_tool_imu],
            "field_world_uT": self.field_world_uT.tolist(),
            "seed": self.seed,
            "run_seed": self.run_seed,
        }

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "sim",
            "rig": self.config.name,
            "seed": self.seed,
            "device_id": f"sim-imu-{self.seed}",
            "clock_speed": None if math.isinf(self.clock.speed) else self.clock.speed,
            "sample_rate_hz": self.imu.sample_rate_hz,
        }

    # --- faults an operator can rehearse (FaultInjector) --------------------------------
    def inject_fault(self, name: str) -> None:
        faults.inject(name, self.servos.faults, self.imu.faults)

    def clear_faults(self) -> None:
        self.servos.faults.clear()
        self.imu.faults.clear()

    def active_faults(self) -> list[str]:
        return faults.active(self.servos.faults, self.imu.faults)

    def close(self) -> None:
        """Nothing to release for an in-process rig."""
