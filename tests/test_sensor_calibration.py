"""The sensor calibration model (``rig/estimate/sensor_calibration.py``) and its ``[sensor.ID]`` tables in a rig
file: read, written back, applied the same way to a block and to samples, on BROAD trial 07's real samples."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT
from imurig.drivers.sample import samples_to_block
from imurig.errors import InputError
from imurig.rig.applied_calibration import corrected_samples
from imurig.rig.estimate.sensor_calibration import SensorCalibration, calibration_from_table
from imurig.rig.model import dump_rig, rig_from_text
from _serial_helpers import broad_chunks, reference_samples

RIG = (ROOT / "tests/data/rigs/two_imus.toml").read_text()
TABLE = '''
[sensor.imu0]
mag_unit = "au"
mag_hard_iron = [12.5, -3.0, 40.2]
mag_soft_iron = [[1.02, 0.01, 0.0], [0.01, 0.98, 0.0], [0.0, 0.0, 1.0]]
accel_bias_m_s2 = [0.05, -0.02, 0.1]
gyro_matrix = [[1.01, 0.0, 0.0], [0.0, 0.99, 0.002], [0.0, 0.0, 1.0]]
'''


def test_a_rig_file_carries_each_sensors_calibration_and_writes_it_back():
    rig = rig_from_text(RIG + TABLE, "two.toml")
    cal = rig.calibrations["imu0"]
    assert "imu1" not in rig.calibrations and cal.parts == ("mag", "accel", "gyro")
    assert cal.mag_hard_iron.tolist() == [12.5, -3.0, 40.2] and cal.accel_matrix is None
    again = rig_from_text(dump_rig(rig)).calibrations["imu0"]
    for key in ("mag_hard_iron", "mag_soft_iron", "accel_bias_m_s2", "gyro_matrix"):
        assert np.array_equal(getattr(again, key), getattr(cal, key)), key
    assert again.mag_unit == "au" and again.gyro_bias_rad_s is None


def test_a_block_and_its_samples_are_corrected_alike_by_the_written_models():
    samples = reference_samples([broad_chunks(40)], "imu0")
    block = samples_to_block(samples)
    cal = rig_from_text(RIG + TABLE).calibrations["imu0"]
    out = cal.apply_block(block)
    S, h = cal.mag_soft_iron, cal.mag_hard_iron
    assert np.allclose(out.mag, (block.mag - h) @ S.T)
    assert np.allclose(out.accel_m_s2, block.accel_m_s2 - cal.accel_bias_m_s2)
    assert np.allclose(out.gyro_rad_s, block.gyro_rad_s @ cal.gyro_matrix.T)
    assert not np.shares_memory(out.gyro_rad_s, block.gyro_rad_s)
    by_sample = corrected_samples(samples, out, cal)                 # what the stream hands on, sample by sample
    for s, raw in zip(by_sample, samples):
        assert np.allclose(s.mag, S @ (np.array(raw.mag) - h))
        assert np.allclose(s.accel_m_s2, np.array(raw.accel_m_s2) - cal.accel_bias_m_s2)
        assert np.allclose(s.gyro_rad_s, cal.gyro_matrix @ np.array(raw.gyro_rad_s))
        assert s.t_s == raw.t_s and s.counter == raw.counter
    assert SensorCalibration().apply_block(block).gyro_rad_s is block.gyro_rad_s    # uncalibrated: untouched


def test_a_magnetometer_calibration_in_another_unit_is_refused():
    samples = reference_samples([broad_chunks(5)], "imu0")
    cal = SensorCalibration(mag_unit="gauss", mag_hard_iron=np.zeros(3))
    with pytest.raises(InputError, match="calibration is in gauss but the samples are in au"):
        cal.apply_block(samples_to_block(samples))


@pytest.mark.parametrize("table, message", [
    ("[sensor.imu9]\ngyro_bias_rad_s = [0, 0, 0]\n", r"two.toml:\d+: \[sensor.imu9\]: no body has sensor 'imu9'"),
    ("[sensor.imu0]\ngyro_bias = [0, 0, 0]\n", "unknown key 'gyro_bias'"),
    ("[sensor.imu0]\naccel_matrix = [[1, 0], [0, 1]]\n", "'accel_matrix' must be 3 rows of 3 numbers"),
    ("[sensor.imu0]\nmag_soft_iron = [[1, 0, 0], [0, 1, 0], [0, 0, 0]]\n", "is singular"),
])
def test_a_wrong_calibration_table_names_the_key_and_the_form(table, message):
    with pytest.raises(InputError, match=message):
        rig_from_text(RIG + "\n" + table, "two.toml")
    assert calibration_from_table({}, "x") == SensorCalibration()
