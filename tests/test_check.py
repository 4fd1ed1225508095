"""``imurig check`` end to end, as a user runs it: markers (C3D) made from a real BROAD trial with a known lab
frame, sensor mount, marker noise, dropouts and time shift; a BROAD trial against itself; several logs at once;
and the error messages for bad input."""
from __future__ import annotations

import base64
import csv
import json

import numpy as np
import pytest

from _check_helpers import TRIAL07, make_synthetic, rot, write_c3d, write_samples_csv
from conftest import BROAD
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.rig.check import align, metrics
from imurig.rig.estimate.bias import estimate_bias
from imurig.rig.estimate.estimators import ESTIMATORS, estimate

RATE_HZ = read_broad(TRIAL07).rate_hz


@pytest.fixture(scope="module")
def synthetic():
    return make_synthetic(t0_s=25.0, t1_s=75.0)


@pytest.fixture(scope="module")
def unshifted_offset_s(synthetic):
    """What the same norm-matching finds on the unshifted, already-synchronised slice (the gyro's own delay)."""
    s = synthetic
    w_ref = align.lowpass(align.body_rate_from_orientation(s.t_ref_s, s.q_enu_sensor), RATE_HZ)
    w_imu = align.lowpass(s.gyro_rad_s, RATE_HZ)
    return align.estimate_time_offset(s.t_ref_s, np.linalg.norm(w_imu, axis=1), s.t_ref_s,
                                      np.linalg.norm(w_ref, axis=1)).offset_s


@pytest.fixture(scope="module")
def files(synthetic, tmp_path_factory):
    d = tmp_path_factory.mktemp("check")
    write_c3d(d / "markers.c3d", synthetic.t_ref_s, synthetic.positions_m)
    write_samples_csv(d / "imu.csv", synthetic.t_imu_s, synthetic.gyro_rad_s, synthetic.accel_m_s2)
    return d


