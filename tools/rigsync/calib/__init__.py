"""IMU and camera-IMU calibration from rigsync logs: multi-position IMU, Allan deviation, camera-IMU rotation/time."""
