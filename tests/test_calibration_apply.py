"""Sensor calibration applied everywhere (``rig/applied_calibration.py``, ``rig/stream.py``, the check, integrate, export,
convert): a known distortion put on a real BROAD trial's raw samples (gyro scale and misalignment with a bias,
accelerometer bias and matrix, magnetometer hard and soft iron), its inverse written as a ``[sensor.ID]`` table of
a rig file, and every path given that table gives the undistorted trial's result, without it the distorted one."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from conftest import BROAD
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.errors import InputError
from imurig.rig.estimate.bias import BiasSpec
from imurig.rig.estimate.estimators import ESTIMATORS
from imurig.rig.estimate.sensor_calibration import SensorCalibration
from imurig.rig.model import dump_rig, rig_from_text

TRIAL = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
#: samples of the trial kept (at 285.7 Hz: 35 s of its fast rotations, with the rest at its start)
N = 10_000

# The distortion (raw = D · true + offset), the kind a real sensor has: a few % scale, a degree or so of
# misalignment, offsets well beyond any real bias so that an uncorrected run is far off.
GYRO_D = np.array([[1.03, 0.01, -0.015], [-0.008, 0.97, 0.012], [0.02, -0.01, 1.02]])
GYRO_B = np.array([0.02, -0.015, 0.01])                      # rad/s
ACCEL_D = np.array([[1.02, 0.005, 0.0], [0.0, 0.985, -0.01], [0.012, 0.0, 1.01]])
ACCEL_B = np.array([0.3, -0.2, 0.25])                         # m/s²
MAG_D = np.array([[1.2, 0.1, 0.05], [0.1, 0.85, -0.08], [0.05, -0.08, 1.05]])   # soft iron
MAG_H = np.array([25.0, -40.0, 15.0])                         # hard iron, µT

ONE_SENSOR_RIG = 'name = "one"\n\n[[body]]\nname = "segment"\nsensor = "imu"\n'


def inverse_calibration() -> SensorCalibration:
    """The calibration that undoes the distortion: x = D⁻¹ (raw − offset), the models' ``M (raw − b)``."""
    return SensorCalibration(mag_unit="uT", mag_hard_iron=MAG_H, mag_soft_iron=np.linalg.inv(MAG_D),
                             accel_bias_m_s2=ACCEL_B, accel_matrix=np.linalg.inv(ACCEL_D),
                             gyro_bias_rad_s=GYRO_B, gyro_matrix=np.linalg.inv(GYRO_D))


def write_trial(path, distort: bool) -> None:
    """The first :data:`N` samples of the BROAD trial as a BROAD file, distorted or not."""
    import h5py

    shutil.copy(TRIAL, path)
    with h5py.File(path, "r+") as f:
        for key in list(f):
            data = np.asarray(f[key])[:N]
            if distort and key in ("imu_gyr", "imu_acc", "imu_mag"):
                d, b = {"imu_gyr": (GYRO_D, GYRO_B), "imu_acc": (ACCEL_D, ACCEL_B), "imu_mag": (MAG_D, MAG_H)}[key]
                data = data @ d.T + b
            del f[key]
            f[key] = data


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    """(undistorted trial, distorted trial, rig file with the inverse as [sensor.imu], the same for sensor
    ``trialname`` (a check's one sensor is named after its file), folder)."""
    d = tmp_path_factory.mktemp("calibration_apply")
    clean, bent = d / "clean.hdf5", d / "bent.hdf5"
    write_trial(clean, False)
    write_trial(bent, True)
    rig = rig_from_text(ONE_SENSOR_RIG)
    rig_file = d / "cal.toml"
    from dataclasses import replace

    rig_file.write_text(dump_rig(replace(rig, calibrations={"imu": inverse_calibration()})))
    return clean, bent, rig_file, d


def _q(csv) -> np.ndarray:
    return np.loadtxt(csv, delimiter=",", skiprows=1)[:, 1:5]


def _rmse(stderr: str) -> float:
    line = next(ln for ln in stderr.splitlines() if "BROAD RMSE" in ln)
    return float(line.split("total ")[1].split("°")[0])


