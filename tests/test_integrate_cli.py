"""``imurig integrate`` as a user runs it: BROAD input, bias from rest, estimators, rig points, errors."""
from __future__ import annotations

import csv
import re

import numpy as np
import pytest

from conftest import BROAD, DATA
from imurig import quat
from imurig.rig.estimate.integrate import integrate

TRIAL = BROAD / "07_undisturbed_fast_rotation_B.hdf5"


def load(path):
    with open(path) as f:
        header = f.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_broad_trial_gyro_from_reference_with_bias_from_rest(cli, tmp_path):
    out = tmp_path / "q.csv"
    proc = cli("integrate", str(TRIAL), "--bias", "auto", "--q0", "ref", "-o", str(out))
    header, table = load(out)
    assert header == ["t", "qw", "qx", "qy", "qz"] and len(table) == 52518
    first = np.flatnonzero(np.isfinite(table[:, 1]))[0]
    assert first == 791 and np.isnan(table[:first, 1:]).all()                  # first valid opt_quat
    np.testing.assert_allclose(np.linalg.norm(table[first:, 1:], axis=1), 1.0, atol=1e-12)
    assert "method centred4" in proc.stderr and "from rest 0.000-26.859 s" in proc.stderr
    total = float(re.search(r"total ([0-9.]+)°", proc.stderr).group(1))
    assert 3.0 < total < 4.5                                                   # see test_broad_integration


def test_vqf_with_the_default_rig_pointer(cli, tmp_path):
    out = tmp_path / "q.csv"
    proc = cli("integrate", str(TRIAL), "--estimator", "vqf", "--rig", str(DATA / "rigs" / "pointer.toml"),
               "-o", str(out))
    header, table = load(out)
    assert header == ["t", "qw", "qx", "qy", "qz", "tip_x", "tip_y", "tip_z"]
    np.testing.assert_allclose(np.linalg.norm(table[:, 5:8], axis=1), 1.0, atol=1e-12)
    assert float(re.search(r"total ([0-9.]+)°", proc.stderr).group(1)) < 3.0


def test_a_recording_integrates_as_the_trial_it_was_made_from(cli, tmp_path):
    """The bundled recording carries trial 07 as Xsens float32 on a device clock 100 s in: integrated from the same
    start it gives the trial's own orientations, to float32 rounding of the rates."""
    from conftest import BUNDLED_LOG

    q0 = "0.5,0.5,-0.5,0.5"
    rec, trial = tmp_path / "rec.csv", tmp_path / "trial.csv"
    proc = cli("integrate", str(BUNDLED_LOG), "--q0", q0, "-o", str(rec))
    assert "52518 gyro samples decoded as xsens" in proc.stderr and "0 checksum errors" in proc.stderr
    cli("integrate", str(TRIAL), "--q0", q0, "-o", str(trial))
    (_, a), (_, b) = load(rec), load(trial)
    assert len(a) == len(b) == 52518
    np.testing.assert_allclose(a[:, 0] - 100.0, b[:, 0], atol=1e-9)
    angle_deg = np.degrees(2 * np.arccos(np.clip(np.abs((a[:, 1:] * b[:, 1:]).sum(axis=1)), 0, 1)))
    assert angle_deg.max() < 1e-3
    two_ports = cli("integrate", str(BUNDLED_LOG.parent / "arm_pair_xsens.mcap"), check=False)
    assert two_ports.returncode == 1 and "error: --port: " in two_ports.stderr


def samples_csv(tmp_path, t, w):
    path = tmp_path / "s.csv"
    np.savetxt(path, np.column_stack([t, w]), delimiter=",", header="t,gx,gy,gz", comments="")
    return path


