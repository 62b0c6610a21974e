"""The simulated rig back-end: servo bus + IMU + clock, with its ground truth on record."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.devices import faults
from imulab.devices.sim.bias_drift import BiasDrift
from imulab.devices.sim.clock import SimClock
from imulab.devices.sim.error_model import ImuErrorModel
from imulab.devices.sim.imu import SimImu
from imulab.devices.sim.servo import SimServoBus
from imulab.devices.sim.thermal import DieTemperature, draw_thermal_coefficients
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
        scatter of one sweep (default: seed), so the same IMU can be swept again. The rig is
        built as the config's [simulator] says (perfectly, unless it says otherwise)."""
        self.config = config
        self.seed = seed
        self.build = config.simulator.build
        self.kinematics = RigKinematics(config, self.build)
        rng = np.random.default_rng(seed)
        sim = config.simulator
        # the thermal coefficients from a stream of their own: the part's other draws stay
        acc_c, gyro_c = draw_thermal_coefficients(sim, np.random.default_rng([seed, 4]))
        self.error_model = (
            ImuErrorModel.draw(rng)
            .with_noise_scaled(sim.noise_scale)
            .with_thermal(acc_c, gyro_c, sim.thermal_ref_c)
        )
        self.die = DieTemperature(sim)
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
        self.servos.gear_play_deg = sim.gear_play_deg
        if sim.backlash == "load":
            self.servos.backlash_side = self._load_side
        self.servos.random_play = sim.backlash == "random"
        self.servos.heat_at = self.die.servo_rise_c
        self.imu = SimImu(
            self.clock,
            self.T_level_imu_at,
            self.servos.all_quiet,
            self.error_model,
            self.field_at,
            config.imu.sample_rate_hz,
            np.random.default_rng([run, 2]),
            die=self.die,
            acc_step_g=sim.acc_step_g,
            drift=BiasDrift(sim, config.imu.sample_rate_hz, np.random.default_rng([run, 3])),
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
        """The IMU box's true pose in the rig's base frame at simulated time t, 4×4."""
        q1, q2 = self.true_joint_deg(t)
        return self.kinematics.T_world_imu(q1, q2, self.true_T_tool_imu[self.mount])

    def T_level_imu_at(self, t: float) -> Arr:
        """The IMU box's true pose in the level frame (gravity along +z), 4×4."""
        T = self.T_world_imu_at(t).copy()
        T[:3, :] = self.kinematics.R_level_base @ T[:3, :]
        return T

    def field_at(self, t: float) -> Arr:
        """The field at the IMU in the level frame, µT: the Earth's, servo 1's magnets (fixed
        in the base), servo 2's (fixed in link 1) and its coils' while its torque is on."""
        b = self.build
        R_level_base = self.kinematics.R_level_base
        field = self.field_world_uT + R_level_base @ np.asarray(b.servo1_field_uT)
        if any(b.servo2_field_uT) or any(b.holding_field_uT):
            q1, q2 = self.true_joint_deg(t)
            R_level_link1 = R_level_base @ self.kinematics.link_transforms(q1, q2)[0][:3, :3]
            servo2 = np.asarray(b.servo2_field_uT, dtype=float)
            if self.servos.torque_on(self.config.joints[1].servo_id):
                servo2 = servo2 + np.asarray(b.holding_field_uT)
            field = field + R_level_link1 @ servo2
        return field

    def _load_side(self, servo_id: int, t: float) -> float | None:
        """Which way the carried box's weight turns servo 2 (its gear play rests that way);
        None for servo 1, whose axis its weight does not turn."""
        if servo_id != self.config.joints[1].servo_id:
            return None
        j1, j2 = self.config.joints  # the pots', within the gear play of the links'
        q1 = j1.deg_from_unit(self.servos.pot_unit(j1.servo_id, t))
        q2 = j2.deg_from_unit(self.servos.pot_unit(j2.servo_id, t))
        T_tool = self.kinematics.link_transforms(q1, q2)[1]
        R_level_tool = self.kinematics.R_level_base @ T_tool[:3, :3]
        lever = R_level_tool @ np.asarray(self.config.simulator.load_com_m)
        torque = np.cross(lever, [0.0, 0.0, -1.0]) @ R_level_tool[:, 2]
        return None if abs(torque) < 1e-9 else float(np.sign(torque))

    def remounted(self, mount: int) -> None:
        if not 0 <= mount < len(self.true_T_tool_imu):
            raise ValueError(f"the rig config defines mounts 0–{len(self.true_T_tool_imu) - 1}")
        self.mount = mount

    def truth(self) -> dict[str, Any]:
        """Everything a fit should recover, JSON-ready: the part, its mounts, the field and
        the rig as built."""
        return {
            "calibration": self.error_model.as_calibration().model_dump(mode="json"),
            "R_tool_imu": [T[:3, :3].tolist() for T in self.true_T_tool_imu],
            "field_world_uT": self.field_world_uT.tolist(),
            "rig": self.build.model_dump(),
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
