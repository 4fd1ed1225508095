"""The rig check on known-truth rigs: three bodies posed from BROAD's real optical orientations (``_rig_truth``)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from _rig_truth import PARENTS, SENSORS, make_rig_truth
from imurig import quat
from imurig.errors import InputError
from imurig.rig.check import align, metrics
from imurig.rig.check.orientation_csv import write_orientation_csv
from imurig.rig.check.rig_check import check_rig
from imurig.rig.check.sensor_check import CheckParams
from imurig.rig.model import load_rig

pytest.importorskip("ezc3d", reason="the known-truth markers are written as C3D (ezc3d, extra 'markers')")

SAMPLE_S = 1.0 / 285.714


def _items(truth):
    return [f"{s}={p}" for s, p in truth.imu_paths.items()]


@pytest.fixture(scope="module")
def real_rig(tmp_path_factory):
    """The real IMUs (BROAD's gyro and accelerometer), 0.5 mm marker noise, 3 % dropouts, a gap, prefixed labels."""
    return make_rig_truth(tmp_path_factory.mktemp("rig_real"))


def test_rig_check_recovers_every_mount_and_the_clock(real_rig, tmp_path):
    rig = load_rig(real_rig.rig_path)
    res = check_rig(rig, _items(real_rig), real_rig.markers_path, CheckParams(estimators=("gyro",)))
    m = res.metrics
    # The same rig with no shift: what the norm matching finds on BROAD's own time base is the gyro's lag behind
    # the optics (docs/check.md: 4.16-4.17 ms on these trials; an independent bound of 2-6 ms here).
    unshifted = make_rig_truth(tmp_path / "unshifted", shift_s=0.0)
    m0 = check_rig(rig, _items(unshifted), unshifted.markers_path, CheckParams(estimators=("gyro",))).metrics
    assert -6e-3 < m0["time_offset_s"] < -2e-3
    assert abs(m["time_offset_s"] - (real_rig.shift_s + m0["time_offset_s"])) < 0.1 * SAMPLE_S
    assert abs(m["time_offset_s"] - real_rig.shift_s) < 1.5 * SAMPLE_S       # the lag itself is ~1.2 samples
    assert set(m["bodies"]) == {"pelvis", "thigh", "shank"}
    for body, b in m["bodies"].items():
        s = SENSORS[body]
        assert b["sensor"] == s
        err = np.degrees(quat.angle_between_rad(b["q_cluster_sensor"], real_rig.q_cluster_sensor[s]))
        assert err < 0.5, (body, err)
        assert abs(b["misalignment_deg"] - np.degrees(quat.angle_between_rad(quat.IDENTITY,
                                                                            real_rig.q_cluster_sensor[s]))) < 0.5
        assert abs(b["time_offset_s"] - m["time_offset_s"]) < SAMPLE_S         # one clock: refined, reported
        assert 0.2 < b["rmse_total_deg"] < 6.0                                  # the gyro's real error
        assert b["marker_residual_rms_mm"]["median"] < 1.5
    assert set(m["joints"]) == {"thigh", "shank"}
    assert m["joints"]["thigh"]["parent"] == "pelvis" and set(m["joints"]["thigh"]["angle_rmse_deg"]) == set("zxy")
    assert set(m["joints"]["shank"]["angle_rmse_deg"]) == {"flexion"}
    assert 0.1 < m["joints"]["thigh"]["rmse_deg"] < 8.0


def test_rig_joint_errors_match_the_truth_for_a_given_estimate(tmp_path):
    """Exact IMUs and clean markers; each sensor's given estimate is the truth put in another earth frame with a
    wobbling heading and a growing tilt in the sensor frame. The truth's joint error, computed here with the true
    mounts and clock and scipy's chordal mean for each estimate's frame, is what the check reports, to 0.01°."""
    truth = make_rig_truth(tmp_path, gyro="truth", noise_m=0.0, dropout=0.0)
    R = lambda q: Rotation.from_quat(q, scalar_first=True)  # noqa: E731
    tt = (truth.t_ref_s - truth.t_ref_s[0]) / (truth.t_ref_s[-1] - truth.t_ref_s[0])
    estimates, q_est = {}, {}
    for k, (s, q) in enumerate(truth.q_lab_sensor.items()):
        tilt = Rotation.from_rotvec(np.radians(4.0 + k) * tt[:, None] * np.array([1.0, 0.5, -0.3]) / 1.157)
        wobble = Rotation.from_rotvec(np.radians(1.5) * np.sin(2 * np.pi * 15 * tt + k)[:, None] * [0, 0, 1.0])
        frame = Rotation.from_rotvec(np.radians([10.0 * k, -5, 30 + 40 * k]))
        q_est[s] = (frame * wobble * R(q) * tilt).as_quat(scalar_first=True)
        estimates[s] = tmp_path / f"est_{s}.csv"
        with open(estimates[s], "w") as f:
            write_orientation_csv(f, truth.t_imu_s, q_est[s])
    m = check_rig(load_rig(truth.rig_path), _items(truth), truth.markers_path, estimates=estimates).metrics
    assert m["estimator"] == "given"
    assert abs(m["time_offset_s"] - truth.shift_s) < SAMPLE_S
    aligned, moving = {}, {}
    for body, s in SENSORS.items():
        rate = Rotation.from_quat(truth.q_lab_sensor[s], scalar_first=True)
        w = np.zeros((len(tt), 3))
        w[1:-1] = (rate[:-2].inv() * rate[2:]).as_rotvec() / (2 * SAMPLE_S)
        moving[body] = metrics.movement_mask(truth.t_ref_s, align.lowpass(w, 285.714))
        frame = (R(truth.q_lab_sensor[s][moving[body]]) * R(q_est[s][moving[body]]).inv()).mean()
        aligned[body] = frame * R(q_est[s])
    for child in ("thigh", "shank"):
        parent = PARENTS[child]
        rel_est = aligned[parent].inv() * aligned[child]
        rel_true = R(truth.q_lab_sensor[SENSORS[parent]]).inv() * R(truth.q_lab_sensor[SENSORS[child]])
        e = np.degrees((rel_est * rel_true.inv()).magnitude())
        mask = moving[parent] | moving[child]
        expected = float(np.sqrt(np.mean(e[mask] ** 2)))
        assert 1.0 < expected < 10.0                        # a real error to match, not a zero
        assert abs(m["joints"][child]["rmse_deg"] - expected) < 0.01, (child, m["joints"][child], expected)


def test_rig_check_errors_name_the_body_and_the_markers(real_rig, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(real_rig.rig_path.read_text().replace('"T5"', '"T9"'))
    with pytest.raises(InputError, match=r"body 'thigh': T9.*The file has Subj:P1"):
        check_rig(load_rig(bad), _items(real_rig), real_rig.markers_path)
    none = tmp_path / "none.toml"
    none.write_text("\n".join(line for line in real_rig.rig_path.read_text().splitlines()
                              if not line.startswith("markers")) + "\n")
    with pytest.raises(InputError, match="no body names its reference; add markers"):
        check_rig(load_rig(none), _items(real_rig), real_rig.markers_path)
    with pytest.raises(InputError, match="not a sensor of the rig"):
        check_rig(load_rig(real_rig.rig_path), [f"nope={real_rig.imu_paths['imu_p']}"], real_rig.markers_path)


def test_rig_check_reads_a_reference_csv_of_quaternion_columns(real_rig, tmp_path):
    """``reference = "NAME"``: the bodies' orientations as NAME_qw..NAME_qz columns; the mounts come out the same."""
    rig_text = real_rig.rig_path.read_text()
    lines = [line for line in rig_text.splitlines() if not line.startswith("markers")]
    out = []
    for line in lines:
        out.append(line)
        if line.startswith('name = "') and line.split('"')[1] in SENSORS:
            out.append(f'reference = "{line.split(chr(34))[1].upper()}"')
    rig_path = tmp_path / "leg_csv.toml"
    rig_path.write_text("\n".join(out) + "\n")
    cols = ["t"]
    table = [real_rig.t_ref_s[:, None]]
    for body, s in SENSORS.items():
        q_lab_cluster = quat.multiply(real_rig.q_lab_sensor[s], quat.conjugate(real_rig.q_cluster_sensor[s]))
        cols += [f"{body.upper()}_q{c}" for c in "wxyz"]
        table.append(q_lab_cluster)
    ref = tmp_path / "ref.csv"
    np.savetxt(ref, np.hstack(table), delimiter=",", header=",".join(cols), comments="", fmt="%.12g")
    m = check_rig(load_rig(rig_path), _items(real_rig), ref, CheckParams(estimators=("gyro",))).metrics
    assert m["reference_kind"] == "orientation"
    for body, b in m["bodies"].items():
        assert np.degrees(quat.angle_between_rad(b["q_cluster_sensor"], real_rig.q_cluster_sensor[b["sensor"]])) < 0.5


def test_marker_gaps_written_as_zeros_and_labels_behind_a_prefix(tmp_path):
    """A TRC whose exporter wrote an unseen marker as 0 0 0, labels 'Subj:NAME': both read as a user expects."""
    from imurig.rig.check.markers import read_markers

    trc = tmp_path / "m.trc"
    rows = ["PathFileType\t4\t(X/Y/Z)\tm.trc", "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits",
            "200\t200\t3\t2\tmm", "Frame#\tTime\tSubj:A1\t\t\tSubj:A2", "\t\tX1\tY1\tZ1\tX2\tY2\tZ2",
            "1\t0.000\t1\t2\t3\t4\t5\t6", "2\t0.005\t0\t0\t0\t4\t5\t6", "3\t0.010\t1\t2\t3\t\t\t"]
    trc.write_text("\n".join(rows) + "\n")
    data = read_markers(trc).select(["A2", "a1"])
    assert data.names == ("A2", "a1")
    assert np.isnan(data.positions_m[1, 1]).all() and np.allclose(data.positions_m[0, 1], [0.001, 0.002, 0.003])
    assert np.isnan(data.positions_m[2, 0]).all()


def test_the_rig_clock_scores_only_lags_every_sensor_covers():
    """Where one sensor's search window ends, the other alone must not decide the rig's offset; with no common lag
    the sensors are named."""
    import pytest as _pytest

    from imurig.errors import InputError
    from imurig.rig.check import align
    from imurig.rig.check.rig_check import rig_clock
    from imurig.rig.check.sensor_check import ClockSync

    def sync(lo, r):
        lags = lo + 0.01 * np.arange(len(r))
        f = align.TimeOffset(float(lags[np.argmax(r)]), float(np.max(r)), 0.01, lags, np.asarray(r, float))
        return ClockSync(f, False, np.zeros(3))

    # a: lags 0.00..0.09 peaking at 0.03 (0.9); b: lags 0.05..0.14, its best (0.95) at 0.14 outside a's window
    a = sync(0.0, [0.1, 0.5, 0.8, 0.9, 0.8, 0.5, 0.4, 0.3, 0.2, 0.1])
    b = sync(0.05, [0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.3, 0.5, 0.8, 0.95])
    clock = rig_clock({"a": a, "b": b}, {"a": np.zeros(3), "b": np.zeros(3)})
    assert 0.05 - 1e-9 <= clock.offset_s <= 0.09 + 1e-9          # a common lag, not b's lone 0.14
    far = sync(1.0, [0.1, 0.9, 0.1])
    with _pytest.raises(InputError, match="a, far"):
        rig_clock({"a": a, "far": far}, {"a": np.zeros(3), "far": np.zeros(3)})


def test_rig_check_says_how_much_of_each_imu_the_reference_covers(real_rig, tmp_path):
    """As check does for one IMU: each body's reference coverage is in the metrics, and a marker capture cut to its
    first 80 % is said per sensor (a note; under 25 % a warning), not a silent score of what is left."""
    import ezc3d

    rig = load_rig(real_rig.rig_path)
    full = check_rig(rig, _items(real_rig), real_rig.markers_path, CheckParams(estimators=("gyro",)))
    for b in full.metrics["bodies"].values():
        assert b["reference_coverage"]["fraction"] > 0.9, b["reference_coverage"]
    assert not any("has a reference" in w for w in full.warnings)
    src = ezc3d.c3d(str(real_rig.markers_path))
    cut = ezc3d.c3d()
    for key in ("RATE", "LABELS", "UNITS"):
        cut["parameters"]["POINT"][key]["value"] = list(src["parameters"]["POINT"][key]["value"])
    cut["data"]["points"] = src["data"]["points"][:, :, :src["data"]["points"].shape[2] * 4 // 5]
    cut.write(str(tmp_path / "cut.c3d"))
    res = check_rig(rig, _items(real_rig), tmp_path / "cut.c3d", CheckParams(estimators=("gyro",)))
    for body, b in res.metrics["bodies"].items():
        assert 0.75 < b["reference_coverage"]["fraction"] < 0.85, (body, b["reference_coverage"])
        assert any(n.startswith(f"sensor {SENSORS[body]}: ") and "only that part is scored" in n for n in res.notes)
