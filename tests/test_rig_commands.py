"""The rig commands as a user runs them: check --rig on a recording of several ports, batches, calibrate, export."""
from __future__ import annotations

import csv
import json
import sys

import numpy as np
import pytest

from _check_helpers import rot
from _hinge_truth import make_hinge_truth, rig_text
from _rig_truth import SENSORS, make_rig_truth
from conftest import REPLAY_LOGS
from imurig import quat

sys.path.insert(0, str(REPLAY_LOGS))
from make_broad_recording import encode_stream, write_recording  # noqa: E402

FULL_BODY = REPLAY_LOGS / "full_body_xsens.mcap"
FULL_BODY_RIG = REPLAY_LOGS / "full_body.toml"
pytest.importorskip("ezc3d", reason="the known-truth markers are written as C3D (ezc3d, extra 'markers')")


def write_rig_recording(path, streams: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray | None]],
                        rate_hz: float) -> None:
    """Ports named like the sensors, each its own Xsens device (own clock), as ``imurig record`` would write."""
    encoded = [encode_stream(g, a, None, rate_hz, 1_000_000 + k * 3_700_000)
               for k, (g, a, _) in enumerate(streams.values())]
    write_recording(path, list(streams), encoded, {"protocol": ",".join("xsens" for _ in streams),
                                                    "ports": ",".join(streams)}, "test")


@pytest.fixture(scope="module")
def rig_recording(tmp_path_factory):
    """The known-truth leg as one recording of three ports, and its markers."""
    tmp = tmp_path_factory.mktemp("rig_rec")
    truth = make_rig_truth(tmp)
    streams = {}
    for s, path in truth.imu_paths.items():
        table = np.loadtxt(path, delimiter=",", skiprows=1)
        streams[s] = (table[:, 1:4], table[:, 4:7], None)
    rec = tmp / "leg.mcap"
    write_rig_recording(rec, streams, 285.714)
    return truth, rec


def test_check_rig_on_a_recording_of_several_ports(cli, rig_recording, tmp_path):
    truth, rec = rig_recording
    out = tmp_path / "out"
    # the recording's receive clock starts at 0 s, the markers at 25 s: a coarse offset, then the search
    proc = cli("check", "--rig", str(truth.rig_path), str(rec), "--reference", str(truth.markers_path),
               "--time-offset", "25", "--estimator", "gyro", "vqf", "-o", str(out))
    assert "rig offset" in proc.stderr and "joints thigh" in proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["bodies"]) == set(SENSORS) and set(m["joints"]) == {"thigh", "shank"}
    assert 24.9 < m["time_offset_s"] < 25.1
    for body, b in m["bodies"].items():
        assert np.degrees(quat.angle_between_rad(b["q_cluster_sensor"], truth.q_cluster_sensor[b["sensor"]])) < 0.5
        assert abs(b["time_offset_s"] - m["time_offset_s"]) < 0.01
    assert set(m["estimators"]) == {"gyro", "vqf"}
    assert set(m["estimators"]["vqf"]["joints"]) == {"thigh", "shank"}
    assert set(m["joints"]["thigh"]["angle_rmse_deg"]) == set("zxy")
    page = (out / "report.html").read_text()
    assert "Joints" in page and "data:image/png;base64" in page
    assert (out / "joints.png").stat().st_size > 10_000 and (out / "bodies.png").is_file()