def test_check_recovers_time_offset_and_mount_from_c3d(cli, files, synthetic, unshifted_offset_s, tmp_path):
    out = tmp_path / "out"
    proc = cli("check", str(files / "imu.csv"), "--reference", str(files / "markers.c3d"), "-o", str(out), "--json")
    m = json.loads(proc.stdout)
    assert m == json.loads((out / "metrics.json").read_text())
    # The recovered offset, less what the method finds on the unshifted trial, is the shift we applied.
    residual_s = m["time_offset_s"] - unshifted_offset_s - synthetic.shift_s
    assert abs(residual_s) < 1.0 / RATE_HZ
    mount_error_deg = np.degrees(quat.angle_between_rad(np.array(m["q_cluster_sensor"]), synthetic.q_cluster_sensor))
    assert mount_error_deg < 0.5
    assert m["misalignment_deg"] == pytest.approx(
        np.degrees(quat.angle_between_rad(quat.IDENTITY, synthetic.q_cluster_sensor)), abs=0.5)
    for key in ("misalignment_deg", "rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg",
                "drift_deg_per_min", "samples_scored", "estimators"):
        assert key in m
    assert list(m["estimators"]) == list(ESTIMATORS)   # with accelerometer columns, every estimator ran
    for name, e in m["estimators"].items():
        assert e["alignment"]["mode"] == ("start" if name == "gyro" else "full")
        assert e["rmse_total_deg"] < 10.0
    assert 0.4 < m["marker_residual_rms_mm"]["median"] < 0.9
    # The gyro estimate scored against the markers scores as it does against BROAD's own reference (the lab
    # frame differs from ENU by a heading only, so heading and inclination are comparable too).
    tr = read_broad(TRIAL07)
    sel = np.flatnonzero((tr.t_s >= 25.0) & (tr.t_s < 75.0))
    k0 = sel[0] + int(np.flatnonzero(np.isfinite(tr.opt_quat[sel]).all(axis=1))[0])
    q = np.full_like(tr.opt_quat, np.nan)
    bias = estimate_bias(tr.t_s[sel], tr.block.gyro_rad_s[sel]).bias_rad_s      # check's default: --bias auto
    np.testing.assert_allclose(m["gyro_bias_rad_s"], bias, atol=1e-12)
    q[k0:] = estimate("gyro", tr.block.rows(k0), q0=tr.opt_quat[k0], bias_rad_s=bias)
    # Both scored over the movement found in the data (a marker capture has no movement mask of its own), and
    # with the gyro's own delay taken out as check does (at 300°/s, 4 ms is over 1°).
    t = tr.t_s[sel]
    w_ref = align.lowpass(align.body_rate_from_orientation(t, tr.opt_quat[sel]), RATE_HZ)
    moving = metrics.movement_mask(t, w_ref)
    q_delayed = align.interpolate_quat(t + unshifted_offset_s, q[sel], t)
    direct = metrics.broad_rmse_deg(q_delayed, tr.opt_quat[sel], moving)
    assert m["rmse_total_deg"] == pytest.approx(direct["total"], abs=0.5)
    assert m["rmse_inclination_deg"] == pytest.approx(direct["inclination"], abs=0.5)
    # The report: plots, a ribbon coloured by error, one self-contained HTML page.
    for name in ("errors.png", "sync.png", "ribbon_error.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 3 and "http" not in page.replace("http-equiv", "")
    png = page.split("data:image/png;base64,")[3].split('"')[0]
    assert base64.b64decode(png) == (out / "ribbon_error.png").read_bytes()
    from PIL import Image

    img = np.asarray(Image.open(out / "ribbon_error.png").convert("RGB")).astype(int)
    assert (np.abs(img - 255).sum(axis=2) > 60).mean() > 0.02     # the ribbon covers part of the picture
    assert "6/6" in proc.stderr                                   # the progress bar ran to the end


def test_check_scores_a_given_estimate_and_fits_the_reference_frame(cli, files, synthetic, unshifted_offset_s,
                                                                   tmp_path):
    # A perfect orientation series in an estimator's own earth frame (heading 40°, slight tilt), timed as the
    # gyro is on the IMU clock (the optical orientation, less the gyro's delay found on the unshifted trial).
    a = rot([2, -1, 40])
    q_est = quat.multiply(quat.conjugate(a), synthetic.q_enu_sensor)
    est = tmp_path / "est.csv"
    np.savetxt(est, np.column_stack([synthetic.t_imu_s - unshifted_offset_s, q_est]), delimiter=",", header="t,qw,qx,qy,qz",
               comments="", fmt="%.17g")
    out = tmp_path / "out"
    proc = cli("check", str(files / "imu.csv"), "-r", str(files / "markers.c3d"), "--markers", "M1,M2,M3,M4",
               "--static", "40,45", "--estimate", str(est), "-o", str(out), "--no-ribbon", "--json")
    m = json.loads(proc.stdout)
    assert list(m["estimators"]) == ["est"]
    assert m["rmse_total_deg"] < 1.0           # only marker noise and alignment residue are left
    q_fit = np.array(m["estimators"]["est"]["alignment"]["q_refomc_refimu"])
    assert np.degrees(quat.angle_between_rad(q_fit, quat.multiply(synthetic.q_omc_enu, a))) < 0.5
    assert not (out / "ribbon_error.png").exists()


def test_check_against_an_orientation_csv(cli, synthetic, tmp_path, files):
    s = synthetic
    q_lab_body = quat.multiply(quat.multiply(s.q_omc_enu, s.q_enu_sensor), quat.conjugate(s.q_cluster_sensor))
    ref = tmp_path / "ref.csv"
    keep = np.isfinite(q_lab_body).all(axis=1)
    np.savetxt(ref, np.column_stack([s.t_ref_s, q_lab_body])[keep][::3], delimiter=",", header="t,qw,qx,qy,qz",
               comments="", fmt="%.17g")      # a reference at a third of the IMU rate
    m = json.loads(cli("check", str(files / "imu.csv"), "-r", str(ref), "-o", str(tmp_path / "o"), "--no-ribbon",
                       "--estimator", "gyro", "--drift", "--json").stdout)
    assert np.degrees(quat.angle_between_rad(np.array(m["q_cluster_sensor"]), s.q_cluster_sensor)) < 0.5
    assert abs(m["clock_drift_ppm"]) < 50          # the two clocks run at the same rate here
    assert m["reference_kind"] == "orientation"


def test_check_broad_trial_against_itself(cli, tmp_path):
    path = BROAD / "02_undisturbed_slow_rotation_B.hdf5"
    m = json.loads(cli("check", str(path), "-o", str(tmp_path), "--no-ribbon", "--estimator", "gyro", "vqf",
                       "--json").stdout)
    assert list(m["estimators"]) == ["gyro", "vqf"]
    # BROAD's reference is ENU with heading from magnetic north, as vqf's 9D output: scored as given.
    assert m["estimators"]["vqf"]["alignment"]["mode"] == "given"
    assert m["estimators"]["vqf"]["rmse_total_deg"] < m["estimators"]["gyro"]["rmse_total_deg"]
    assert m["time_offset_s"] == 0.0 and -5e-3 < m["time_offset_measured_s"] < -3.5e-3
    assert m["q_cluster_sensor"] == [1.0, 0.0, 0.0, 0.0] and m["movement_mask"] == "reference file"
    tr = read_broad(path)
    assert m["samples_scored"] == int((tr.movement & np.isfinite(tr.opt_quat).all(axis=1)).sum())


def test_check_several_logs_into_one_summary(cli, files, synthetic, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    for i, extra in enumerate((0.0, 0.3)):
        write_samples_csv(logs / f"imu{i}.csv", synthetic.t_imu_s - extra, synthetic.gyro_rad_s)
    out = tmp_path / "out"
    proc = cli("check", str(logs), "-r", str(files / "markers.c3d"), "-o", str(out), "--no-ribbon")
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["imu"].split("/")[-1] for r in rows] == ["imu0.csv", "imu1.csv"]
    offsets = [float(r["time_offset_s"]) for r in rows]
    assert offsets[1] - offsets[0] == pytest.approx(0.3, abs=1.0 / RATE_HZ)
    assert (out / "imu0" / "report.html").is_file() and (out / "imu1" / "metrics.json").is_file()
    assert "imu1.csv" in proc.stderr and "summary.csv" in proc.stderr


@pytest.fixture(scope="module")
def bad_files(synthetic, files):
    d = files
    s = synthetic
    few = s.positions_m.copy()
    few[: int(0.7 * len(few)), 2] = np.nan                   # M3 lost for most of the capture
    write_c3d(d / "few.c3d", s.t_ref_s, few)
    n = len(s.t_ref_s)
    still = np.broadcast_to(s.positions_m[1000], (n, 5, 3)).copy()
    still[np.isnan(still)] = 0.1
    write_c3d(d / "still.c3d", s.t_ref_s, still)
    write_samples_csv(d / "still_imu.csv", s.t_imu_s, np.zeros((n, 3)) + 1e-3)
    write_samples_csv(d / "late_imu.csv", s.t_imu_s + 500.0, s.gyro_rad_s)
    short = s.t_imu_s < s.t_imu_s[0] + 3.0
    write_samples_csv(d / "short_imu.csv", s.t_imu_s[short], s.gyro_rad_s[short])
    (d / "notes.txt").write_text("hello\n")
    return d


@pytest.mark.parametrize("imu, ref, extra, message", [
    ("imu.csv", "markers.c3d", ("--markers", "M1,HEEL,M2"), "no marker(s) HEEL; the file has M1, M2, M3, M4, M5"),
    ("imu.csv", "few.c3d", ("--markers", "M1,M2,M3"), "too few visible markers"),
    ("imu.csv", "markers.c3d", ("--markers", "M1,M2"), "at least 3 markers"),
    ("still_imu.csv", "still.c3d", (), "no motion to align on"),
    ("short_imu.csv", "markers.c3d", (), "too short to overlap"),
    ("imu.csv", "notes.txt", (), "not a reference file"),
    ("imu.csv", "imu.csv", (), "not a reference file"),
    ("notes.txt", "markers.c3d", (), "not an IMU file"),
    ("imu.csv", "nope.c3d", (), "no such reference file"),
    ("imu.csv", "markers.c3d", ("--static", "500,510"), "holds no marker frame"),
])
def test_check_bad_input_is_one_clear_line(cli, bad_files, tmp_path, imu, ref, extra, message):
    proc = cli("check", str(bad_files / imu), "-r", str(bad_files / ref), *extra, "-o", str(tmp_path),
               "--no-ribbon", check=False)
    assert proc.returncode == 1, proc.stderr
    assert message in proc.stderr and "Traceback" not in proc.stderr


def test_check_finds_a_clock_500_s_late_with_no_hint(cli, bad_files, synthetic, unshifted_offset_s, tmp_path):
    """An IMU clock 500 s behind the markers' (the clocks differ by far more than the fine search's ±2 s)."""
    proc = cli("check", str(bad_files / "late_imu.csv"), "-r", str(bad_files / "markers.c3d"), "-o", str(tmp_path),
               "--no-ribbon", "--estimator", "gyro", "--json")
    m = json.loads(proc.stdout)
    assert abs(m["time_offset_s"] - (unshifted_offset_s + synthetic.shift_s - 500.0)) < 1.0 / RATE_HZ
    assert m["rmse_total_deg"] < 10.0


def test_check_a_recording_against_its_broad_trial(cli, tmp_path):
    """The bundled Xsens recording of trial 07 runs on the device clock, which starts 100 s in: the clock search
    covers the whole overlap of the two recordings, so no --time-offset is needed (and one given still works)."""
    from conftest import BUNDLED_LOG

    args = ("check", str(BUNDLED_LOG), "-r", str(TRIAL07), "-o", str(tmp_path), "--no-ribbon", "--estimator", "gyro")
    m = json.loads(cli(*args, "--json").stdout)
    hinted = json.loads(cli(*args, "--time-offset", "-100", "--json", "--overwrite").stdout)
    assert abs(hinted["time_offset_s"] - m["time_offset_s"]) < 1e-9
    tr = read_broad(TRIAL07)
    t = tr.t_s
    w_ref = align.lowpass(align.body_rate_from_orientation(t, tr.opt_quat), RATE_HZ)
    w_imu = align.lowpass(tr.block.gyro_rad_s, RATE_HZ)
    own = align.estimate_time_offset(t, np.linalg.norm(w_imu, axis=1), t, np.linalg.norm(w_ref, axis=1)).offset_s
    assert abs(m["time_offset_s"] - (-100.0 + own)) < 1.0 / RATE_HZ
    assert m["mount_given"] and m["samples_scored"] > 30000