@pytest.mark.parametrize("estimator", ["vqf", "gyro"])
def test_integrate_with_the_table_gives_the_undistorted_trial(cli, trials, estimator):
    """``integrate --calibration RIG.toml`` on the distorted trial writes the undistorted trial's orientations
    (float tolerance: the pipeline is deterministic) and says what ran; without it, the distorted result, far off
    the reference."""
    if estimator not in ESTIMATORS:
        pytest.skip(f"{estimator} is not installed")
    clean, bent, rig_file, d = trials
    extra = ["--q0", "ref", "--bias", "auto"] if estimator == "gyro" else []
    out = {k: d / f"{estimator}_{k}.csv" for k in ("clean", "bent", "fixed", "rig")}
    runs = {"clean": cli("integrate", str(clean), "--estimator", estimator, *extra, "-o", str(out["clean"])),
            "bent": cli("integrate", str(bent), "--estimator", estimator, *extra, "-o", str(out["bent"])),
            "fixed": cli("integrate", str(bent), "--estimator", estimator, *extra, "--calibration", str(rig_file),
                         "-o", str(out["fixed"])),
            "rig": cli("integrate", str(bent), "--estimator", estimator, *extra, "--rig", str(rig_file),
                       "-o", str(out["rig"]))}
    q = {k: _q(v) for k, v in out.items()}
    ok = np.isfinite(q["clean"][:, 0])
    assert ok.sum() > N // 2
    np.testing.assert_allclose(quat.canonical(q["fixed"][ok]), quat.canonical(q["clean"][ok]), atol=1e-7)
    np.testing.assert_allclose(quat.canonical(q["rig"][ok]), quat.canonical(q["clean"][ok]), atol=1e-7)
    assert _rmse(runs["fixed"].stderr) == _rmse(runs["clean"].stderr)
    assert _rmse(runs["bent"].stderr) > _rmse(runs["clean"].stderr) + 2.0
    assert "calibrated mag, accel, gyro (imu of " in runs["fixed"].stderr
    assert "; uncalibrated" in runs["bent"].stderr
    off = cli("integrate", str(bent), "--estimator", estimator, *extra, "--rig", str(rig_file), "--no-calibration",
              "-o", str(d / "off.csv"), "--overwrite")
    assert _rmse(off.stderr) == _rmse(runs["bent"].stderr) and "uncalibrated" in off.stderr