def test_check_rig_batch_pairs_each_log_with_its_reference(cli, rig_recording, tmp_path):
    """A folder of recordings, a --pairs file, two jobs; a log whose reference is missing fails in its own row."""
    truth, rec = rig_recording
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "a.mcap").write_bytes(rec.read_bytes())
    (logs / "b.mcap").write_bytes(rec.read_bytes())
    pairs = tmp_path / "pairs.csv"
    pairs.write_text(f"log,reference\na.mcap,{truth.markers_path}\nb,missing.c3d\n")
    out = tmp_path / "batch"
    proc = cli("check", "--rig", str(truth.rig_path), str(logs), "--pairs", str(pairs), "--time-offset", "25",
               "--estimator", "gyro", "--jobs", "2", "-o", str(out), check=False)
    assert proc.returncode == 1
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert [r["imu"].rsplit("/", 1)[-1] for r in rows] == ["a.mcap", "b.mcap"]
    assert rows[0]["error"] == "" and float(rows[0]["rmse_total_deg"]) > 0
    assert "missing.c3d" in rows[1]["error"]
    page = (out / "summary.html").read_text()
    assert "a/report.html" in page and "1 failed" in page
    assert json.loads((out / "a" / "metrics.json").read_text())["joints"]


def test_check_batch_finds_references_by_stem(cli, tmp_path):
    """One-sensor logs and a folder of references with the same stems (here: BROAD trials against themselves)."""
    logs, refs = tmp_path / "logs", tmp_path / "refs"
    logs.mkdir(), refs.mkdir()
    trial = REPLAY_LOGS / "broad" / "07_undisturbed_fast_rotation_B.hdf5"
    for name in ("x", "y"):
        (logs / f"{name}.hdf5").write_bytes(trial.read_bytes())
        (refs / f"{name}.hdf5").write_bytes(trial.read_bytes())
    out = tmp_path / "out"
    cli("check", str(logs), "--reference", str(refs), "--estimator", "gyro", "--no-ribbon", "-o", str(out))
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert len(rows) == 2 and all(r["error"] == "" for r in rows)
    assert "warnings" in rows[0]


# (check's, calibrate's and export's bad output paths are walked in test_cli_errors.py with every command's)


def test_export_sto_of_the_full_body_loads_in_opensim(cli, tmp_path):
    osim = pytest.importorskip("opensim", reason="opensim (extra 'peers') reads the .sto")
    sto = tmp_path / "body.sto"
    proc = cli("export", str(FULL_BODY), "--rig", str(FULL_BODY_RIG), "-o", str(sto))
    assert "7500 poses at 100.0 Hz, 16 bodies" in proc.stderr
    table = osim.TimeSeriesTableQuaternion(str(sto))
    assert table.getNumRows() == 7500 and table.getNumColumns() == 16
    assert "hip_imu" in list(table.getColumnLabels())
    assert float(table.getTableMetaDataAsString("DataRate")) == pytest.approx(100.0)
    times = np.array(table.getIndependentColumn())
    assert np.allclose(np.diff(times), 0.01, atol=1e-6)
    q = table.getRowAtIndex(100).getElt(0, 0)
    assert abs(np.linalg.norm([q.get(k) for k in range(4)]) - 1.0) < 1e-9


def test_export_csv_hinge_angle_matches_the_truth(cli, tmp_path):
    """A known hinge recorded as two Xsens ports (exact IMUs plus noise): the exported flexion follows the truth
    within 0.5° (gyro, tared to the rig's pose during the trial's rest, every port on the receive clock)."""
    truth = make_hinge_truth(real_parent=False)
    rec = tmp_path / "hinge.mcap"
    write_rig_recording(rec, {s: (b.gyro_rad_s, b.accel_m_s2, None) for s, b in truth.blocks.items()}, 285.714)
    rig = tmp_path / "leg.toml"
    rig.write_text(rig_text(truth, truth.q_body_sensor["thigh"], truth.q_body_sensor["shank"]))
    out = tmp_path / "leg.csv"
    cli("export", str(rec), "--rig", str(rig), "-o", str(out), "--tare", "2.0", "--estimator", "gyro")
    with open(out) as f:
        header = f.readline().strip().split(",")
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert header[:5] == ["t", "thigh_qw", "thigh_qx", "thigh_qy", "thigh_qz"]
    assert "knee_x" in header and "shank_flexion_deg" in header
    flexion = table[:, header.index("shank_flexion_deg")]
    t = truth.blocks["thigh"].t_s
    move = np.clip((t - 30.0) / 3.0, 0.0, 1.0)
    theta = np.degrees(move * np.radians(35.0) * (1.0 - np.cos(2 * np.pi * 0.6 * (t - 30.0)))
                       + move * np.radians(8.0) * np.sin(2 * np.pi * 1.7 * (t - 30.0) + 1.0))
    expected = np.interp(table[:, 0], t - t[0], theta)
    assert np.ptp(expected) > 60
    assert np.max(np.abs(flexion - expected)) < 0.5
    # the tare: the thigh is in its pose at 2 s
    k = int(np.searchsorted(table[:, 0], 2.0))
    assert np.degrees(quat.angle_between_rad(table[k, 1:5], truth.pose)) < 0.01