def test_gaps_and_drops_are_reported_and_bias_given(cli, tmp_path):
    t = np.arange(400) * 0.01
    t[200:] += 0.3
    t[50] = t[48]                   # late: dropped (a NaN row)
    t[60] = t[59]                   # repeated: kept (a zero step)
    w = np.tile([0.0, 0.0, 0.5], (400, 1))
    out = tmp_path / "q.csv"
    proc = cli("integrate", str(samples_csv(tmp_path, t, w)), "--bias", "0,0,0.5", "-o", str(out))
    assert "1 gaps (longest 0.31 s)" in proc.stderr and "1 out-of-order and" in proc.stderr
    assert "1 repeated times kept" in proc.stderr and "(given)" in proc.stderr
    _, table = load(out)
    assert len(table) == 400 and np.isnan(table[50, 1:]).all()
    np.testing.assert_allclose(table[np.arange(400) != 50, 1:], np.tile([1.0, 0, 0, 0], (399, 1)), atol=1e-15)


@pytest.mark.parametrize("extra, message", [
    (("--bias", "auto"), "no rest phase of 1.0 s found"),
    (("--bias", "1,2"), "--bias: bias takes none, auto, online, X,Y,Z"),
    (("--method", "deltaq"), "--method deltaq needs device increments"),
    (("--estimator", "vqf"), "needs accelerometer columns ax,ay,az"),
    (("--rig", "tests/data/rigs/arm.toml"), "rig has 2 sensors"),
    (("--q0", "ref"), "--q0 ref needs a BROAD trial"),
])
def test_user_errors_are_one_line(cli, tmp_path, extra, message):
    t = np.arange(300) * 0.01
    w = np.column_stack([np.sin(t * 7), np.cos(t * 5), t])
    proc = cli("integrate", str(samples_csv(tmp_path, t, w)), *extra, check=False)
    assert proc.returncode == 1, proc.stderr
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_deltatheta_on_a_vectornav_capture_composes_the_devices_own_increments(cli, tmp_path):
    """A VN-310's real output with DeltaTheta (tests/data/vectornav/vn310_imu_deltatheta.bin, made from INSTINCT's
    log instinct_vn310_imu.csv by make_vn310_deltatheta.py): ``--method deltatheta`` integrates the increments the
    log holds (read here from the CSV, not through the decoder), and agrees with the same sensor's angular rate
    integrated; a capture without DeltaTheta is still refused."""
    vn = DATA / "vectornav"
    with open(vn / "instinct_vn310_imu.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if None not in r.values()]
    t = np.array([int(r["Time::TimeStartup [ns]"]) for r in rows]) / 1e9
    theta_deg = np.array([[float(r[f"IMU::DeltaTheta::{a} [deg]"]) for a in "XYZ"] for r in rows])
    theta = np.radians(theta_deg.astype(np.float32).astype(np.float64))       # float32 on the wire
    q_expected, _ = integrate(t, None, method="deltatheta", delta_theta_rad=theta)

    out = tmp_path / "q.csv"
    proc = cli("integrate", str(vn / "vn310_imu_deltatheta.bin"), "--protocol", "vectornav",
               "--method", "deltatheta", "--bias", "none", "-o", str(out))
    assert "method deltatheta" in proc.stderr
    _, table = load(out)
    assert len(table) == len(rows) == 18
    np.testing.assert_allclose(table[:, 0], t, atol=1e-9)
    np.testing.assert_allclose(table[:, 1:], q_expected, atol=1e-12)

    rate = tmp_path / "rate.csv"
    cli("integrate", str(vn / "vn310_imu_deltatheta.bin"), "--protocol", "vectornav", "--method", "centred4",
        "--bias", "none", "-o", str(rate))
    _, by_rate = load(rate)
    turned = np.degrees(quat.angle_between_rad(quat.IDENTITY, q_expected[-1]))
    apart = np.degrees(quat.angle_between_rad(table[-1, 1:], by_rate[-1, 1:]))
    assert turned > 0.03 and apart < 0.3 * turned         # the same motion, seen by increments and by rates

    proc = cli("integrate", str(vn / "vn100_binary_packets_F00294.bin"), "--protocol", "vectornav",
               "--method", "deltatheta", "-o", str(tmp_path / "no.csv"), check=False)
    assert proc.returncode == 1 and "--method deltatheta needs device increments" in proc.stderr
