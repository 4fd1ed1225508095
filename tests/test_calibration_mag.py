"""Magnetometer hard and soft iron (``imurig calibrate --mag``) on BROAD's real magnetometer with a secret distortion.

Known truth: BROAD trial 02 (slow rotations in every direction) is the base. Its magnetometer is already close to
round, but not exactly (its own fit: h ~0.3 µT, S 1.5 % from identity; the field indoors is not one field to
better than ~2 %), so the "undistorted" trial here is BROAD's magnetometer corrected by its own fit, and the secret
(:data:`H_SECRET`, :data:`A_SECRET`) is then the whole distortion: ``m_dist = A m + h``, truth ``h`` and
``S = A⁻¹``. On the raw base (BROAD as it is) the recovered h is still within 0.5 µT of the secret.

Measured (this checkout, trial 02): on the round base h error 0.003 µT and S error 0.004 %; on the raw base h
error 0.35 µT, S 1.2 % (BROAD's own residual). vqf 9D heading RMSE (BROAD's movement samples against ``opt_quat``,
scored as tests/test_broad_integration.py does): round base undistorted 1.03°, distorted 55.5°, after
``calibrate --mag`` 1.04°; raw base undistorted 1.31°, distorted 55.1°, calibrated 0.95° (the fit also removes
BROAD's own residual, so it beats the raw trial by 0.36°). qmt's calibrateMagnetometerSimple (diagonal gain and
bias only, ``gain * m - bias``) on a diagonal distortion of the raw base: h error 0.36 µT (imurig 0.35 µT), heading
1.27° (imurig 0.96°); qmt takes 1.1 s on the full-rate trial, imurig's fit 0.08 s.
"""
from __future__ import annotations

import functools
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import BROAD, run_cli
from imurig.drivers.broad import BROAD_KEYS, read_broad
from imurig.errors import InputError
from imurig.rig.calibration.coverage import assess, check_coverage, coverage_of
from imurig.rig.calibration.magnetometer import fit_magnetometer, fusion_c
from imurig.rig.check.metrics import broad_rmse_deg
from imurig.rig.estimate import estimators as E
from imurig.rig.estimate.bias import estimate_bias
from imurig.rig.model import load_rig

TRIAL = "02_undisturbed_slow_rotation_B"
#: the secret: a hard-iron offset (µT) and a soft-iron distortion (symmetric, det 1: a fit's scale is free)
H_SECRET = np.array([18.0, -11.5, 25.0])
A_SECRET = np.array([[1.08, 0.06, -0.03], [0.06, 0.93, 0.04], [-0.03, 0.04, 1.01]])
A_SECRET = A_SECRET / np.linalg.det(A_SECRET) ** (1 / 3)
S_TRUE = np.linalg.inv(A_SECRET)


@functools.lru_cache(maxsize=None)
def trial(name=TRIAL):
    return read_broad(BROAD / f"{name}.hdf5")


@functools.lru_cache(maxsize=None)
def round_base():
    """BROAD 02's magnetometer made round by its own fit (the undistorted trial of the known truth)."""
    m = trial().block.mag
    return fit_magnetometer(m).apply(m)


def distort(m):
    return m @ A_SECRET.T + H_SECRET


def heading_rmse_deg(mag) -> float:
    """vqf 9D's heading RMSE on trial 02 with this magnetometer, from the first reference sample, bias from rest."""
    t = trial()
    b = t.block
    i0 = int(np.argmax(np.isfinite(t.opt_quat).all(axis=1)))
    bias = estimate_bias(b.t_s, b.gyro_rad_s)
    sub = b.rows(i0, None)
    from dataclasses import replace

    q = E.estimate("vqf", replace(sub, mag=np.ascontiguousarray(mag[i0:])), bias_rad_s=bias.bias_rad_s)
    return broad_rmse_deg(q, t.opt_quat[i0:], t.movement[i0:])["heading"]


def write_broad(path, rows_of: list[tuple[str, slice]], mag=None):
    """A BROAD-format trial of the given rows of bundled trials (concatenated), its magnetometer replaced by ``mag``."""
    parts = {k: [] for k in BROAD_KEYS}
    for name, rows in rows_of:
        with h5py.File(BROAD / f"{name}.hdf5", "r") as f:
            rate = float(f.attrs["sampling_rate"])
            for k in BROAD_KEYS:
                parts[k].append(np.asarray(f[k])[rows])
    with h5py.File(path, "w") as f:
        f.attrs["sampling_rate"] = rate
        for k in BROAD_KEYS:
            f[k] = np.concatenate(parts[k])
        if mag is not None:
            del f["imu_mag"]
            f["imu_mag"] = mag
    return path


