"""Samples CSV: round trip of real decoded samples, and import errors that name the line and the column."""
from __future__ import annotations

import io

import numpy as np
import pytest

from _recording_helpers import PORT, bundled_chunks
from imurig.drivers.protocols import make_decoder
from imurig.drivers.sample import Sample, samples_to_block
from imurig.drivers.samples_csv import read_samples_csv, write_samples_csv
from imurig.errors import InputError


def _decoded():
    decoder = make_decoder("xsens", sensor_id=PORT)
    out = []
    for t, data in bundled_chunks()[:150]:
        out.extend(decoder.feed(data, t))
    return out


def test_round_trip_is_exact(tmp_path):
    samples = _decoded()
    path = tmp_path / "s.csv"
    with open(path, "w", newline="") as f:
        assert write_samples_csv(f, samples) == len(samples) > 200
    block, direct = read_samples_csv(path), samples_to_block(samples)
    for name in ("t_s", "gyro_rad_s", "accel_m_s2", "mag"):
        np.testing.assert_array_equal(getattr(block, name), getattr(direct, name))


def test_missing_optional_values_are_nan_and_columns_may_be_reordered(tmp_path):
    samples = [Sample("a", 0.0, gyro_rad_s=(1.0, 2.0, 3.0), accel_m_s2=(0.0, 0.0, 9.8)),
               Sample("a", 0.01, gyro_rad_s=(1.5, 2.5, 3.5))]
    buf = io.StringIO()
    write_samples_csv(buf, samples)
    assert buf.getvalue().splitlines() == ["t,gx,gy,gz,ax,ay,az", "0.0,1.0,2.0,3.0,0.0,0.0,9.8",
                                           "0.01,1.5,2.5,3.5,,,"]
    path = tmp_path / "r.csv"
    path.write_bytes("\ufeffnote,gz,gy,gx,t\r\nfirst,3,2,1,0.5\r\n\r\nsecond,6,5,4,0.6\r\n".encode())
    block = read_samples_csv(path)
    np.testing.assert_array_equal(block.t_s, [0.5, 0.6])
    np.testing.assert_array_equal(block.gyro_rad_s, [[1, 2, 3], [4, 5, 6]])
    assert block.accel_m_s2 is None and block.mag is None
    path.write_text("t,gx,gy,gz,ax,ay,az\n0,1,2,3,,,\n")
    assert np.isnan(read_samples_csv(path).accel_m_s2).all()


@pytest.mark.parametrize("text, message", [
    ("t,gx,gy,gz\n0,1,2,3\n0.01,1,nan,3\n", ":3: column gy is nan"),
    ("t,gx,gy,gz\n0,1,2,3\ninf,1,2,3\n", ":3: column t is inf"),
    ("t,gx,gy,gz\n0,1,2,\n", ":2: column gz is empty"),
    ("t,gx,gy,gz,ax,ay,az\n0,1,2,3,0,zero,9\n", ":2: column ay: 'zero' is not a number"),
    ("t,gx,gz\n0,1,2\n", ":1: missing column(s) gy"),
    ("time,wx,wy,wz\n0,1,2,3\n", "missing column(s) t, gx, gy, gz"),
    ("t,gx,gy,gz,ax,ay\n0,1,2,3,4,5\n", ":1: column(s) ax, ay without az"),
    ("t,gx,gy,gz,gx\n0,1,2,3,4\n", ":1: column(s) gx appear more than once"),
    ("t,gx,gy,gz\n0,1,2,3\n0,1,2\n", ":3: 3 fields, the header has 4"),
    ("", "empty file"),
    ('t,gx,gy,gz\n"0\n1",1,2,3\n', ":3: column t: '0\\n1' is not a number"),
])
def test_import_errors_name_line_and_column(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        read_samples_csv(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_binary_file_is_an_input_error(tmp_path):
    path = tmp_path / "bin.csv"
    path.write_bytes(b"t,gx,gy,gz\n\xff\xfe\x00\x81")
    with pytest.raises(InputError, match="not a text"):
        read_samples_csv(path)
    with pytest.raises(InputError, match="no such samples file"):
        read_samples_csv(tmp_path / "nope.csv")


def test_integrate_reports_a_csv_error_as_one_line(cli, tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,gx,gy,gz\n0,1,2,3\n0.01,1,NaN,3\n")
    proc = cli("integrate", str(path), check=False)
    assert proc.returncode == 1 and f"{path}:3: column gy is NaN" in proc.stderr and "Traceback" not in proc.stderr
