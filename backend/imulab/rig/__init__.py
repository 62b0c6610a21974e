"""The rig: its DH chain, joint mapping and IMU mounts, read from a TOML config
(`imulab.rig.config`), its kinematics (`imulab.rig.kinematics`) and its own calibration."""
