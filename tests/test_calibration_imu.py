"""Accelerometer and gyroscope calibration (rig/calibration: static_poses, accelerometer, gyroscope) and
``imurig calibrate --accel / --gyro``, against BROAD's real IMU data with a secret distortion applied.

Every rest phase of the BROAD trials faces one way (+z up, within 2.5°: the sensor rests on its carriage between
motions), so they alone cannot calibrate an accelerometer: the command says so, naming the missing faces. The
known-truth cases take BROAD's real rest samples (trial 02, its accelerometer and gyro noise, drift included) and
carry them into known orientations: the sensor is turned, at a constant rate about one axis, from pose to pose
(the gyro then reads that rate plus the real rest noise); the accelerometer reads the real rest specific force in
the turned frame. A secret bias and scale/misalignment is then applied to both sensors, and recovered.
"""
from __future__ import annotations

import json
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from conftest import BROAD, run_cli
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.drivers.sample import SampleBlock
from imurig.rig.calibration.accelerometer import fit_accelerometer
from imurig.rig.calibration.gyroscope import fit_gyroscope
from imurig.rig.calibration.static_poses import FACES, find_rest_phases, group_poses, six_positions, static_poses
from imurig.rig.model import load_rig

TRIAL = BROAD / "02_undisturbed_slow_rotation_B.hdf5"
FAST = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
# the secrets: accelerometer a_raw = M^-1 a + b, gyro w_raw = G^-1 w + b
ACC_BIAS = np.array([0.21, -0.34, 0.12])
ACC_FULL = np.array([[1.012, 0.004, -0.003], [0.0, 0.991, 0.006], [0.002, -0.005, 1.007]])
ACC_SYM = (ACC_FULL + ACC_FULL.T) / 2
GYRO_BIAS = np.array([0.01, -0.02, 0.015])
GYRO_G = np.array([[1.015, 0.006, -0.004], [-0.003, 0.988, 0.005], [0.007, 0.002, 1.009]])
CORNERS = [np.array([x, y, z]) / np.sqrt(3) for x in (1, -1) for y in (1, -1) for z in (1, -1)]
SIX = list(FACES.values())


@pytest.fixture(scope="module")
def trial():
    return read_broad(TRIAL)


