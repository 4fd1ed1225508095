"""``drivers.inputs.open_samples``: every kind of IMU file as one SampleBlock, checked against the source the file
was made from (the BROAD trials behind the bundled recordings, the vendor's decodes, the VN-100 packet count), and
the errors a user meets: each names the file and the parameter to give."""
from __future__ import annotations

import random

import h5py
import numpy as np
import pytest

from conftest import BROAD, BUNDLED_LOG, DATA, REPLAY_LOGS, run_cli
from imurig.drivers.broad import read_broad
from imurig.drivers.inputs import open_samples
from imurig.drivers.samples_csv import write_samples_csv
from imurig.drivers.sample import Sample
from imurig.errors import InputError

TRIAL02 = BROAD / "02_undisturbed_slow_rotation_B.hdf5"
TRIAL07 = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
ARM_PAIR = REPLAY_LOGS / "arm_pair_xsens.mcap"      # ttyUSB0: trial 02, ttyUSB1: trial 07, their first 60 s
VN_PACKETS = DATA / "vectornav" / "vn100_binary_packets_F00294.bin"
FLOAT32_REL = 2.0 ** -23                             # the recordings carry float32 on the wire


def _h5_gyro(path):
    with h5py.File(path, "r") as f:                  # read here, not through imurig
        return np.asarray(f["imu_gyr"], dtype=np.float64), float(f.attrs["sampling_rate"])


def _assert_float32_of(got, want):
    np.testing.assert_allclose(got, want, rtol=2 * FLOAT32_REL, atol=1e-30)


def test_a_recording_decodes_with_the_protocol_it_names():
    block = open_samples(BUNDLED_LOG)
    gyro, rate_hz = _h5_gyro(TRIAL07)                # the trial the recording was encoded from
    assert len(block) == len(gyro) and block.sensor_id == "ttyUSB0"
    _assert_float32_of(block.gyro_rad_s, gyro)
    assert block.accel_m_s2 is not None and block.mag is not None
    np.testing.assert_allclose(np.diff(block.t_s), 1.0 / rate_hz, atol=1e-4)   # device clock, 10 kHz ticks
    assert block.t_s[0] == pytest.approx(100.0)      # the MTi was switched on 100 s before (the script's origin)
    assert len(block.notes) == 1 and "decoded as xsens" in block.notes[0] and "0 checksum errors" in block.notes[0]


def test_a_recording_of_two_ports_needs_the_port():
    with pytest.raises(InputError, match=r"several ports \(ttyUSB0, ttyUSB1\); choose one as port") as info:
        open_samples(ARM_PAIR)
    assert info.value.param == "port" and str(ARM_PAIR) in str(info.value)
    for port, trial in (("ttyUSB0", TRIAL02), ("/dev/ttyUSB1", TRIAL07)):   # a port as the user writes it
        block = open_samples(ARM_PAIR, port=port)
        gyro, rate_hz = _h5_gyro(trial)
        n = len(block)
        assert 60 * rate_hz - 2 <= n <= 60 * rate_hz + 1       # the first 60 s of that trial
        _assert_float32_of(block.gyro_rad_s, gyro[:n])
        assert block.sensor_id == port.rsplit("/", 1)[-1] and "port " + block.sensor_id in block.notes[-1]
    with pytest.raises(InputError, match="no port 'ttyACM0' in the recording; it has ttyUSB0, ttyUSB1") as info:
        open_samples(ARM_PAIR, port="ttyACM0")
    assert info.value.param == "port"


def test_a_raw_capture_takes_its_protocol_or_detects_it():
    given = open_samples(VN_PACKETS, protocol="vectornav")
    assert len(given) == 99                          # the 99 CRC-valid packets the capture is known to hold
    assert (np.linalg.norm(given.gyro_rad_s, axis=1) < 0.02).all()     # the VN-100 lay still
    detected = open_samples(VN_PACKETS, protocol="auto")
    np.testing.assert_array_equal(detected.gyro_rad_s, given.gyro_rad_s)
    assert any(n.startswith(f"{VN_PACKETS}: detected vectornav") for n in detected.notes)
    # Xsens: of the MTi-300 messages two carry RateOfTurn; the shake one as MT Manager decoded it
    xsens = open_samples(DATA / "xsens" / "all_packets_concatenated.bin", protocol="xsens")
    assert len(xsens) == 2 and xsens.sensor_id == "all_packets_concatenated"
    assert any(np.allclose(g, (4.16570139, -10.33340263, -4.51734877), atol=1e-7) for g in xsens.gyro_rad_s)


def test_a_samples_csv_and_a_broad_trial(tmp_path):
    trial = read_broad(TRIAL02)
    path = tmp_path / "samples.dat"                  # the kind comes from the header, not the name
    with open(path, "w") as f:
        write_samples_csv(f, [Sample("x", t, tuple(g), tuple(a))
                              for t, g, a in zip(trial.t_s[:500].tolist(), trial.block.gyro_rad_s[:500].tolist(),
                                                 trial.block.accel_m_s2[:500].tolist())])
    block = open_samples(path, protocol="xsens")     # a protocol concerns bytes only
    gyro, rate_hz = _h5_gyro(TRIAL02)
    np.testing.assert_array_equal(block.gyro_rad_s, gyro[:500])       # repr() round-trips float64
    np.testing.assert_allclose(block.t_s, np.arange(500) / rate_hz)
    assert block.mag is None and block.notes == ()
    broad = open_samples(TRIAL02, protocol="vectornav")
    np.testing.assert_array_equal(broad.gyro_rad_s, gyro)
    assert broad.mag_unit == "uT" and broad.sensor_id == TRIAL02.stem


