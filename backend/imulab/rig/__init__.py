"""The rig: its DH chain, joint mapping and IMU mounts, read from a TOML config."""

from imulab.rig.config import JointConfig, MountConfig, RigConfig, load_rig_config
from imulab.rig.kinematics import RigKinematics

__all__ = ["JointConfig", "MountConfig", "RigConfig", "RigKinematics", "load_rig_config"]
