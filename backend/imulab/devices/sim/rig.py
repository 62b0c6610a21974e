"""The simulated rig back-end: servo bus + IMU + clock, with its ground truth on record."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.devices import faults
from imulab.devices.description import BackendDescription
from imulab.devices.sim.bias_drift import BiasDrift
from imulab.devices.sim.chain import BuiltChain
from imulab.devices.sim.clock import SimClock
from imulab.devices.sim.error_model import ImuErrorModel
from imulab.devices.sim.imu import SimImu
from imulab.devices.sim.servo import SimServoBus
from imulab.devices.sim.thermal import DieTemperature, draw_thermal_coefficients
from imulab.devices.sim.truth import GroundTruth, ground_truth
from imulab.rig.config import AX12_DEG_PER_UNIT, MountConfig, RigConfig

Arr = NDArray[np.float64]

# Earth's field at Medellín (≈30 µT, inclination 25° down, declination −8°), world x = north.
MEDELLIN_FIELD_WORLD_UT = (26.9, -3.8, -12.7)
MOUNT_ERROR_DEG = 1.0  # how far the box sits from the nominal mount, per axis
UP_LEVEL = np.array([0.0, 0.0, 1.0])


def mount_transform(mount: MountConfig) -> Arr:
    """T_tool_imu of a mount as the rig config gives it, 4×4: its rpy as scipy's "xyz"
    (about the tool's fixed x, then y, then z), then its offset (m)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", mount.rpy_deg, degrees=True).as_matrix()
    T[:3, 3] = mount.offset_m
    return T


class SimRig:
    """An in-process rig whose true IMU error model and mounts are known.

    The true mount of each remount is the config's nominal mount turned by a small random
    rotation (the box never sits exactly as drawn). It is the IMU's `Motion`: the box's
    pose and field for many instants at once.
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
        self.chain = BuiltChain(config.links, self.build)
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
        self._remounts = 0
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
            self,
            self.error_model,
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

    # --- the IMU's motion ----------------------------------------------------------------
    @property
    def revision(self) -> int:
        """Changes with every servo command and remount (the motion ahead changes)."""
        return self.servos.revision + self._remounts

    def true_joints_deg(self, t: Arr) -> Arr:
        """(n, 2) the links' true DH angles at simulated times t (n,)."""
        return np.column_stack(
            [
                j.sign * (self.servos.link_units(j.servo_id, t) - j.zero_unit) * AX12_DEG_PER_UNIT
                for j in self.config.joints
            ]
        )

    def true_joint_deg(self, t: float) -> tuple[float, float]:
        """The links' true DH angles at simulated time t."""
        q = self.true_joints_deg(np.array([t]))[0]
        return float(q[0]), float(q[1])

    def frames(self, t: Arr) -> tuple[Arr, Arr, Arr]:
        """(R_level_imu (n, 3, 3), p_level_imu m (n, 3), field at the IMU µT (n, 3)) at
        simulated times t (n,). The field, in the level frame: the Earth's, servo 1's
        magnets (fixed in the base), servo 2's (fixed in link 1) and its coils' while its
        torque is on."""
        b, R_level_base = self.build, self.chain.R_level_base
        T_base_link1, T_base_tool = self.chain.transforms(self.true_joints_deg(t))
        T_base_imu = T_base_tool @ self.true_T_tool_imu[self.mount]
        R_level_imu = R_level_base @ T_base_imu[:, :3, :3]
        p_level_imu = T_base_imu[:, :3, 3] @ R_level_base.T
        field = np.broadcast_to(
            self.field_world_uT + R_level_base @ np.asarray(b.servo1_field_uT), (len(t), 3)
        )
        servo2 = np.asarray(b.servo2_field_uT, dtype=float)
        if self.servos.torque_on(self.config.joints[1].servo_id):
            servo2 = servo2 + np.asarray(b.holding_field_uT)
        if servo2.any():
            field = field + (R_level_base @ T_base_link1[:, :3, :3]) @ servo2
        return R_level_imu, p_level_imu, np.asarray(field, dtype=np.float64)

    def quiet(self, t: Arr) -> NDArray[np.bool_]:
        return self.servos.quiet(t)

    def T_level_imu_at(self, t: float) -> Arr:
        """The IMU box's true pose in the level frame (gravity along +z), 4×4."""
        R, p, _ = self.frames(np.array([t]))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R[0], p[0]
        return T

    def field_at(self, t: float) -> Arr:
        """The field at the IMU in the level frame, µT (see `frames`)."""
        return self.frames(np.array([t]))[2][0]

    def _load_side(self, servo_id: int, t: Arr) -> Arr:
        """Which way the carried box's weight turns servo 2 at times t (n,) (its gear play
        rests that way: ±1); NaN for servo 1, whose axis its weight does not turn."""
        if servo_id != self.config.joints[1].servo_id:
            return np.full(len(t), np.nan)
        q = np.column_stack(  # the pots', within the gear play of the links'
            [
                j.sign * (self.servos.pot_units(j.servo_id, t) - j.zero_unit) * AX12_DEG_PER_UNIT
                for j in self.config.joints
            ]
        )
        T_tool = self.chain.transforms(q)[1]
        R_level_tool = self.chain.R_level_base @ T_tool[:, :3, :3]
        lever = R_level_tool @ np.asarray(self.config.simulator.load_com_m)
        torque = np.einsum("ki,ki->k", np.cross(lever, -UP_LEVEL), R_level_tool[:, :, 2])
        return np.where(np.abs(torque) < 1e-9, np.nan, np.sign(torque))

    def remounted(self, mount: int) -> None:
        if not 0 <= mount < len(self.true_T_tool_imu):
            raise ValueError(f"the rig config defines mounts 0–{len(self.true_T_tool_imu) - 1}")
        self.mount = mount
        self._remounts += 1

    def truth(self) -> GroundTruth:
        """Everything a fit should recover: the part, its mounts, the field and the rig as
        built (said in the contract's terms by devices/sim/truth.py)."""
        return ground_truth(self)

    def describe(self) -> BackendDescription:
        return BackendDescription(
            kind="sim",
            rig=self.config.name,
            seed=self.seed,
            device_id=f"sim-imu-{self.seed}",
            clock_speed=None if math.isinf(self.clock.speed) else self.clock.speed,
            sample_rate_hz=self.imu.sample_rate_hz,
        )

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
