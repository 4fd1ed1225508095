"""The walking skeleton end to end, as a user runs it: decode, integrate, replay to a PNG, error messages."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from conftest import BUNDLED_LOG


def test_help_and_version(cli):
    assert "decode" in cli("--help").stdout
    assert cli("--version").stdout.startswith("imurig ")
    for name in ("record", "live", "check", "bench", "devices", "convert"):
        assert cli(name, "--help").returncode == 0


def test_decode_bundled_recording(cli, tmp_path):
    out = tmp_path / "s.csv"
    proc = cli("decode", str(BUNDLED_LOG), "--protocol", "xsens", "-o", str(out))
    assert "52518 gyro samples" in proc.stderr and "0 checksum errors" in proc.stderr
    with open(out) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"]
    assert len(rows) == 52518 + 1
    t = np.array([float(r[0]) for r in rows[1:]])
    np.testing.assert_allclose(np.diff(t), 0.0035, atol=1e-9)   # SampleTimeFine: 35 ticks of 100 µs


def test_decode_bundled_matches_broad_source(cli, tmp_path):
    """The recording's bytes decode back to the BROAD trial's gyro data (float32 precision)."""
    import h5py

    from conftest import BROAD

    out = tmp_path / "s.csv"
    cli("decode", str(BUNDLED_LOG), "--protocol", "xsens", "-o", str(out))
    decoded = np.loadtxt(out, delimiter=",", skiprows=1)
    with h5py.File(BROAD / "07_undisturbed_fast_rotation_B.hdf5") as f:
        gyr = f["imu_gyr"][:]
    np.testing.assert_allclose(decoded[:, 1:4], gyr, rtol=1e-6, atol=1e-7)


def test_integrate_writes_one_row_per_sample(cli, tmp_path):
    samples = tmp_path / "s.csv"
    t = np.arange(101) * 0.01
    rate = np.tile([0.0, 0.0, np.pi / 2], (101, 1))   # 90°/s about z for 1 s
    np.savetxt(samples, np.column_stack([t, rate]), delimiter=",", header="t,gx,gy,gz", comments="")
    out = tmp_path / "q.csv"
    cli("integrate", str(samples), "-o", str(out), "--q0", "1,0,0,0")
    q = np.loadtxt(out, delimiter=",", skiprows=1)
    assert q.shape == (101, 5)
    np.testing.assert_allclose(q[0, 1:], [1, 0, 0, 0])
    np.testing.assert_allclose(q[-1, 1:], [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-12)


@pytest.mark.parametrize("args, message", [
    (("decode", "nope.bin", "--protocol", "xsens"), "nope.bin: no such file"),
    # integrate reads any IMU file: a text file that is none of them says which kinds it takes
    (("integrate", "tests/data/xsens/mtmanager_packets.md"), "not an IMU file imurig reads by itself"),
    (("integrate", "nope.csv"), "nope.csv: no such IMU file"),
    (("integrate", "tests/data/ximu3/fusion_sensor_data.csv"), "fusion_sensor_data.csv:1: missing column(s) t"),
])
def test_user_errors_are_one_line(cli, args, message):
    proc = cli(*args, check=False)
    assert proc.returncode == 1
    assert message in proc.stderr and "Traceback" not in proc.stderr


def test_replay_screenshot_shows_the_ribbon(cli, tmp_path):
    from PIL import Image

    png = tmp_path / "replay.png"
    cli("replay", str(BUNDLED_LOG), "--screenshot", str(png))
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert img.shape == (768, 1024, 3)
    # Background, sphere and text are greys; the ribbon (viridis) is what is saturated.
    saturation = (img.max(axis=-1) - img.min(axis=-1)) / np.maximum(img.max(axis=-1), 1)
    ribbon = saturation > 0.35
    assert 0.05 < ribbon.mean() < 0.6, "image has no ribbon, or is all ribbon"
    # Coloured by time with viridis: both its dark-purple start and its late green-yellow must be present as
    # shaded colours (purple: blue > red > green; yellow-green: green dominant), each far more than the small
    # green body-axis arrow could cover.
    purple = (img[..., 2] > img[..., 0] + 20) & (img[..., 0] > img[..., 1]) & ribbon
    green_yellow = (img[..., 1] > img[..., 2] + 30) & (img[..., 1] > 90) & ribbon
    assert purple.mean() > 0.004 and green_yellow.mean() > 0.015
