"""The accuracy check as a library (``rig.check.sensor_check``): typed parameters, a typed result, and steps that a
check of several IMUs can run one sensor at a time. The end-to-end behaviour of ``imurig check`` is in test_check.py."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from _check_helpers import TRIAL07, rot
from conftest import BROAD, REPLAY_LOGS, run_cli
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.drivers.inputs import open_samples
from imurig.errors import InputError
from imurig.rig.check import align
from imurig.rig.check.reference import load_reference
from imurig.rig.check.sensor_check import CHECK_STEPS, CheckParams, Motion, check_one, mount_rotation, synchronise

TRIAL02 = BROAD / "02_undisturbed_slow_rotation_B.hdf5"


def test_params_are_checked_when_made():
    with pytest.raises(TypeError):
        CheckParams(max_lag=3.0)                  # a misspelt setting is an error, never silently ignored
    for kwargs, param in [({"max_lag_s": 0.0}, "max_lag_s"), ({"estimators": ("gyro", "kalman")}, "estimators"),
                          ({"lab_up": "up"}, "lab_up"), ({"marker_unit": "inch"}, "marker_unit"),
                          ({"static_s": (5.0, 1.0)}, "static_s")]:
        with pytest.raises(InputError) as info:
            CheckParams(**kwargs)
        assert info.value.param == param and param in str(info.value)
    p = CheckParams(markers=["M1", "M2", "M3"], estimators=["gyro"])
    assert p.markers == ("M1", "M2", "M3") and p.estimators == ("gyro",)      # frozen all the way down
    with pytest.raises(AttributeError):
        p.max_lag_s = 1.0


def test_the_command_line_shows_its_flags_for_the_params(tmp_path):
    args = ("check", str(TRIAL02), "-o", str(tmp_path), "--no-ribbon")
    proc = run_cli(*args, "--max-lag", "0", check=False)
    assert proc.returncode == 1 and "imurig check: error: --max-lag: max_lag_s must be > 0 s" in proc.stderr
    proc = run_cli(*args, "--estimator", "kalman", check=False)
    assert proc.returncode == 1 and "error: --estimator: estimators kalman not available" in proc.stderr
    proc = run_cli(*args, "--bias", "1,2", check=False)
    assert proc.returncode == 1 and "error: --bias: bias takes auto, none, X,Y,Z" in proc.stderr
    proc = run_cli("check", str(REPLAY_LOGS / "arm_pair_xsens.mcap"), "-r", str(TRIAL02), "-o", str(tmp_path),
                   check=False)
    assert proc.returncode == 1 and "error: --port: " in proc.stderr and "ttyUSB0, ttyUSB1" in proc.stderr


def test_check_one_returns_the_metrics_and_the_report_arrays():
    steps = []
    result = check_one(TRIAL02, TRIAL02, CheckParams(estimators=("gyro",)), progress=steps.append)
    assert steps == list(CHECK_STEPS)
    m = result.metrics
    with h5py.File(TRIAL02, "r") as f:          # the trial's own mask and reference, read here
        movement = np.asarray(f["movement"], dtype=bool)
        valid = np.isfinite(np.asarray(f["opt_quat"])).all(axis=1)
    assert m["samples_scored"] == int((movement & valid).sum()) == int(result.scored.sum())
    assert list(result.series) == ["gyro"] and result.series["gyro"].shape == (len(movement), 4)
    total = result.errors_deg["gyro"]["total"][result.scored]
    assert m["rmse_total_deg"] == pytest.approx(np.sqrt(np.mean(total ** 2)), rel=1e-12)
    assert m["max_error_deg"] == pytest.approx(total.max(), rel=1e-12)
    assert result.sync is not None and -5e-3 < m["time_offset_measured_s"] < -3.5e-3   # the gyro's own delay
    assert result.warnings is m["warnings"] and result.notes == ()
    assert len(result.t_imu_on_ref_s) == len(result.speed_imu_rad_s) == len(movement)


def test_the_steps_serve_one_sensor_at_a_time():
    """What a rig check does: each port of a two-IMU recording on its own clock, against the trial it carries
    (arm_pair: ttyUSB0 is trial 02 from 100 s on its device clock, ttyUSB1 trial 07 from 470 s)."""
    for port, path in (("ttyUSB0", TRIAL02), ("ttyUSB1", TRIAL07)):
        block = open_samples(REPLAY_LOGS / "arm_pair_xsens.mcap", port=port)
        ref = load_reference(path)
        imu_motion, ref_motion = Motion.of_imu(block), Motion.of_reference(ref)
        clock = synchronise(imu_motion, ref_motion, time_offset_s=-round(block.t_s[0]))
        # The same method on the trial's own, synchronised streams finds the gyro's filter delay: the recovered
        # offset is the device clock's start plus that delay.
        tr = read_broad(path)
        own = align.estimate_time_offset(tr.t_s, Motion.of_imu(tr.block).speed_rad_s, ref.t_s,
                                         ref_motion.speed_rad_s).offset_s
        assert clock.found.offset_s == pytest.approx(-block.t_s[0] + own, abs=1.0 / tr.rate_hz), port
        assert clock.as_metrics()["time_offset_s"] == clock.found.offset_s


def test_the_mount_step_recovers_a_known_rotation():
    tr = read_broad(TRIAL07)
    sel = slice(int(25 * tr.rate_hz), int(75 * tr.rate_hz))
    q_cluster_sensor = rot([20, -35, 50])
    # the reference body: a cluster carrying the sensor at q_cluster_sensor, q_lab_cluster = q_lab_sensor ⊗ q_cs⁻¹
    q_lab_cluster = quat.multiply(tr.opt_quat[sel], quat.conjugate(q_cluster_sensor))
    imu = Motion.of_rates(tr.t_s[sel], tr.block.gyro_rad_s[sel])
    ref = Motion.of_rates(tr.t_s[sel], align.body_rate_from_orientation(tr.t_s[sel], q_lab_cluster))
    clock = synchronise(imu, ref)
    mount = mount_rotation(imu, clock, ref)
    assert np.degrees(quat.angle_between_rad(mount.q_cluster_sensor, q_cluster_sensor)) < 0.5
    assert mount.as_metrics()["misalignment_deg"] == pytest.approx(
        np.degrees(quat.angle_between_rad(quat.IDENTITY, q_cluster_sensor)), abs=0.5)
    assert mount_rotation(imu, clock, ref, given=True).as_metrics()["mount_given"] is True


def test_building_the_command_line_does_not_load_the_check():
    """Every command's parser is built at start-up; the check's scipy.signal (about a second) waits for ``check``
    to run. A slow start showed up as a live ``record --baud auto`` reading a port's backlog of wrong-baud bytes."""
    import subprocess
    import sys

    code = ("import sys; from imurig.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('scipy.signal', 'imurig.rig.check.sensor_check', 'imurig.rig.check.align', 'h5py') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("drift", [False, True])
def test_a_hinted_sync_keeps_its_lags_on_the_offsets_scale(drift):
    """The ``time_offset_s`` hint is part of everything the search reports: the offset lies among the candidate lags
    (the sync plot draws it on them) and at the peak of the correlation curve."""
    tr = read_broad(TRIAL07)
    sel = slice(int(25 * tr.rate_hz), int(75 * tr.rate_hz))
    t = tr.t_s[sel]
    imu = Motion.of_rates(t + 37.0, tr.block.gyro_rad_s[sel])     # the IMU clock 37 s ahead
    ref = Motion.of_rates(t, align.body_rate_from_orientation(t, tr.opt_quat[sel]))
    plain = synchronise(imu, ref, drift=drift).found
    found = synchronise(imu, ref, time_offset_s=-36.9, drift=drift).found
    assert found.offset_s == pytest.approx(plain.offset_s, abs=1.0 / tr.rate_hz)
    assert found.lags_s.min() <= found.offset_s <= found.lags_s.max()
    peak = found.lags_s[np.nanargmax(found.correlation)]
    assert abs(peak - found.offset_s) <= found.grid_dt_s
    assert abs(plain.lags_s[np.nanargmax(plain.correlation)] - peak) <= found.grid_dt_s


def test_which_estimators_need_an_accelerometer_is_the_registrys_word(monkeypatch):
    """default_estimators asks each class's ``needs_accel``, not its name: a gyro-only estimator of any name runs on
    a block without accelerometer, one named gyro* that needs it does not."""
    from imurig.drivers.sample import SampleBlock
    from imurig.rig.check.sensor_check import default_estimators
    from imurig.rig.estimate import estimators as E

    class Spin(E.Estimator):
        name = "spin-test"

        def update(self, t_s, gyro_rad_s, *rest):
            return np.tile(self.q0, (len(t_s), 1))

    class GyroAccel(Spin):
        name = "gyro-accel-test"
        needs_accel = True

    try:
        monkeypatch.setattr(E, "ESTIMATORS", ("gyro", "spin-test", "gyro-accel-test"))
        block = SampleBlock(t_s=np.arange(10) * 0.01, gyro_rad_s=np.zeros((10, 3)))
        names, warnings = default_estimators(block, "imu.csv")
        assert names == ["gyro", "spin-test"]
        assert warnings == ["imu.csv: no accelerometer columns, so only gyro, spin-test ran"]
        with_accel = SampleBlock(t_s=block.t_s, gyro_rad_s=block.gyro_rad_s, accel_m_s2=np.zeros((10, 3)))
        assert default_estimators(with_accel)[0] == ["gyro", "spin-test", "gyro-accel-test"]
    finally:
        E.ESTIMATOR_CLASSES.pop("spin-test", None)
        E.ESTIMATOR_CLASSES.pop("gyro-accel-test", None)