def _estimator_rmse(m: dict) -> dict:
    return {n: [e[k] for k in ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg")]
            for n, e in m["estimators"].items()}


def test_check_scores_the_trial_before_and_after_calibration_side_by_side(cli, trials):
    """``check`` of the distorted trial with ``--calibration``: its scores are the undistorted trial's (float
    tolerance), the uncalibrated ones beside them the distorted trial's; metrics.json, report.html and stderr hold
    the table side by side, and the line saying what ran."""
    from conftest import _run_in_process         # (check runs as a subprocess in run_cli: 4 s of imports)
    from imurig.rig.check.sensor_check import CheckParams, check_one

    clean, bent, rig_file, d = trials
    names = ("gyro", *(("vqf",) if "vqf" in ESTIMATORS else ()))
    proc = _run_in_process(["check", str(bent), "--estimator", *names, "--no-ribbon", "-o", str(d / "check"),
                            "--calibration", str(rig_file)])
    assert proc.returncode == 0, proc.stderr
    fixed_m = json.loads((d / "check" / "metrics.json").read_text())
    clean_m = check_one(clean, clean, CheckParams(estimators=names)).metrics
    bent_m = check_one(bent, bent, CheckParams(estimators=names)).metrics
    for n in names:
        np.testing.assert_allclose(_estimator_rmse(fixed_m)[n], _estimator_rmse(clean_m)[n], rtol=1e-6)
        assert _estimator_rmse(bent_m)[n][0] > _estimator_rmse(clean_m)[n][0] + 1.0, n
    rows = {r["estimator"]: r for r in fixed_m["calibration"]["before_after"]}
    assert set(rows) == set(names)
    for n in names:
        assert rows[n]["sensor"] == "bent" and rows[n]["calibration"] == "calibrated mag, accel, gyro"
        for i, k in enumerate(("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg")):
            assert rows[n][k][0] == pytest.approx(_estimator_rmse(bent_m)[n][i], rel=1e-9)     # uncalibrated
            assert rows[n][k][1] == pytest.approx(_estimator_rmse(clean_m)[n][i], rel=1e-6)    # calibrated
    assert fixed_m["calibration"]["applied"] == {"bent": "calibrated mag, accel, gyro"}
    assert "before_after" not in bent_m["calibration"] and bent_m["calibration"]["applied"] == {"bent": "uncalibrated"}
    html = (d / "check" / "report.html").read_text()
    assert "Sensor calibration" in html and "total calibrated" in html
    assert f"<td>{rows['gyro']['rmse_total_deg'][0]:.4g}</td><td>{rows['gyro']['rmse_total_deg'][1]:.4g}</td>" in html
    assert "RMSE uncalibrated (raw) vs calibrated (cal)" in proc.stderr
    assert f"sensor calibration: calibrated mag, accel, gyro (imu of {rig_file})" in proc.stderr
    both = _run_in_process(["check", str(bent), "-o", str(d / "no"), "--calibration", str(rig_file),
                            "--no-calibration"])
    assert both.returncode == 1 and "give --calibration or --no-calibration, not both" in both.stderr


def test_rig_check_applies_the_rig_files_tables_and_compares(trials):
    """A rig check (one body, a reference CSV from the trial's optical orientations) with the rig file's
    [sensor.imu] table scores the distorted IMU as the undistorted one; its before/after rows are the rig check
    without the table (the distorted scores) and with it, per body."""
    from imurig.rig.applied_calibration import uncalibrated_rig
    from imurig.rig.check.rig_check import check_rig
    from imurig.rig.check.sensor_check import CheckParams

    clean, bent, rig_file, d = trials
    trial = read_broad(clean)
    ref = d / "ref.csv"
    np.savetxt(ref, np.column_stack([trial.t_s, trial.opt_quat]), delimiter=",", fmt="%.17g",
               header="t,segment_qw,segment_qx,segment_qy,segment_qz", comments="")
    rig = rig_from_text(rig_file.read_text().replace('sensor = "imu"', 'sensor = "imu"\nreference = "segment"'))
    params = CheckParams(estimators=("gyro",))
    fixed = check_rig(rig, [f"imu={bent}"], ref, params).metrics
    raw = check_rig(uncalibrated_rig(rig), [f"imu={bent}"], ref, params).metrics
    truth = check_rig(uncalibrated_rig(rig), [f"imu={clean}"], ref, params).metrics
    off = check_rig(rig, [f"imu={bent}"], ref, CheckParams(estimators=("gyro",), rig_calibration=False)).metrics
    assert fixed["bodies"]["segment"]["rmse_total_deg"] == pytest.approx(truth["bodies"]["segment"]["rmse_total_deg"],
                                                                         rel=1e-6)
    assert raw["bodies"]["segment"]["rmse_total_deg"] > truth["bodies"]["segment"]["rmse_total_deg"] + 1.0
    assert off["bodies"]["segment"]["rmse_total_deg"] == raw["bodies"]["segment"]["rmse_total_deg"]
    (row,) = fixed["calibration"]["before_after"]
    assert (row["body"], row["sensor"], row["estimator"]) == ("segment", "imu", "gyro")
    assert row["rmse_total_deg"] == [pytest.approx(raw["bodies"]["segment"]["rmse_total_deg"], rel=1e-9),
                                     pytest.approx(truth["bodies"]["segment"]["rmse_total_deg"], rel=1e-6)]
    assert row["rmse_heading_deg"][1] == pytest.approx(truth["bodies"]["segment"]["rmse_heading_deg"], rel=1e-6)
    assert "before_after" not in raw["calibration"] and off["calibration"]["applied"] == {"imu": "uncalibrated"}
    from imurig.cli.report import write_rig_html

    write_rig_html(d / "rig.html", fixed, [], "rig")          # the rig check's report shows the table too
    html = (d / "rig.html").read_text()
    assert "<h2>Sensor calibration</h2><p>imu: calibrated mag, accel, gyro" in html
    assert f"<td>segment</td><td>imu</td><td>gyro</td><td>{row['rmse_total_deg'][0]:.4g}</td>" in html


class _Reads:
    """A live source stand-in: the samples of a block, a read of a few to a few hundred samples per drain."""

    status = None

    def __init__(self, block, seed: int = 0) -> None:
        from imurig.drivers.sample import Sample

        rng = np.random.default_rng(seed)
        self.samples = [Sample("imu", float(t), gyro_rad_s=tuple(g), accel_m_s2=tuple(a), mag=tuple(m),
                               mag_unit=block.mag_unit)
                        for t, g, a, m in zip(block.t_s, block.gyro_rad_s, block.accel_m_s2, block.mag)]
        self.edges = np.unique(np.r_[0, 1, 5, np.sort(rng.integers(6, len(self.samples), 60)), len(self.samples)])
        self.k = 0

    def drain(self):
        if self.k + 1 >= len(self.edges):
            return []
        a, b = self.edges[self.k], self.edges[self.k + 1]
        self.k += 1
        return self.samples[a:b]


def _run_stream(stream, steps: int = 80):
    frames = [stream.step() for _ in range(steps)]
    return np.vstack([f.q_ref_sensor["imu"] for f in frames if len(f)]), frames


@pytest.fixture(scope="module")
def blocks(trials):
    clean, bent, rig_file, _ = trials
    n = 4000          # the stream's tests: 14 s, reads of any size
    return (read_broad(clean).block.rows(slice(0, n)), read_broad(bent).block.rows(slice(0, n)),
            rig_from_text(rig_file.read_text()))


@pytest.mark.parametrize("estimator", ["vqf", "gyro"])
def test_the_live_stream_with_the_rig_table_poses_the_undistorted_samples(blocks, estimator):
    """The rig stream (what live runs), fed the distorted samples read by read, with the rig file's table: the
    undistorted trial's orientations (float tolerance) and the batch pipeline's on the same input (live ≡ batch);
    without the table, the distorted ones. Its status, and the HUD, name the calibration."""
    from imurig.rig.applied_calibration import uncalibrated_rig
    from imurig.rig.stream import RigStream, SensorSetup, StreamParams, pose_batch

    if estimator not in ESTIMATORS:
        pytest.skip(f"{estimator} is not installed")
    clean, bent, rig = blocks
    params = StreamParams(estimator=estimator, method="causal4" if estimator == "gyro" else None)
    setup = {"imu": SensorSetup(rate_hz=285.7142857142857)}
    fixed, frames = _run_stream(RigStream(rig, {"imu": _Reads(bent)}, params, setup))
    truth, _ = _run_stream(RigStream(uncalibrated_rig(rig), {"imu": _Reads(clean, seed=3)}, params, setup))
    raw, raw_frames = _run_stream(RigStream(uncalibrated_rig(rig), {"imu": _Reads(bent)}, params, setup))
    batch = pose_batch(rig, {"imu": bent}, params, setup).q_ref_sensor["imu"]
    assert len(fixed) == len(truth) == len(batch) == len(bent)
    np.testing.assert_allclose(quat.canonical(fixed), quat.canonical(truth), atol=1e-8)
    np.testing.assert_allclose(quat.canonical(fixed), quat.canonical(batch), atol=1e-9)
    assert np.degrees(quat.angle_between_rad(raw, truth)).max() > 1.0
    assert frames[-1].status[0].calibration == "calibrated mag, accel, gyro"
    assert raw_frames[-1].status[0].calibration == "uncalibrated"


def test_the_hud_names_each_sensors_calibration(blocks):
    """The HUD's line per sensor says what corrects it (describe()) once a sensor is calibrated; a rig without
    tables shows what it always did."""
    from imurig.rig.applied_calibration import uncalibrated_rig
    from imurig.rig.stream import RigStream, StreamParams
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView, ViewOptions

    _, bent, rig = blocks
    plotter = new_plotter(True, (320, 240))
    try:
        stream = RigStream(rig, {"imu": _Reads(bent)}, StreamParams(bias=BiasSpec("none")))
        view = RibbonView(plotter, rig, ViewOptions(lean=True), frames=stream.step)
        for _ in range(5):
            view.step()
        calibrated = view.hud_text()
        raw = RigStream(uncalibrated_rig(rig), {"imu": _Reads(bent)}, StreamParams(bias=BiasSpec("none")))
        for _ in range(5):
            raw.step()
        view.status = raw.statuses()          # what the view shows of a stream of a rig without tables
        uncalibrated = view.hud_text()
    finally:
        plotter.close()
    assert "\n  calibrated mag, accel, gyro\n" in calibrated, calibrated
    assert "calibrated" not in uncalibrated, uncalibrated


def test_the_standard_channels_carry_the_corrected_samples(blocks):
    """convert's batch and live's recorder write the samples the estimator took: the Imu messages of the distorted
    samples with the rig table hold the undistorted gyro and accelerometer."""
    from _ros2_helpers import decode
    from imurig.rig.channels.writer import MessageList, RigChannels, StreamRecorder, write_batch
    from imurig.rig.stream import SensorSetup, StreamParams

    clean, bent, rig = blocks
    params = StreamParams(bias=BiasSpec("none"))
    got = {}
    for key in ("batch", "live"):
        sink = MessageList()
        channels = RigChannels(rig, [sink])
        if key == "batch":
            write_batch(channels, {"imu": bent}, params, {"imu": lambda t: t}, 0)
        else:
            rec = StreamRecorder(rig, {"imu": _Reads(bent)}, params, channels, 0,
                                 {"imu": SensorSetup(rate_hz=285.7142857142857)}, {"imu": lambda t: t})
            for _ in range(80):
                rec.step()
            rec.close()
        imu = [decode(schema, data) for _, topic, data, _, schema in sink.messages if topic == "/imu/imu"]
        got[key] = (np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in imu]),
                    np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                              for m in imu]))
    for key, (gyro, accel) in got.items():
        assert len(gyro) == len(clean), key
        np.testing.assert_allclose(gyro, clean.gyro_rad_s, atol=1e-12, err_msg=key)
        np.testing.assert_allclose(accel, clean.accel_m_s2, atol=1e-11, err_msg=key)


