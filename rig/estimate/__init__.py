"""Estimation: body-frame gyro rates (and accelerometer, magnetometer) -> orientation ``q_ref_body`` of one sensor.
The integrator on the unit sphere, gyro bias, and the registry of estimators with their streaming and batch forms."""
