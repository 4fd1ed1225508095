"""The standard channels in the recordings imurig writes (convert, record, the bundled logs), read back with the
field's tools: every decoded sample is a ``sensor_msgs/msg/Imu`` equal to ``imurig decode``'s output, with the
orientation imurig estimated; the ``tf2_msgs/msg/TFMessage`` transforms compose to imurig's poses to 1e-9; and
mcap's own ``make_reader`` reads every file through its index, time ranges included."""
from __future__ import annotations

import subprocess
import sys

import numpy as np

from _recording_helpers import PORT, bundled_chunks, check_indexed
from _ros2_helpers import imu_arrays, ros2_messages, world_poses
from _serial_helpers import broad_chunks
from conftest import BUNDLED_LOG, ROOT, run_cli
from imurig import quat
from imurig.cli import main as cli_main
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.samples_csv import read_samples_csv
from imurig.drivers.sources import open_replay
from imurig.rig.channels.writer import log_times_ns
from imurig.rig.model import default_rig, load_rig
from imurig.rig.channels.convert import channel_params
from imurig.rig.stream import SensorSetup, block_rate_hz, pose_batch, sensor_batch

ARM_PAIR = ROOT / "replay_logs" / "arm_pair_xsens.mcap"
ARM_RIG = ROOT / "replay_logs" / "arm_pair.toml"


def _decoded(tmp_path, path, port) -> np.ndarray:
    """``imurig decode``'s output for one port, as the CSV's block (the command run in this process: the reference
    here, not what is tested, and a second Python start-up per port saved)."""
    out = tmp_path / f"decoded_{port}.csv"
    assert cli_main(["decode", str(path), "--port", port, "-o", str(out)]) == 0
    return read_samples_csv(out)


def _check(tmp_path, path, rig, ports: dict[str, str], mag_scale: float | None):
    """Every sample of each port is an Imu message equal to ``imurig decode``'s row (gyro, accel; the magnetometer
    in tesla when ``mag_scale``), with the orientation of the sensor's batch estimate; the TF messages compose to
    the rig's batch poses to 1e-9. ``ports``: rig sensor -> port. Returns the messages read."""
    first = next(iter(ports))
    messages = ros2_messages(path, [f"/imu/{s}" for s in ports] + ["/tf", "/tf_static"])
    rec = read_recording(path)
    channels = open_replay(path, dict(ports)).channels
    params = channel_params()       # convert's and live's defaults (estimator auto: VQF, with an accelerometer)
    setups = {s: SensorSetup(rate_hz=block_rate_hz(ch.block)) for s, ch in channels.items()}
    offset_ns = min(rec.raw[ch.capture.port][0][0] for ch in channels.values())
    for sensor, port in ports.items():
        csv = _decoded(tmp_path, path, port)
        imu = imu_arrays(messages[f"/imu/{sensor}"])
        assert len(imu["t_ns"]) == len(csv) > 1000 and imu["frame_id"] == {sensor}
        np.testing.assert_array_equal(imu["gyro"], csv.gyro_rad_s)
        np.testing.assert_array_equal(imu["accel"], csv.accel_m_s2)
        block = channels[sensor].block
        np.testing.assert_array_equal(block.gyro_rad_s, csv.gyro_rad_s)
        rows, kept = sensor_batch(block, params, setups[sensor], sensor)
        np.testing.assert_allclose(imu["q"][kept], rows.q_ref_sensor, atol=1e-12)
        assert np.isnan(np.delete(imu["q"], kept, axis=0)).all()
        host = channels[sensor].to_host(block.t_s)
        np.testing.assert_array_equal(imu["t_ns"], log_times_ns(host, offset_ns))
        assert np.all(np.diff(imu["t_ns"]) > 0) and rec.first_log_time_ns <= imu["t_ns"][0]
        if mag_scale is not None and sensor == first:        # a tenth of it: the rest is the same code
            mag = [m for _, m in ros2_messages(path, [f"/mag/{sensor}"], window=(0.45, 0.55))[f"/mag/{sensor}"]]
            at = np.searchsorted(imu["t_ns"], [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in mag])
            field = np.array([[m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z] for m in mag])
            assert len(mag) > 1000 and np.all(np.diff(at) == 1)
            np.testing.assert_allclose(field, csv.mag[at] * mag_scale, rtol=1e-15)
    frame = pose_batch(rig, {s: channels[s].block for s in rig.sensors}, params, setups,
                       {s: ch.to_host for s, ch in channels.items()})
    stamps, world = world_poses(messages["/tf"], messages["/tf_static"])
    host = frame.t_s if len(rig.sensors) > 1 else channels[rig.sensors[0]].to_host(frame.t_s)
    np.testing.assert_array_equal(stamps, log_times_ns(host, offset_ns))
    for body, pose in frame.poses.items():
        np.testing.assert_allclose(world[body], pose, atol=1e-9, err_msg=body)
    for point, xyz in frame.points_m.items():
        np.testing.assert_allclose(world[point][:, :3, 3], xyz, atol=1e-9, err_msg=point)
    return messages


def test_a_converted_bundled_log_holds_every_sample_as_imu_and_the_poses_as_tf(tmp_path):
    """The two-IMU arm log converted with its rig (the channels computed anew): both sensors' every sample, the
    arm's three bodies and three traced points; MagneticField in tesla (the log says its field is BROAD's µT)."""
    out = tmp_path / "arm.mcap"
    proc = run_cli("convert", str(ARM_PAIR), "--rig", str(ARM_RIG), "-o", str(out))
    assert "with the standard channels" in proc.stderr and "/tf  " in proc.stderr
    _check(tmp_path, out, load_rig(ARM_RIG), {"ttyUSB0": "ttyUSB0", "ttyUSB1": "ttyUSB1"}, 1e-6)
    before, after = read_recording(ARM_PAIR), read_recording(out)
    assert after.raw == before.raw and after.events == before.events     # nothing recorded is lost
    assert after.metadata["converted_from"] == str(ARM_PAIR)
    check_indexed(out, after.messages)