def _bundled_rig(tmp_path, mag_unit: str):
    """A one-sensor rig for the bundled log with a calibration table (its magnetometer in ``mag_unit``)."""
    from dataclasses import replace

    cal = replace(inverse_calibration(), mag_unit=mag_unit)
    path = tmp_path / f"bundled_{mag_unit}.toml"
    path.write_text(dump_rig(replace(rig_from_text(ONE_SENSOR_RIG), calibrations={"imu": cal})))
    return path


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    """The first 1,500 reads (≈ 4,500 samples, 16 s) of the bundled Xsens recording of BROAD trial 07, recorded
    anew: what a replay and integrate decode in a fraction of the whole log's time."""
    from _recording_helpers import PORT, write_with_sizes
    from _serial_helpers import broad_chunks

    path = tmp_path_factory.mktemp("short_log") / "short.mcap"
    write_with_sizes(path, broad_chunks(1500), {"protocol": "xsens", "port": PORT})
    return path


def test_replay_stream_with_the_table_equals_integrate_with_it(cli, tmp_path, short_log):
    """``imurig replay LOG --rig RIG`` runs the stream that ``imurig integrate LOG --rig RIG`` runs in one batch,
    the rig's table applied in both (as tests/test_stream.py proves without one): the same orientations sample for
    sample (1e-9), not those of the uncalibrated run; the replay says the calibration."""
    import argparse

    from imurig.cli.sessions.replay import replay_stream
    from imurig.drivers.replay import ReplayClock
    from imurig.rig.applied_calibration import uncalibrated_rig
    from imurig.rig.stream import SensorSetup, StreamParams, block_rate_hz, pose_batch

    if "vqf" not in ESTIMATORS:
        pytest.skip("vqf is not installed")
    rig_file = _bundled_rig(tmp_path, "au")          # the Xsens decoder's magnetometer unit
    out = tmp_path / "q.csv"
    cli("integrate", str(short_log), "--estimator", "vqf", "--bias", "online", "--rig", str(rig_file), "-o", str(out))
    table = _q(out)
    said = []
    args = argparse.Namespace(log=str(short_log), port=None, rig=str(rig_file), protocol=None, estimator="vqf",
                              bias="auto", reference=None)
    stream = replay_stream(args, ReplayClock(1.0, paused=True), say=said.append)
    q = []
    for k in range(1, 9):
        stream.clock.seek(k * 2.0)
        q.append(stream.step().q_ref_sensor["imu"])
    q = np.vstack(q)
    assert len(q) > 15 * 280
    assert np.abs(quat.canonical(q) - quat.canonical(table[:len(q)])).max() < 1e-9
    block = next(iter(stream.replay.channels.values())).block
    params = StreamParams(estimator="vqf", bias=BiasSpec("none"))
    uncal = pose_batch(uncalibrated_rig(stream.rig), {"imu": block}, params,
                       {"imu": SensorSetup(rate_hz=block_rate_hz(block, "vqf"))}).q_ref_sensor["imu"]
    assert np.degrees(quat.angle_between_rad(q, uncal[:len(q)])).max() > 5.0
    assert said[-1].endswith("estimator vqf, bias auto; imu calibrated mag, accel, gyro"), said[-1]