def test_a_cut_recording_says_so_in_its_notes(tmp_path):
    data = BUNDLED_LOG.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 3])
    block = open_samples(cut)
    assert 0.3 * 52518 < len(block) < 0.34 * 52518
    assert "cut short" in block.notes[0] and "decoded as xsens" in block.notes[-1]


def test_errors_name_the_file_and_what_to_give(tmp_path):
    def error(*args, **kwargs) -> InputError:
        with pytest.raises(InputError) as info:
            open_samples(*args, **kwargs)
        return info.value

    e = error(tmp_path / "nope.mcap")
    assert "nope.mcap: no such IMU file" in str(e)
    noise = tmp_path / "noise.bin"
    noise.write_bytes(random.Random(2).randbytes(3000))
    e = error(noise)
    assert e.param == "protocol" and f"{noise}: not an IMU file imurig reads by itself" in str(e)
    assert "give protocol (csv, vectornav" in str(e) and "auto to detect it" in str(e)
    e = error(noise, protocol="auto")
    assert e.param == "protocol" and "could not tell the protocol" in str(e) and "tried: xsens" in str(e)
    e = error(VN_PACKETS, protocol="witmotion")
    assert e.param == "protocol" and "fewer than 2 gyro samples decoded as witmotion" in str(e)
    assert "the bytes look like vectornav" in str(e) and "give protocol vectornav" in str(e)
    e = error(VN_PACKETS, protocol="vn100")
    assert e.param == "protocol" and "unknown protocol 'vn100'" in str(e)
    e = error(BUNDLED_LOG, protocol="witmotion")      # the user's protocol overrides the recording's
    assert "decoded as witmotion" in str(e) and "look like xsens" in str(e)
    bad_csv = tmp_path / "gyro.csv"
    bad_csv.write_text("time,gx,gy,gz\n0,0,0,0\n")
    e = error(bad_csv)
    assert "gyro.csv:1: missing column(s) t" in str(e)
    other_h5 = tmp_path / "other.hdf5"
    with h5py.File(other_h5, "w") as f:
        f["imu_gyr"] = np.zeros((3, 3))
    e = error(other_h5)
    assert "other.hdf5: not a BROAD trial, missing dataset(s) imu_acc" in str(e)
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    assert "empty.bin: file is empty" in str(error(empty, protocol="xsens"))


def test_the_command_line_names_its_flags(tmp_path):
    """Library errors name parameters; the command puts its flag in front."""
    proc = run_cli("decode", str(ARM_PAIR), check=False)
    assert proc.returncode == 1
    assert proc.stderr.startswith("imurig decode: error: --port: ")
    assert "several ports (ttyUSB0, ttyUSB1)" in proc.stderr
    noise = tmp_path / "noise.bin"
    noise.write_bytes(random.Random(2).randbytes(3000))
    proc = run_cli("integrate", str(noise), check=False)
    assert proc.returncode == 1 and proc.stderr.startswith("imurig integrate: error: --protocol: ")
    assert "not an IMU file" in proc.stderr and "Traceback" not in proc.stderr


def test_decode_and_convert_read_the_protocol_from_the_recording(tmp_path):
    out = tmp_path / "s.csv"
    proc = run_cli("decode", str(ARM_PAIR), "--port", "ttyUSB1", "-o", str(out))       # no --protocol
    assert "gyro samples written (xsens)" in proc.stderr
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    gyro, _ = _h5_gyro(TRIAL07)
    _assert_float32_of(table[:, 1:4], gyro[:len(table)])
    run_cli("convert", str(ARM_PAIR), "--port", "ttyUSB0", "-o", str(tmp_path / "c.csv"))
    table = np.loadtxt(tmp_path / "c.csv", delimiter=",", skiprows=1)
    gyro, _ = _h5_gyro(TRIAL02)
    _assert_float32_of(table[:, 1:4], gyro[:len(table)])
    proc = run_cli("convert", str(VN_PACKETS), "--protocol", "auto", "-o", str(tmp_path / "vn.mcap"))
    assert "detected vectornav" in proc.stderr and "99 decoded samples" in proc.stderr
    proc = run_cli("decode", str(VN_PACKETS), check=False)          # a raw capture still needs it
    assert proc.returncode == 1 and "error: --protocol: " in proc.stderr and "has no metadata" in proc.stderr


def test_an_explicit_csv_protocol_reads_raw_csv_lines_not_a_samples_csv(tmp_path):
    """A raw csv-line capture whose header is ``t,gx,gy,gz,ax,ay,az`` is in deg/s and g when protocol is csv."""
    path = tmp_path / "arduino.csv"
    path.write_text("t,gx,gy,gz,ax,ay,az\n" + "".join(f"{i * 0.01:.2f},90,0,0,0,0,1\n" for i in range(10)))
    block = open_samples(path, protocol="csv")
    assert len(block) == 10
    np.testing.assert_allclose(block.gyro_rad_s[:, 0], np.pi / 2, rtol=1e-12)     # 90 deg/s, not 90 rad/s
    np.testing.assert_allclose(block.accel_m_s2[:, 2], 9.80665)
    assert np.round(block.gyro_rad_s[0, 0], 4) == 1.5708
    si = open_samples(path)                                   # no protocol: still the SI samples CSV
    np.testing.assert_allclose(si.gyro_rad_s[:, 0], 90.0)