def test_known_truth_hard_and_soft_iron_recovered():
    """The secret is recovered: h within 0.5 µT, S within 1 % (Frobenius, relative); from the raw base h too."""
    fit = fit_magnetometer(distort(round_base()))
    assert np.linalg.norm(fit.hard_iron - H_SECRET) < 0.5, fit.hard_iron
    assert np.linalg.norm(fit.soft_iron - S_TRUE) / np.linalg.norm(S_TRUE) < 0.01, fit.soft_iron
    raw = fit_magnetometer(distort(trial().block.mag))
    assert np.linalg.norm(raw.hard_iron - H_SECRET) < 0.5, raw.hard_iron
    # the classic confusion (S m - h instead of S (m - h)) would be off by |h - S h| ~ 2 µT here
    assert np.linalg.norm(raw.hard_iron - S_TRUE @ H_SECRET) > 1.0
    # the corrected field is round: its norm spreads as little as the undistorted field's, much less than raw
    assert fit.norm_spread < 0.025 and fit.raw_norm_spread > 0.1


def test_calibrate_mag_restores_vqf_heading(tmp_path):
    """``imurig calibrate --mag`` on the distorted trial writes a rig whose calibration, applied to the distorted
    samples, gives vqf 9D the undistorted heading (within 0.2°); without it the heading is tens of degrees off."""
    dist = write_broad(tmp_path / "distorted.hdf5", [(TRIAL, slice(None))], mag=distort(round_base()))
    out = tmp_path / "rig.toml"
    proc = run_cli("calibrate", "--mag", f"imu0={dist}", "-o", str(out), "--fusion", str(tmp_path / "f.json"))
    assert "norm spread" in proc.stderr and "coverage" in proc.stderr
    cal = load_rig(out).calibrations["imu0"]
    assert cal.mag_unit == "uT" and cal.parts == ("mag",)
    corrected = cal.apply_block(read_broad(dist).block).mag
    undistorted, distorted, calibrated = (heading_rmse_deg(m) for m in (round_base(), distort(round_base()),
                                                                          corrected))
    assert abs(calibrated - undistorted) < 0.2, (undistorted, calibrated)
    assert distorted > 20 and distorted > 10 * calibrated, (distorted, calibrated)
    # Fusion's constants are the same model: S (m - h) with its softIronMatrix (row-major) and hardIronOffset
    import json

    fusion = json.loads((tmp_path / "f.json").read_text())
    s, h = np.array(fusion["softIronMatrix"]), np.array(fusion["hardIronOffset"])
    np.testing.assert_allclose((read_broad(dist).block.mag[:100] - h) @ s.T, corrected[:100], atol=1e-9)


def test_fusion_c_constants():
    fit = fit_magnetometer(distort(round_base()))
    text = fusion_c(fit)
    assert "const FusionMatrix softIronMatrix" in text and "const FusionVector hardIronOffset" in text
    numbers = [float(x) for x in text.split("hardIronOffset = {")[1].split("}")[0].replace("f", "").split(",")]
    np.testing.assert_allclose(numbers, fit.hard_iron, rtol=1e-6)


def test_full_soft_iron_finds_the_rotation_from_the_dip():
    """A full S: a secret that also rotates the magnetometer 4° against the accelerometer is found by the full fit
    (the field's dip to gravity made constant) and not by the symmetric one. The truth is relative to the base's
    own full fit: by the dip, BROAD's magnetometer is itself turned ~4.4° about x against its accelerometer."""
    from scipy.spatial.transform import Rotation

    r = Rotation.from_rotvec(np.radians([3.0, -2.0, 2.0])).as_matrix()
    a_full = r @ A_SECRET
    m = round_base() @ a_full.T + H_SECRET
    acc = trial().block.accel_m_s2
    full = fit_magnetometer(m, shape="full", accel_m_s2=acc)
    sym = fit_magnetometer(m)
    truth = fit_magnetometer(round_base(), shape="full", accel_m_s2=acc).soft_iron @ np.linalg.inv(a_full)
    err_full = np.linalg.norm(full.soft_iron - truth) / np.linalg.norm(truth)
    err_sym = np.linalg.norm(sym.soft_iron - truth) / np.linalg.norm(truth)
    assert err_full < 0.01 < err_sym, (err_full, err_sym)


