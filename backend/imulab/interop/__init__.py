"""Other tools' data in, imulab calibrations out (imu_tk, imucal, firmware headers)."""
