"""``imurig check REC.mcap`` of a recording that holds the reference (``/reference/frames``) uses it without
--reference: the recording here is what a live session writes, built from the bundled files: the raw reads of
replay_logs/broad07_xsens.mcap and the frames of replay_logs/broad07_markers.c3d, each frame received 7 ms after
the IMU's receive clock says its moment was (the offline check's clock offset plus a known transport latency).
The check must find the same mount as the offline check of the two files, and a clock offset of the 7 ms."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import BUNDLED_LOG, run_cli
from imurig import quat
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.reference.base import ReferenceFrame
from imurig.drivers.sources import open_replay
from imurig.rig.channels.reference_channels import ReferenceRecorder
from imurig.errors import InputError
from imurig.rig.check.markers import read_c3d
from imurig.rig.check.reference import load_reference, reference_for
from imurig.rig.check.technical_frames import fit_cluster

C3D = BUNDLED_LOG.with_name("broad07_markers.c3d")
LATENCY_S = 0.007
BASE_S = 1000.0          # the host monotonic time (s) of the first raw read in the built recording


RIG = """
[[body]]
name = "board"
sensor = "imu"
markers = ["C1", "C2", "C3", "C4"]

[[body]]
name = "same_board"
parent = "board"
sensor = "imu2"
reference = "broad07"
"""


def _check(tmp_path, name, *args) -> dict:
    proc = run_cli("check", *args, "-o", str(tmp_path / name), "--no-ribbon", "--estimator", "vqf", "--json")
    return json.loads(proc.stdout)


def _session_recording(path, offset_s: float) -> None:
    rec = read_recording(BUNDLED_LOG, keep_decoded=False)
    (port, reads), = rec.raw.items()
    t0_ns = reads[0][0]
    writer = RecordingWriter(path, metadata=rec.metadata)
    for log_ns, data in reads:
        writer.write_raw(port, data, BASE_S + (log_ns - t0_ns) * 1e-9)
    # the IMU's receive clock, as the check will map it: device time -> receive time from the first read
    to_host = next(iter(open_replay(BUNDLED_LOG).channels.values())).to_host
    c3d = read_c3d(C3D)
    fit = fit_cluster(c3d.positions_m)
    host_s = BASE_S + to_host(c3d.t_s - offset_s) + LATENCY_S
    frames = [ReferenceFrame(k + 1, float(c3d.t_s[k]), int(round(host_s[k] * 1e9)), ("broad07",),
                             fit.origin_m[k:k + 1], fit.q_lab_cluster[k:k + 1], c3d.names, c3d.positions_m[k])
              for k in range(len(c3d.t_s))]
    recorder = ReferenceRecorder([writer], writer.clock_offset_ns, "qtm://127.0.0.1:22223")
    for i in range(0, len(frames), 10):             # drained a view frame at a time
        recorder.write(frames[i:i + 10])
    writer.close()


def test_check_of_a_recording_with_its_reference_matches_the_offline_check(tmp_path):
    """One test (the offline check and the recording are built once, on one worker)."""
    from imurig.rig.check.sensor_check import CheckParams, check_one

    offline = check_one(BUNDLED_LOG, C3D, CheckParams(estimators=["vqf"])).metrics   # as `imurig check` does
    path = tmp_path / "session.mcap"
    _session_recording(path, offline["time_offset_s"])
    recorded = _check(tmp_path, "recorded", str(path))
    assert recorded["reference"] == str(path) and recorded["reference_kind"] == "markers"
    mount = quat.angle_between_rad(np.array(offline["q_cluster_sensor"]), np.array(recorded["q_cluster_sensor"]))
    assert np.degrees(mount) < 0.2, (offline["q_cluster_sensor"], recorded["q_cluster_sensor"])
    # what is left of the clock offset is the transport latency
    assert abs(recorded["time_offset_s"] - LATENCY_S) < 0.005, recorded["time_offset_s"]
    assert abs(recorded["rmse_total_deg"] - offline["rmse_total_deg"]) < 0.1
    # an explicit --reference still wins (the command passes it on as it is)
    assert reference_for(path, str(C3D)) == C3D and reference_for(path) == path

    # a rig's bodies: markers = [...] and reference = "NAME" take the recorded markers and body
    from imurig.rig.check.recorded_reference import recorded_reference
    from imurig.rig.check.rig_check import rig_references
    from imurig.rig.model import rig_from_text

    refs, warnings = rig_references(rig_from_text(RIG), path)
    alone = recorded_reference(path)
    assert set(refs) == {"board", "same_board"} and warnings == []
    assert refs["board"].kind == "markers" and refs["same_board"].kind == "orientation"
    np.testing.assert_array_equal(refs["board"].q_lab_body, alone.q_lab_body)
    # a rig check scores on the receive clock (each device clock mapped onto it), the one-sensor check on the
    # device clock: the same frames, their times on each
    to_host = next(iter(open_replay(path).channels.values())).to_host
    assert np.abs(to_host(alone.t_s) - refs["board"].t_s).max() < 1e-6
    # the streamed body is the markers' technical frame (fitted on all frames, as the cluster here)
    assert np.degrees(quat.angle_between_rad(refs["board"].q_lab_body, refs["same_board"].q_lab_body)).max() < 1e-6
    with pytest.raises(InputError, match=r"body 'same_board': reference = 'forearm' is not a streamed 6DOF body; "
                                         r"the stream has 6DOF bodies broad07 and labelled markers C1, C2, C3, C4"):
        rig_references(rig_from_text(RIG.replace('"broad07"', '"forearm"')), path)
    rig = tmp_path / "rig.toml"
    rig.write_text('[[body]]\nname = "board"\nsensor = "imu"\nmarkers = ["C1", "C2", "C3", "C4"]\n')
    proc = run_cli("check", str(path), "--rig", str(rig), "--port", "imu=ttyUSB0", "-o", str(tmp_path / "rig"),
                   "--estimator", "vqf", "--json")
    m = json.loads(proc.stdout)
    assert abs(m["time_offset_s"] - LATENCY_S) < 0.005, m["time_offset_s"]
    mount = quat.angle_between_rad(np.array(offline["q_cluster_sensor"]),
                                   np.array(m["bodies"]["board"]["q_cluster_sensor"]))
    assert np.degrees(mount) < 0.2


def test_a_recording_without_reference_frames_still_asks_for_one():
    with pytest.raises(InputError, match="broad07_xsens.mcap: give a reference"):
        reference_for(BUNDLED_LOG)
    with pytest.raises(InputError, match=r"broad07_xsens.mcap: this recording holds no reference frames "
                                         r"\(/reference/frames: a session records them with --reference qtm://"):
        load_reference(BUNDLED_LOG)


pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")