def test_qmt_simple_calibration_compared():
    """qmt.calibrateMagnetometerSimple (diagonal gain, bias: ``gain * m - bias``) applies to a diagonal distortion
    only; on one of the raw base both find the hard iron within 0.5 µT, and imurig's S is its diagonal within 1 %."""
    qmt = pytest.importorskip("qmt")
    t = trial()
    diag = np.diag([1.08, 0.93, 1.0])
    m = t.block.mag @ diag.T + H_SECRET
    rows = slice(0, None, 4)                          # every fourth sample (71 Hz): the same answer, a quarter the time
    gain, bias, ok = qmt.calibrateMagnetometerSimple(t.block.gyro_rad_s[rows], t.block.accel_m_s2[rows], m[rows],
                                                     4.0 / t.rate_hz)
    assert ok
    ours = fit_magnetometer(m)
    assert np.linalg.norm(bias / gain - H_SECRET) < 0.5
    assert np.linalg.norm(ours.hard_iron - H_SECRET) < 0.5
    np.testing.assert_allclose(np.diag(ours.soft_iron) / np.diag(ours.soft_iron).mean(), gain / gain.mean(),
                               rtol=0.01)


# -- bad input: one clear line, nothing written --------------------------------------------------------------------
def test_too_little_coverage_names_missing_directions(tmp_path):
    """BROAD 10 (slow translation, hardly turned): refused, naming the directions missing; nothing written."""
    out = tmp_path / "rig.toml"
    proc = run_cli("calibrate", "--mag", str(BROAD / "10_undisturbed_slow_translation_A.hdf5"), "-o", str(out),
                   check=False)
    assert proc.returncode == 1 and not out.exists()
    line = proc.stderr.strip()
    assert "\n" not in line and "too little coverage" in line and "missing: " in line and "+x" in line
    # the first 10 s of trial 02 (the sensor at rest) are refused alike, the full trial is not
    cov = coverage_of(trial().block.mag[:2860])
    with pytest.raises(InputError, match="too little coverage"):
        check_coverage(cov)
    check_coverage(assess(trial().block.mag, "uT")[1])


def test_disturbed_field_refused_with_norm_spread(tmp_path):
    """Half of trial 02 then trial 33 while a magnet is on the sensor: no one ellipsoid; refused with the spread."""
    rate = trial().rate_hz
    bad = write_broad(tmp_path / "disturbed.hdf5", [(TRIAL, slice(0, 26000)),
                                                    ("33_disturbed_attached_magnet_2cm",
                                                     slice(int(40 * rate), int(100 * rate)))])
    out = tmp_path / "rig.toml"
    proc = run_cli("calibrate", "--mag", str(bad), "-o", str(out), check=False)
    assert proc.returncode == 1 and not out.exists()
    line = proc.stderr.strip()
    assert "\n" not in line and "field was disturbed" in line and "norm spreads" in line, line


def test_sensor_without_magnetometer_refused(tmp_path):
    t = trial()
    csv = tmp_path / "no_mag.csv"
    rows = np.column_stack([t.t_s, t.block.gyro_rad_s, t.block.accel_m_s2])[:3000]
    np.savetxt(csv, rows, delimiter=",", header="t,gx,gy,gz,ax,ay,az", comments="", fmt="%.9g")
    out = tmp_path / "rig.toml"
    proc = run_cli("calibrate", "--mag", str(csv), "-o", str(out), check=False)
    assert proc.returncode == 1 and not out.exists()
    line = proc.stderr.strip()
    assert "\n" not in line and "no magnetometer" in line and str(csv) in line, line


