"""Sensor calibration and noise: fitting a sensor's intrinsic calibration (magnetometer hard and soft iron,
accelerometer bias, scale and misalignment, gyroscope bias and scale) from recorded or live data, how well the data
cover what the fit needs, and the sensor's noise (Allan deviation). The model fitted, and applying it to samples,
is :mod:`imurig.rig.estimate.sensor_calibration`; the mounts (sensor to segment) are :mod:`imurig.rig.mount_calibration`."""
