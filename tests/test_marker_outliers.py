"""Marker references that were scored silently wrong: a frame with a corrupt marker (one flipped byte in a copy of
the bundled C3D: 483 mm of cluster residual), a marker that jumps 0.5 m, a C3D cut to 10 %. The frames are dropped
as outliers and counted; the share of the IMU's time the reference covers is said."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from conftest import BUNDLED_LOG, REPLAY_LOGS
from imurig import quat
from imurig.rig.check.markers import read_markers
from imurig.rig.check.reference import load_reference
from imurig.rig.check.sensor_check import check_one

C3D = REPLAY_LOGS / "broad07_markers.c3d"


def _flip(tmp_path, frame: int, marker: int = 2, axis: int = 1):
    """A copy of the bundled C3D with bit 0 of the top byte of one coordinate (float32) flipped: the value x4 or
    /4, as one bad bit on a disk or a wire does."""
    raw = bytearray(C3D.read_bytes())
    start = (struct.unpack("<H", raw[16:18])[0] - 1) * 512                  # C3D header word 9: data start block
    n_markers = struct.unpack("<H", raw[2:4])[0]
    at = start + frame * n_markers * 16 + marker * 16 + axis * 4 + 3
    raw[at] ^= 0x01
    out = tmp_path / "flipped.c3d"
    out.write_bytes(bytes(raw))
    return out


def test_a_flipped_byte_in_the_c3d_drops_that_frame(tmp_path):
    good = load_reference(C3D)
    assert not good.notes                                   # the undamaged capture: no outlier at all
    bad_path = _flip(tmp_path, 3000)
    data = read_markers(bad_path)
    assert not np.allclose(data.positions_m[3000], read_markers(C3D).positions_m[3000], equal_nan=True)
    bad = load_reference(bad_path)
    assert len(bad.notes) == 1 and "1 of 5714 marker frames dropped as outliers" in bad.notes[0], bad.notes
    assert np.isnan(bad.q_lab_body[3000]).all()
    keep = np.arange(len(good.t_s)) != 3000
    both = keep & np.isfinite(good.q_lab_body[:, 0])
    # the same frames to 0.01° (the cluster geometry is a median over the frames: one frame moves it a hair)
    assert np.isfinite(bad.q_lab_body[both]).all()
    assert np.degrees(quat.angle_between_rad(bad.q_lab_body[both], good.q_lab_body[both])).max() < 0.01
    assert np.nanmax(bad.marker_residual_m) < 0.005          # what is kept fits to millimetres


def test_a_marker_jumping_half_a_metre(tmp_path):
    """A marker that jumps 0.5 m for 50 frames (a swap, a reflection): those frames are dropped and counted."""
    data = read_markers(C3D)
    rows = ["t," + ",".join(f"{n}_{a}" for n in data.names for a in "xyz")]
    p = data.positions_m.copy()
    p[2000:2050, 1, 0] += 0.5
    for k in range(len(data.t_s)):
        rows.append(",".join([repr(float(data.t_s[k]))] + ["" if not np.isfinite(v) else repr(float(v))
                                                          for v in p[k].ravel()]))
    path = tmp_path / "jump.csv"
    path.write_text("\n".join(rows) + "\n")
    ref = load_reference(path)
    assert "50 of 5714 marker frames dropped as outliers" in ref.notes[0], ref.notes
    assert np.isnan(ref.q_lab_body[2000:2050]).all() and np.isfinite(ref.q_lab_body[1990:2000]).all()


@pytest.fixture(scope="module")
def full_check():
    return check_one(BUNDLED_LOG, C3D)


def test_the_check_says_how_much_of_the_imu_the_reference_covers(tmp_path, full_check):
    import ezc3d

    c = full_check.metrics["reference_coverage"]
    assert 0.3 < c["fraction"] < 0.35                        # the bundled capture: 60 s of the 184 s recording
    assert any("the reference covers 60.0 s of the IMU's 183.8 s (33%" in n for n in full_check.notes)
    assert not any("of the IMU's time has a reference" in w for w in full_check.warnings)
    # the capture cut to its first 10 %
    src = ezc3d.c3d(str(C3D))
    cut = ezc3d.c3d()
    cut["parameters"]["POINT"]["RATE"]["value"] = [src["header"]["points"]["frame_rate"]]
    cut["parameters"]["POINT"]["LABELS"]["value"] = list(src["parameters"]["POINT"]["LABELS"]["value"])
    cut["parameters"]["POINT"]["UNITS"]["value"] = list(src["parameters"]["POINT"]["UNITS"]["value"])
    cut["data"]["points"] = src["data"]["points"][:, :, :len(src["data"]["points"][0, 0]) // 10]
    cut.write(str(tmp_path / "cut.c3d"))
    result = check_one(BUNDLED_LOG, tmp_path / "cut.c3d", )
    c = result.metrics["reference_coverage"]
    assert 0.02 < c["fraction"] < 0.04, c
    assert any("only 3% of the IMU's time has a reference" in w for w in result.warnings), result.warnings