def _towards(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The quaternion of the shortest rotation carrying unit ``u`` onto unit ``v``."""
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(u @ v)
    if s < 1e-9:
        if c > 0:
            return quat.IDENTITY.copy()
        axis = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        return quat.from_axis_angle(axis / np.linalg.norm(axis), np.pi)
    return quat.from_axis_angle(axis / s, np.arctan2(s, c))


def turned_recording(trial, ups, rest_s: float = 3.0, move_s: float = 1.5) -> tuple[SampleBlock, float]:
    """BROAD's real rest samples carried through poses whose up directions (sensor frame) are ``ups``; see the
    module docstring. Returns the block (calibrated: the truth) and the magnitude of its specific force, m/s²."""
    b, fs = trial.block, trial.rate_hz
    phases = find_rest_phases(b)
    rows = np.concatenate([np.arange(p.start, p.stop) for p in phases])
    acc_real, gyr_noise = b.accel_m_s2[rows], b.gyro_rad_s[rows] - b.gyro_rad_s[rows].mean(axis=0)
    up_real = acc_real.mean(axis=0) / np.linalg.norm(acc_real.mean(axis=0))
    world = quat.rotate(_towards(up_real, np.array([0.0, 0.0, 1.0])), acc_real)   # the real rest, in the world
    q_ws = [_towards(np.asarray(u, float) / np.linalg.norm(u), np.array([0.0, 0.0, 1.0])) for u in ups]
    nr, nm = int(rest_s * fs), int(move_s * fs)
    acc, gyr, k0 = [], [], 0
    for k, q in enumerate(q_ws):
        take = np.arange(k0, k0 + nr) % len(rows)
        acc.append(quat.rotate(quat.conjugate(q), world[take]))
        gyr.append(gyr_noise[take])
        k0 += nr
        if k + 1 == len(q_ws):
            break
        phi = quat.as_rotvec(quat.multiply(quat.conjugate(q), q_ws[k + 1]))       # body-frame turn
        frac = (np.arange(nm) + 1) / nm
        q_t = quat.multiply(q, quat.from_rotvec(frac[:, None] * phi))
        take = np.arange(k0, k0 + nm) % len(rows)
        acc.append(quat.rotate(quat.conjugate(q_t), world[take]))
        gyr.append(gyr_noise[take] + phi / move_s)
        k0 += nm
    acc, gyr = np.concatenate(acc), np.concatenate(gyr)
    block = SampleBlock(t_s=np.arange(len(acc)) / fs, gyro_rad_s=gyr, accel_m_s2=acc, sensor_id="imu0")
    return block, float(np.linalg.norm(world.mean(axis=0)))


def distort(block: SampleBlock, acc_matrix=ACC_SYM, gyro_matrix=GYRO_G) -> SampleBlock:
    """The secret applied: what an uncalibrated sensor would have read."""
    return replace(block, accel_m_s2=block.accel_m_s2 @ np.linalg.inv(acc_matrix).T + ACC_BIAS,
                   gyro_rad_s=block.gyro_rad_s @ np.linalg.inv(gyro_matrix).T + GYRO_BIAS)


def write_csv(path, block: SampleBlock, accel: bool = True) -> None:
    cols = [block.t_s[:, None], block.gyro_rad_s] + ([block.accel_m_s2] if accel else [])
    header = "t,gx,gy,gz" + (",ax,ay,az" if accel else "")
    np.savetxt(path, np.hstack(cols), delimiter=",", header=header, comments="", fmt="%.9g")


def test_broad_rest_phases_all_face_up_so_accel_calibration_names_the_missing_faces(tmp_path):
    """The real trial as it is: rest phases found (two, ~40 s and ~33 s), one pose, and --accel refuses in one
    line naming the five missing faces; nothing is written."""
    block = read_broad(TRIAL).block
    phases = find_rest_phases(block)
    assert [round(p.t_start_s) for p in phases] == [0, 153] and all(p.samples > 9000 for p in phases)
    poses = group_poses(phases)
    assert len(poses) == 1 and poses[0].face == "+z" and poses[0].face_angle_deg < 2.5
    out = tmp_path / "rig.toml"
    proc = run_cli("calibrate", "--accel", str(TRIAL), "-o", str(out), check=False)
    assert proc.returncode == 1 and not out.exists()
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "too few distinct static poses: 1" in err[0]
    assert "missing +x up, -x up, +y up, -y up, -z up" in err[0]


def test_accel_gravity_norm_recovers_the_secret_from_14_poses(trial):
    """Done-when: bias within 0.01 m/s², scale within 0.1 % (measured: 0.003 m/s², 0.03 %), misalignment too."""
    truth, g = turned_recording(trial, SIX + CORNERS)
    poses = static_poses(distort(truth))
    assert len(poses) == 14
    fit = fit_accelerometer(poses, g)
    assert fit.method == "gravity-norm symmetric"
    assert np.abs(fit.bias_m_s2 - ACC_BIAS).max() < 0.01
    assert np.abs(fit.scale / np.diag(ACC_SYM) - 1).max() < 1e-3
    assert np.abs(fit.matrix - ACC_SYM).max() < 1e-3
    assert fit.residual_rms_m_s2 < 0.01 and not fit.warnings
    # the standard error the fit reports covers the error it makes (5 poses of redundancy)
    assert (np.abs(fit.bias_m_s2 - ACC_BIAS) < 3 * fit.bias_std_m_s2).all() and fit.bias_std_m_s2.max() < 0.005
    # the calibration applied gives the truth's readings back (to the noise averaged away)
    corrected = fit.calibration().apply_block(distort(truth)).accel_m_s2
    assert np.abs(corrected - truth.accel_m_s2).mean() < 0.01


def test_accel_six_position_recovers_a_full_matrix_and_agrees_with_imucal(trial):
    """The 6-position procedure (each axis up and down): the full M (misalignment not symmetric) and b, within
    the same bounds; imucal's Ferraris calibration on the same six poses agrees (its accelerometer part)."""
    truth, g = turned_recording(trial, SIX)
    poses = static_poses(distort(truth, acc_matrix=ACC_FULL))
    faces = six_positions(poses)
    assert sorted(faces) == sorted(FACES)
    fit = fit_accelerometer(poses, g, method="six-position")
    assert np.abs(fit.bias_m_s2 - ACC_BIAS).max() < 0.01
    assert np.abs(fit.scale / np.diag(ACC_FULL) - 1).max() < 1e-3
    assert np.abs(fit.matrix - ACC_FULL).max() < 2e-3
    imucal = pytest.importorskip("imucal", reason="imucal (extra 'peers') is the Ferraris peer")
    distorted = distort(truth, acc_matrix=ACC_FULL)

    def rows(p):
        return np.hstack([distorted.accel_m_s2, distorted.gyro_rad_s])[p.phases[0].start:p.phases[0].stop]
    regions = {f"acc_{f[1]}_{'p' if f[0] == '+' else 'a'}": rows(faces[f])[:, :3] for f in faces}
    regions |= {f"gyr_{f[1]}_{'p' if f[0] == '+' else 'a'}": rows(faces[f])[:, 3:] for f in faces}
    # imucal needs a 360° turn about each axis for the gyro part, which these data lack: any rows stand in (the
    # accelerometer part, compared here, does not use them)
    regions |= {f"{s}_{a}_rot": rows(faces["+z"])[:, :3] for s in ("acc", "gyr") for a in "xyz"}
    info = imucal.FerrarisCalibration(grav=g).compute(imucal.FerrarisSignalRegions(**regions), trial.rate_hz,
                                                      "m/s^2", "rad/s")
    m_imucal = np.linalg.inv(info.K_a @ info.R_a)
    assert np.abs(m_imucal - fit.matrix).max() < 1e-3
    assert np.abs(info.b_a - fit.bias_m_s2).max() < 0.01
    assert np.abs(info.b_a - ACC_BIAS).max() < 0.01


def test_six_positions_needs_every_face_and_six_poses_fit_bias_and_scale(trial):
    truth, g = turned_recording(trial, SIX[:4] + CORNERS[:3])       # no +z, -z face
    poses = static_poses(distort(truth))
    with pytest.raises(Exception, match=r"missing \+z up, -z up"):
        six_positions(poses)
    with pytest.raises(Exception, match=r"too few distinct static poses: 7 .*missing \+z up, -z up"):
        fit_accelerometer(poses, g)
    truth, g = turned_recording(trial, SIX)                         # six faces: bias and per-axis scale
    diag = np.diag(np.diag(ACC_SYM))
    fit = fit_accelerometer(static_poses(distort(truth, acc_matrix=diag)), g)
    assert fit.method == "gravity-norm diagonal" and np.isnan(fit.bias_std_m_s2).all()   # no redundant pose
    assert np.abs(fit.bias_m_s2 - ACC_BIAS).max() < 0.01 and np.abs(fit.scale / np.diag(diag) - 1).max() < 1e-3


def test_gyro_scale_from_the_moves_between_poses(trial):
    """Bias from the rest phases; G from the (calibrated) accelerometer up directions before and after each turn."""
    truth, g = turned_recording(trial, SIX + CORNERS)
    distorted = distort(truth)
    phases = find_rest_phases(distorted)
    accel = fit_accelerometer(group_poses(phases), g).calibration()
    fit = fit_gyroscope(distorted, phases, poses_scale=True, accel=accel)
    assert np.abs(fit.bias_rad_s - GYRO_BIAS).max() < 2e-4
    assert np.abs(fit.matrix - GYRO_G).max() < 3e-3
    assert np.degrees(fit.residual_rms_rad) < 0.2


def test_gyro_scale_from_broad_reference_and_refused_from_poses_facing_one_way(trial):
    """Known rotations from BROAD's optical reference (2 s intervals) recover the secret G on the real slow-rotation
    trial to the sensor's own calibration (measured: scale within 0.34 %, misalignment within 0.7 %); the real
    rest phases, all +z up, turn only about the vertical between them, so G from the poses is refused."""
    d = distort(trial.block)
    fit = fit_gyroscope(d, find_rest_phases(d), q_reference=trial.opt_quat)
    assert fit.intervals > 80
    assert np.abs(np.diag(fit.matrix) / np.diag(GYRO_G) - 1).max() < 5e-3
    assert np.abs(fit.matrix - GYRO_G).max() < 1e-2
    # the real bias is in the data: the recovered one is the secret's plus the sensor's own (a few mrad/s)
    assert np.abs(fit.bias_rad_s - GYRO_BIAS).max() < 5e-3 and fit.drift_rad_s < 2e-4
    with pytest.raises(Exception, match="do not determine the gyroscope's scale"):
        fit_gyroscope(d, find_rest_phases(d), poses_scale=True)


def test_cli_accel_gyro_writes_the_sensor_table_merged_into_the_rig(trial, tmp_path):
    truth, g = turned_recording(trial, SIX + CORNERS)
    rec = tmp_path / "poses.csv"
    write_csv(rec, distort(truth))
    rig_in = tmp_path / "in.toml"
    rig_in.write_text('[[body]]\nname = "arm"\nsensor = "imu0"\n\n[sensor.imu0]\nmag_unit = "uT"\n'
                      'mag_hard_iron = [1.0, 2.0, 3.0]\n')
    out = tmp_path / "out.toml"
    proc = run_cli("calibrate", "--accel", "--gyro", "--gyro-scale", "poses", "--gravity", f"{g:.6f}",
                   "--rig", str(rig_in), f"imu0={rec}", "-o", str(out), "--json")
    assert "14 distinct pose(s)" in proc.stderr and "wrote" in proc.stderr
    report = json.loads(proc.stdout)["imu0"]
    assert report["accel"]["method"] == "gravity-norm symmetric" and len(report["accel"]["poses"]) == 14
    assert report["gyro"]["method"] == "moves between poses" and report["gyro"]["intervals"] == 13
    table = tomllib.loads(out.read_text())["sensor"]["imu0"]
    assert table["mag_hard_iron"] == [1.0, 2.0, 3.0]                 # what the rig had is kept
    assert np.abs(np.array(table["accel_bias_m_s2"]) - ACC_BIAS).max() < 0.01
    assert np.abs(np.array(table["accel_matrix"]) - ACC_SYM).max() < 1e-3
    assert np.abs(np.array(table["gyro_matrix"]) - GYRO_G).max() < 3e-3
    cal = load_rig(out).calibrations["imu0"]
    assert cal.parts == ("mag", "accel", "gyro")


def test_cli_bad_input_one_line_nothing_written(trial, tmp_path):
    """A moving "static" recording, a sensor without an accelerometer, too few poses: one line each, no file."""
    fast = read_broad(FAST)
    moving = np.flatnonzero(fast.movement)[:20000]
    moving = moving[fast.movement[moving]]
    b = fast.block
    only_motion = SampleBlock(t_s=np.arange(len(moving)) / fast.rate_hz, gyro_rad_s=b.gyro_rad_s[moving],
                              accel_m_s2=b.accel_m_s2[moving])
    assert not find_rest_phases(only_motion)
    rec = tmp_path / "moving.csv"
    write_csv(rec, only_motion)
    truth, _ = turned_recording(trial, SIX + CORNERS)
    gyro_only = tmp_path / "gyro_only.csv"
    write_csv(gyro_only, distort(truth), accel=False)
    out = tmp_path / "rig.toml"
    cases = [(["--accel", str(rec)], "moves throughout"),
             (["--gyro", str(rec)], "moves throughout"),
             (["--accel", str(gyro_only)], "no accelerometer in its samples; --accel needs one"),
             (["--gyro", "--gyro-scale", "poses", str(gyro_only)], "--gyro-scale poses needs one"),
             (["--accel", str(TRIAL)], "missing +x up, -x up, +y up, -y up, -z up"),
             (["--gyro", "--gravity", "9.81", str(TRIAL)], "give --accel too"),
             (["--accel", "--gravity", "1", str(TRIAL)], "--gravity 1: the local gravity"),
             (["--gyro", "--no-hinges", str(TRIAL)], "--no-hinges: for the mounts")]
    for args, message in cases:
        proc = run_cli("calibrate", *args, "-o", str(out), check=False)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 1 and len(lines) == 1 and message in lines[0], (args, proc.stderr)
        assert not out.exists()
    # the gyro bias alone needs no accelerometer
    run_cli("calibrate", "--gyro", str(gyro_only), "-o", str(out))
    assert np.abs(load_rig(out).calibrations[next(iter(load_rig(out).calibrations))].gyro_bias_rad_s
                  - GYRO_BIAS).max() < 2e-4