# -- live -----------------------------------------------------------------------------------------------------------
def test_live_port_calibration_with_coverage_view(tmp_path):
    """``--port`` on a pty fed with the first half of the bundled Xsens recording of BROAD 07 (mag in "au"): the
    view renders offscreen (cells seen and missing both drawn); stopped by Ctrl-C once everything was sent, the
    calibration of what was read is written in the samples' unit (exit 130, as record's and live's after SIGINT)
    and agrees with the offline fit of the samples that reached the port."""
    import signal

    from _serial_helpers import _bundled_reads, reference_samples
    from imurig.drivers.pty_feeder import PtyFeeder

    reads = _bundled_reads()
    half = reads[:len(reads) // 2]                     # 92 s of turning: enough coverage to be written
    feeder = PtyFeeder([(t - half[0][0], d) for t, d in half], speed=0, wait_for_reader=True)
    out, shot = tmp_path / "live.toml", tmp_path / "coverage.png"
    feeder.start()
    try:
        proc = subprocess.Popen([sys.executable, "-m", "imurig.cli", "calibrate", "--mag", "--port",
                                 f"imu0={feeder.port_path}", "--protocol", "xsens", "--baud", "115200",
                                 "--duration", "60", "--screenshot", str(shot), "-o", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert feeder.done.wait(60)
        time.sleep(0.3)             # the last bytes in the pty's buffer are read (the source started long ago)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        feeder.close()
    assert proc.returncode == 130, err
    cal = load_rig(out).calibrations["imu0"]
    assert cal.mag_unit == "au"
    from PIL import Image

    pixels = np.asarray(Image.open(shot).convert("RGB")).reshape(-1, 3).astype(int)
    green = ((pixels[:, 1] > 120) & (pixels[:, 0] < 90)).sum()
    red = ((pixels[:, 0] > 180) & (pixels[:, 1] < 60)).sum()
    assert green > 500 and red > 500                      # cells seen and cells missing are both drawn
    sent = [s.mag for s in reference_samples(feeder.written_segments(), "imu0") if s.mag is not None]
    offline = fit_magnetometer(np.array(sent), "au")
    assert np.linalg.norm(cal.mag_hard_iron - offline.hard_iron) < 0.5
    assert "imu0" in err and "coverage" in err


def test_live_sensor_without_magnetometer_refused_at_once(tmp_path):
    """Live from a pty sending BROAD 02's gyro and accelerometer as Arduino csv lines (no magnetometer): one line
    says so before any window opens; nothing written."""
    from imurig.drivers.pty_feeder import PtyFeeder

    t = trial()
    rows = np.column_stack([t.t_s, np.degrees(t.block.gyro_rad_s), t.block.accel_m_s2 / 9.80665])[:600]
    lines = [(i * 0.0035, (",".join(f"{v:.5f}" for v in r) + "\n").encode()) for i, r in enumerate(rows)]
    feeder = PtyFeeder(lines, speed=1.0, wait_for_reader=True)
    out = tmp_path / "rig.toml"
    feeder.start()
    try:
        proc = subprocess.run([sys.executable, "-m", "imurig.cli", "calibrate", "--mag", "--port", feeder.port_path,
                               "--protocol", "csv", "--baud", "115200", "--duration", "5", "--screenshot",
                               str(tmp_path / "c.png"), "-o", str(out)], capture_output=True, text=True,
                              timeout=60)
    finally:
        feeder.close()
    assert proc.returncode == 1 and not out.exists() and not (tmp_path / "c.png").exists()
    line = proc.stderr.strip()
    assert "\n" not in line and "no magnetometer" in line and feeder.port_path in line, line


def test_mag_table_merged_into_the_given_rig(tmp_path):
    """With --rig, the sensor's [sensor.ID] table gets the magnetometer part; its accelerometer part is kept, the
    rest of the rig too; --json says what was fitted."""
    rig = tmp_path / "rig.toml"
    rig.write_text('name = "one"\n\n[[body]]\nname = "hand"\nsensor = "imu7"\nlever_arm_m = [0.0, 0.0, 0.0]\n\n'
                   '[sensor.imu7]\naccel_bias_m_s2 = [0.05, -0.02, 0.1]\n')
    out = tmp_path / "out.toml"
    proc = run_cli("calibrate", "--mag", str(BROAD / f"{TRIAL}.hdf5"), "--rig", str(rig), "-o", str(out), "--json")
    import json

    report = json.loads(proc.stdout)["imu7"]
    cal = load_rig(out).calibrations["imu7"]
    assert cal.parts == ("mag", "accel")
    np.testing.assert_allclose(cal.accel_bias_m_s2, [0.05, -0.02, 0.1])
    np.testing.assert_allclose(cal.mag_hard_iron, report["fit"]["hard_iron"])
    assert report["coverage"]["missing"] == ["+x"] and report["fit"]["mag_unit"] == "uT"
    assert load_rig(out).body("hand").sensor == "imu7"