def test_a_table_in_another_magnetometer_unit_says_so_in_one_line(cli, tmp_path, short_log):
    """A rig table whose mag_unit (µT) is not the samples' (the Xsens log's au): integrate and the rig stream stop
    with one line naming the sensor and both units; nothing is written."""
    from imurig.drivers.inputs import open_samples
    from imurig.rig.stream import RigStream, StreamParams

    rig_file = _bundled_rig(tmp_path, "uT")
    out = tmp_path / "q.csv"
    proc = cli("integrate", str(short_log), "--rig", str(rig_file), "-o", str(out), check=False)
    errors = [line for line in proc.stderr.splitlines() if ": error" in line]
    assert proc.returncode == 1 and len(errors) == 1, proc.stderr
    assert errors[0].startswith("imurig integrate: error: sensor ")
    assert "its magnetometer calibration is in uT but the samples are in au" in errors[0] and not out.exists()
    block = open_samples(short_log, None, None).rows(slice(0, 200))
    stream = RigStream(rig_from_text(rig_file.read_text()), {"imu": _Reads(block)}, StreamParams())
    with pytest.raises(InputError, match="sensor .*: its magnetometer calibration is in uT but the samples are in au"):
        for _ in range(10):
            stream.step()


def test_calibration_file_errors_name_the_file_and_what_to_give(cli, trials, tmp_path):
    clean, _, rig_file, _ = trials
    two = tmp_path / "two.toml"
    from dataclasses import replace

    two_rig = rig_from_text((BROAD.parent.parent / "tests/data/rigs/two_imus.toml").read_text())
    two.write_text(dump_rig(replace(two_rig, calibrations={"imu0": inverse_calibration(),
                                                           "imu1": inverse_calibration()})))
    for spec, message in ((str(two), f"--calibration {two}: 2 [sensor.ID] tables (imu0, imu1); say which with "
                                     f"--calibration SENSOR={two}"),
                          (f"imu7={two}", f"--calibration {two}: no [sensor.imu7] table (it has: imu0, imu1)"),
                          (str(tmp_path / "none.toml"), f"--calibration {tmp_path / 'none.toml'}: no such rig file")):
        proc = cli("integrate", str(clean), "--calibration", spec, "-o", str(tmp_path / "q.csv"), check=False)
        assert proc.returncode == 1 and message in proc.stderr, proc.stderr
    ok = cli("integrate", str(clean), "--calibration", f"imu1={two}", "-o", str(tmp_path / "q.csv"))
    assert f"calibrated mag, accel, gyro (imu1 of {two})" in ok.stderr


def test_export_with_the_rig_table_exports_the_undistorted_poses(cli, trials):
    """``export`` of the distorted trial with the rig's table writes the undistorted trial's poses (bias, tare
    rest and estimator on the corrected samples); ``--no-calibration`` the distorted ones; a note says which."""
    clean, bent, rig_file, d = trials
    plain = d / "plain.toml"
    plain.write_text(ONE_SENSOR_RIG)
    runs = {}
    for key, path, rig, extra in (("fixed", bent, rig_file, []), ("clean", clean, plain, []),
                                  ("raw", bent, rig_file, ["--no-calibration"])):
        runs[key] = cli("export", str(path), "--rig", str(rig), "--estimator", "gyro", "-o", str(d / f"e_{key}.csv"),
                        *extra)
    table = {k: np.loadtxt(d / f"e_{k}.csv", delimiter=",", skiprows=1) for k in runs}
    np.testing.assert_allclose(table["fixed"], table["clean"], atol=1e-9)
    assert np.abs(table["raw"] - table["clean"]).max() > 0.01
    assert "sensor calibration: imu calibrated mag, accel, gyro" in runs["fixed"].stderr
    assert "sensor calibration: uncalibrated" in runs["raw"].stderr
