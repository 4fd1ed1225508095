"""Fuzzing the samples CSV reader (hypothesis): any file gives a SampleBlock or an InputError naming the file,
never another exception; finite tables round-trip exactly."""
from __future__ import annotations

import io

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imurig.drivers.sample import Sample
from imurig.drivers.samples_csv import read_samples_csv, write_samples_csv
from imurig.errors import InputError

FUZZ = settings(max_examples=200, deadline=1000, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])

HEADERS = ["t,gx,gy,gz", "t,gx,gy,gz,ax,ay,az", "t,gx,gy,gz,ax,ay,az,mx,my,mz", "gz,t,gx,gy,x"]
CELLS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.sampled_from(
    ["", " ", "nan", "-inf", "1e400", "0x10", "1_0", "\"1\"", "\"a,b\"", "\u00e9", "\x00", "\"", "1,2"]),
    st.text(max_size=6))


@st.composite
def _csv_text(draw):
    header = draw(st.sampled_from(HEADERS + [draw(st.text(max_size=20))]))
    width = header.count(",") + 1
    rows = draw(st.lists(st.lists(CELLS, min_size=max(0, width - 1), max_size=width + 1), max_size=8))
    newline = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    return header + newline + newline.join(",".join(r) for r in rows)


def _read(tmp_path, data: bytes):
    path = tmp_path / "fz.csv"
    path.write_bytes(data)
    try:
        block = read_samples_csv(path)
    except InputError as exc:
        assert str(path) in str(exc)
        return None
    assert block.gyro_rad_s.shape == (len(block), 3)
    assert np.isfinite(block.t_s).all() and np.isfinite(block.gyro_rad_s).all()
    return block


@FUZZ
@given(_csv_text())
def test_structured_text(tmp_path, text):
    _read(tmp_path, text.encode("utf-8", "replace"))


@FUZZ
@given(st.binary(max_size=512))
def test_any_bytes(tmp_path, data):
    _read(tmp_path, data)


@FUZZ
@given(st.lists(st.tuples(*[st.floats(allow_nan=False, allow_infinity=False)] * 4,
                          st.one_of(st.none(), st.tuples(*[st.floats(allow_nan=False,
                                                                     allow_infinity=False)] * 3))),
                min_size=1, max_size=20))
def test_finite_samples_round_trip(tmp_path, rows):
    samples = [Sample("s", t, gyro_rad_s=(gx, gy, gz), accel_m_s2=acc) for t, gx, gy, gz, acc in rows]
    buf = io.StringIO()
    write_samples_csv(buf, samples)
    block = _read(tmp_path, buf.getvalue().encode())
    np.testing.assert_array_equal(block.t_s, [r[0] for r in rows])
    np.testing.assert_array_equal(block.gyro_rad_s, [r[1:4] for r in rows])
    if any(r[4] is not None for r in rows):
        expected = np.array([r[4] if r[4] is not None else (np.nan,) * 3 for r in rows])
        np.testing.assert_array_equal(block.accel_m_s2, expected)