def test_calibrate_writes_a_rig_file_replay_and_check_take(cli, tmp_path):
    """The known hinge, priors 25-40° off: the written rig file's mounts are within 1° of the truth."""
    truth = make_hinge_truth()
    rec = tmp_path / "hinge.mcap"
    write_rig_recording(rec, {s: (b.gyro_rad_s, b.accel_m_s2, None) for s, b in truth.blocks.items()}, 285.714)
    rig = tmp_path / "leg.toml"
    rig.write_text(rig_text(truth, quat.multiply(rot([20, -10, 25]), truth.q_body_sensor["thigh"]),
                            quat.multiply(rot([-15, 30, 5]), truth.q_body_sensor["shank"])))
    out = tmp_path / "leg_calibrated.toml"
    proc = cli("calibrate", "--rig", str(rig), str(rec), "-o", str(out), "--json")
    assert "hinge thigh–shank" in proc.stderr and "static+hinge" in proc.stderr
    report = json.loads(proc.stdout)
    assert set(report["bodies"]) == {"thigh", "shank"}
    from imurig.rig.model import load_rig

    cal = load_rig(out)
    for body in ("thigh", "shank"):
        assert np.degrees(quat.angle_between_rad(cal.body(body).q_body_sensor, truth.q_body_sensor[body])) < 1.0
    assert cal.body("shank").hinge and np.allclose(cal.body("thigh").q_ref_body_pose, truth.pose, atol=1e-9)
    shot = tmp_path / "leg.png"
    cli("replay", str(rec), "--rig", str(out), "--screenshot", str(shot), "--at", "40")
    assert shot.stat().st_size > 10_000
    # refusals before any work
    for args, message in ((["-o", str(rig)], "is an input of this command"), (["-o", str(tmp_path / "x.txt")], ".toml"),
                          (["-o", str(tmp_path / "nope" / "r.toml")], "does not exist")):
        proc = cli("calibrate", "--rig", str(rig), str(rec), *args, check=False)
        assert proc.returncode == 1 and message in proc.stderr, proc.stderr


def test_export_common_rest_bias_skips_a_non_finite_gyro_row(monkeypatch):
    """A sensor without a rest phase of its own takes its mean rate over the common rest window: one dropped
    (non-finite) gyro row in it is skipped, as calibrate does, not a NaN bias."""
    import imurig.rig.mount_calibration as calibrate_mod
    import imurig.rig.estimate.bias as bias_mod
    from imurig.drivers.sample import SampleBlock
    from imurig.errors import InputError
    from imurig.rig.export import _bias_setups

    def no_rest(*_args, **_kwargs):
        raise InputError("no rest")

    monkeypatch.setattr(bias_mod, "estimate_bias", no_rest)
    monkeypatch.setattr(calibrate_mod, "static_window", lambda blocks: (0.0, 1.0))
    t = np.arange(0.0, 2.0, 0.01)
    gyro = np.tile([0.01, -0.02, 0.03], (len(t), 1))
    gyro[50] = np.nan
    setups, notes = _bias_setups({"imu": SampleBlock(t_s=t, gyro_rad_s=gyro)}, "auto")
    np.testing.assert_allclose(setups["imu"].bias.value_rad_s, [0.01, -0.02, 0.03], rtol=1e-12)
    assert "common rest" in notes[0]