def test_convert_adds_the_channels_to_a_recording_that_has_none_and_keeps_them_after(tmp_path):
    """A recording of raw reads only (as imurig wrote them before the standard channels) gets them from convert;
    converting the result again copies them unchanged; --estimator asks for them anew."""
    raw_only = tmp_path / "raw.mcap"
    with RecordingWriter(raw_only, metadata={"protocol": "xsens", "port": PORT}, flush_thread=False) as w:
        w.write_event("open", 1000.0, port=PORT, protocol="xsens", baud=460800)
        for t, data in bundled_chunks()[:1200]:
            w.write_raw(PORT, data, 1000.0 + t)
    assert not any(t.startswith(("/imu", "/tf")) for t in read_recording(raw_only).channels)
    once = tmp_path / "once.mcap"
    run_cli("convert", str(raw_only), "-o", str(once))
    messages = _check(tmp_path, once, default_rig(PORT), {PORT: PORT}, None)
    assert "/mag/ttyUSB0" not in read_recording(once).channels      # the Xsens field is 'au': no tesla value
    twice = tmp_path / "twice.mcap"
    proc = run_cli("convert", str(once), "-o", str(twice))
    assert "copied" in proc.stderr
    assert read_recording(twice).other == read_recording(once).other
    anew = tmp_path / "gyro.mcap"
    run_cli("convert", str(once), "--estimator", "gyro", "-o", str(anew))
    q_auto = imu_arrays(messages[f"/imu/{PORT}"])["q"]
    q_gyro = imu_arrays(ros2_messages(anew)[f"/imu/{PORT}"])["q"]
    assert read_recording(once).metadata["standard_channels"].startswith("estimator auto (vqf)")
    assert len(q_gyro) == len(q_auto) and read_recording(anew).metadata["standard_channels"].startswith("estimator gyro")
    assert np.nanmax(quat.angle_between_rad(q_gyro, q_auto)) > 1e-3
    for path in (once, twice, anew):
        check_indexed(path)


def test_the_bundled_logs_are_indexed_and_hold_every_sample():
    """Both bundled logs as they ship: mcap's indexed reader, with time ranges; one Imu message per decoded
    sample; their raw reads as before (the regenerated logs keep the bytes)."""
    recs = {}                    # each log parsed once (about 2 s each on a loaded machine)
    for path, sensors in ((BUNDLED_LOG, ["ttyUSB0"]), (ARM_PAIR, ["ttyUSB0", "ttyUSB1"])):
        rec = recs[path] = read_recording(path)
        check_indexed(path, rec.messages)
        for s in sensors:
            assert rec.channels[f"/imu/{s}"].messages == len(open_replay(path, {s: s}).channels[s].block)
            assert rec.channels[f"/imu/{s}"].schema.name == "sensor_msgs/msg/Imu"
            assert rec.channels[f"/mag/{s}"].schema.name == "sensor_msgs/msg/MagneticField"
        assert rec.channels["/tf"].messages == rec.channels[f"/imu/{sensors[0]}"].messages
    assert len(recs[BUNDLED_LOG].raw[PORT]) == 11489
    assert recs[ARM_PAIR].metadata["rig"] == ARM_RIG.read_text()


def test_record_writes_the_standard_channels_of_what_it_reads(tmp_path):
    """``imurig record`` from a fake device on a pty: every sample is an Imu message equal to ``imurig decode`` of
    the recording, the TF messages are the poses of the Imu orientations (one sensor: a pose per sample), and the
    file reads through mcap's index."""
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(240), speed=2.0, link=link)
    feeder.start()
    out = tmp_path / "r.mcap"
    try:
        proc = subprocess.run([sys.executable, "-m", "imurig.cli", "record", "--port", f"stylus={link}", "--baud",
                               "115200", "--protocol", "xsens", "-o", str(out), "--duration", "2.5", "--quiet"],
                              cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        feeder.close()
    assert proc.returncode == 0, proc.stderr
    rec = read_recording(out)
    assert rec.metadata["sensors"] == "stylus"
    messages = ros2_messages(out)
    imu = imu_arrays(messages["/imu/stylus"])
    csv = _decoded(tmp_path, out, "ttyIMU")
    assert len(imu["t_ns"]) == len(csv) > 800
    np.testing.assert_array_equal(imu["gyro"], csv.gyro_rad_s)
    np.testing.assert_array_equal(imu["accel"], csv.accel_m_s2)
    known = ~np.isnan(imu["q"][:, 0])
    assert known.sum() >= len(csv) - 1                    # the stream drops none of a clean device's samples
    stamps, world = world_poses(messages["/tf"], messages["/tf_static"])
    np.testing.assert_array_equal(stamps, imu["t_ns"][known])
    rig = default_rig("stylus")
    _, poses = rig.pose(imu["q"][known])
    np.testing.assert_allclose(world["body"], poses["body"], atol=1e-9)
    np.testing.assert_allclose(world["tip"][:, :3, 3], rig.traced_paths(poses=poses)["tip"], atol=1e-9)
    check_indexed(out, rec.messages)
